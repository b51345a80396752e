//! Fixed-step integration: classic RK4 in the embedding space with the inputs held
//! constant over the step (zero-order hold), then projection back onto the manifold.

use crate::state::TautState;

/// One classic RK4 step of `ẋ = F(x)` on any state with an `axpy`, without projection.
#[inline]
pub fn rk4<S, F>(s: &S, dt: f64, mut rhs: F) -> S
where
    S: Axpy,
    F: FnMut(&S) -> S,
{
    let k1 = rhs(s);
    let k2 = rhs(&s.axpy(0.5 * dt, &k1));
    let k3 = rhs(&s.axpy(0.5 * dt, &k2));
    let k4 = rhs(&s.axpy(dt, &k3));
    s.axpy(dt / 6.0, &k1).axpy(dt / 3.0, &k2).axpy(dt / 3.0, &k3).axpy(dt / 6.0, &k4)
}

/// States that RK4 can combine: `self + h d`.
pub trait Axpy: Sized {
    /// `self + h d`.
    fn axpy(&self, h: f64, d: &Self) -> Self;
}

impl<T: nalgebra::SimdRealField + Copy> Axpy for TautState<T> {
    #[inline]
    fn axpy(&self, h: f64, d: &Self) -> Self {
        TautState::axpy(self, h, d)
    }
}

impl Axpy for crate::state::SlackState {
    #[inline]
    fn axpy(&self, h: f64, d: &Self) -> Self {
        crate::state::SlackState::axpy(self, h, d)
    }
}

#[cfg(test)]
mod tests {
    //! RK4 is fourth order: halving dt divides the one-step error by ~32 (local O(dt⁵)).
    use super::*;
    use crate::dynamics::step_taut;
    use crate::math::rot_x;
    use crate::params::Params;
    use nalgebra::Vector3;

    #[test]
    fn rk4_local_error_is_fifth_order() {
        let p = Params::paper();
        let mut s = TautState::paper_initial();
        s.omega = Vector3::new(0.0, 0.5, 0.0);
        s.rot = rot_x(0.3);
        s.big_omega = Vector3::new(0.4, -0.2, 1.0);
        let fine = |dt: f64| {
            let mut x = s;
            for _ in 0..64 {
                x = step_taut(&p, &x, 6.0, &Vector3::new(1e-3, 0.0, 0.0), dt / 64.0);
            }
            x
        };
        let err = |dt: f64| {
            let a = step_taut(&p, &s, 6.0, &Vector3::new(1e-3, 0.0, 0.0), dt);
            let b = fine(dt);
            (a.to_array().iter().zip(b.to_array().iter())).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        };
        let ratio = err(0.02) / err(0.01);
        assert!((20.0..45.0).contains(&ratio), "error ratio {ratio}, expected ~32");
    }
}

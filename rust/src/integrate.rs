//! Fixed-step integration: classic RK4 in the embedding space with the inputs held
//! constant over the step (zero-order hold), then projection back onto the manifold.

use crate::state::TautState;

/// One classic RK4 step of `ẋ = F(x)` on any state with an `axpy`, without projection.
#[inline(always)]
pub fn rk4<S, F>(s: &S, dt: f64, mut rhs: F) -> S
where
    S: Axpy,
    F: FnMut(&S) -> S,
{
    rk4_with(
        s,
        dt,
        #[inline(always)]
        |x| (rhs(x), ()),
    )
    .0
}

/// [`rk4`] with a right-hand side that also returns a by-product of its evaluation (the
/// taut derivative's cable tension): the step and the by-product of the first stage (at `s`).
#[inline(always)]
pub fn rk4_with<S, A, F>(s: &S, dt: f64, mut rhs: F) -> (S, A)
where
    S: Axpy,
    F: FnMut(&S) -> (S, A),
{
    let (k1, first) = rhs(s);
    let k2 = rhs(&s.axpy(0.5 * dt, &k1)).0;
    let k3 = rhs(&s.axpy(0.5 * dt, &k2)).0;
    let k4 = rhs(&s.axpy(dt, &k3)).0;
    (s.rk4_sum(dt / 6.0, dt / 3.0, [&k1, &k2, &k3, &k4]), first)
}

/// States that RK4 can combine: `self + h d`.
pub trait Axpy: Sized {
    /// `self + h d`.
    fn axpy(&self, h: f64, d: &Self) -> Self;

    /// RK4's combination `self + a k₁ + b k₂ + b k₃ + a k₄`, by default summed left to right
    /// (the chained [`Axpy::axpy`] calls); an override may sum it in one pass over the entries.
    #[inline]
    fn rk4_sum(&self, a: f64, b: f64, k: [&Self; 4]) -> Self {
        self.axpy(a, k[0]).axpy(b, k[1]).axpy(b, k[2]).axpy(a, k[3])
    }
}

impl<T: nalgebra::SimdRealField + Copy> Axpy for TautState<T> {
    #[inline(always)]
    fn axpy(&self, h: f64, d: &Self) -> Self {
        TautState::axpy(self, h, d)
    }

    #[inline(always)]
    fn rk4_sum(&self, a: f64, b: f64, [k1, k2, k3, k4]: [&Self; 4]) -> Self {
        let (a, b): (T, T) = (crate::math::c(a), crate::math::c(b));
        // Entry by entry x + ((k₁ + k₄)a + (k₂ + k₃)b): the equal weights summed first, six
        // operations where the chained axpy's ((((x + k₁a) + k₂b) + k₃b) + k₄a) takes eight
        // (the same sum, rounded differently: each of the four increments rounds once more
        // or less, all far below the step's own truncation error). The lane kernel's `rk4_sum`.
        macro_rules! sum {
            ($f:ident) => {
                self.$f + ((k1.$f + k4.$f) * a + (k2.$f + k3.$f) * b)
            };
        }
        TautState { x_l: sum!(x_l), v_l: sum!(v_l), q: sum!(q), omega: sum!(omega), rot: sum!(rot), big_omega: sum!(big_omega) }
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

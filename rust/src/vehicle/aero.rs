//! Aerodynamic drag and external forces on the taut system.
//!
//! **External forces.** A force `F_Q` on the quadrotor (at its centre of mass, N, world), a
//! moment `M_e` on it (N m, body) and a force `F_L` on the load (N, world) enter the
//! Newton–Euler form of [`crate::dynamics::taut`]:
//!
//! ```text
//! m_Q a_Q = f b3 − m_Q g e3 + T q + F_Q
//! J Ω̇ + Ω × JΩ = M + M_e + T ρ
//! m_L a_L = −T q − m_L g e3 + F_L
//! q · (a_L − a_S) = −L |q̇|²,   a_S = a_Q + R (hat(Ω)² + hat(Ω̇)) r
//! ```
//!
//! Eliminating as there (`q·R(Ω̇ × r) = ρ·Ω̇`, gravity cancels) gives the tension
//!
//! ```text
//! T (1/m_L + 1/m_Q + ρᵀJ⁻¹ρ) = L|q̇|² − f q·b3/m_Q − q_bᵀ hat(Ω)² r − ρ·J⁻¹(M + M_e − Ω × JΩ)
//!                              + q·F_L/m_L − q·F_Q/m_Q
//! ```
//!
//! so a force on the load along the cable pulls on it (a drag on the load loads the cable).
//! [`taut_derivative_external`] evaluates it (the one closed form,
//! [`crate::dynamics::taut::taut_derivative_forced`]); with zero external forces it equals
//! [`crate::dynamics::taut_derivative`] bit for bit (tested), and it is checked against a
//! finite-difference of the constraint and the energy balance. The paper's loop without
//! aerodynamics never calls it (bit-identical runs).
//!
//! **Drag.** With the air velocity `w` (m/s, world, [`super::wind`]), the quadrotor's
//! air-relative velocity `v_r = v_Q − w` in the body frame `u = Rᵀ v_r` gives
//! `F_Q = −R (C₁ u + |u| C₂ u)` with the diagonal linear (N s/m) and quadratic (N s²/m²)
//! coefficients `C₁`, `C₂` per body axis (rotorpy's parasitic drag is the quadratic one);
//! the load, a sphere-like body, gets `F_L = −½ ρ C_d A |v_L − w| (v_L − w)`. Drag is
//! evaluated at every RK4 stage with the stage's state and the step's held wind; its power
//! `F_Q·v_r + F_L·(v_L − w) ≤ 0`: in still air the energy decreases by exactly the drag work
//! (tested). With the hybrid cable the drag is evaluated at the step's start (in the layout
//! of the mode there) and held over the step with the input ([`crate::dynamics::Input`]'s
//! `external`), so the event location is unchanged; that is first order in `dt` (tested).

use crate::error::{check_finite, Error, Result};
use crate::params::Params;
use crate::state::TautState;
use nalgebra::Vector3;

pub use crate::dynamics::External;

/// The drag coefficients (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drag {
    /// Linear drag of the quadrotor per body axis, N s/m (≥ 0).
    pub quad_linear: Vector3<f64>,
    /// Quadratic drag of the quadrotor per body axis, N s²/m² (≥ 0).
    pub quad_quadratic: Vector3<f64>,
    /// The load's `C_d A`, m² (≥ 0).
    pub load_cd_area: f64,
    /// Air density `ρ`, kg/m³ (> 0).
    pub air_density: f64,
}

impl Drag {
    /// Sea-level air density (ISA, 15 °C), kg/m³: `air_density`'s default.
    pub const SEA_LEVEL_DENSITY: f64 = 1.225;

    /// Checks the coefficients (finite, ≥ 0; density > 0); the errors name the field.
    pub fn new(quad_linear: Vector3<f64>, quad_quadratic: Vector3<f64>, load_cd_area: f64, air_density: f64) -> Result<Self> {
        for (name, v) in [("quad_linear", &quad_linear), ("quad_quadratic", &quad_quadratic)] {
            if let Some(i) = v.iter().position(|c| !(c.is_finite() && *c >= 0.0)) {
                return Err(Error::invalid(format!("{name}[{i}]"), v[i], "finite and >= 0"));
            }
        }
        if !(load_cd_area.is_finite() && load_cd_area >= 0.0) {
            return Err(Error::invalid("load_cd_area", load_cd_area, "finite and >= 0, m²"));
        }
        crate::error::check_positive("air_density", air_density)?;
        Ok(Drag { quad_linear, quad_quadratic, load_cd_area, air_density })
    }

    /// The drag forces at the taut state `s` in the air velocity `wind` (m/s, world).
    #[inline]
    pub fn forces(&self, p: &Params, s: &TautState, wind: &Vector3<f64>) -> External {
        let u = s.rot.transpose() * (s.quad_velocity(p) - wind);
        let body = self.quad_linear.component_mul(&u) + self.quad_quadratic.component_mul(&u) * u.norm();
        let v_l = s.v_l - wind;
        External {
            force_quad: -(s.rot * body),
            moment: Vector3::zeros(),
            force_load: v_l * (-0.5 * self.air_density * self.load_cd_area * v_l.norm()),
        }
    }
}

// The forced derivatives live in `dynamics` (the lower module: the hybrid integrator uses
// them, and `dynamics` does not import `vehicle`); re-exported here with the drag.
pub use crate::dynamics::{slack_derivative_external, taut_derivative_external};

/// One RK4 step of `h` s with the input held, the drag `drag` in the held air velocity
/// `wind` (m/s, world) evaluated at every stage plus the held external forces `held`, then
/// the projection of [`TautState::project`]; also the tension at the step's start (N).
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn step_taut_external(
    p: &Params,
    s: &TautState,
    thrust: f64,
    moment: &Vector3<f64>,
    drag: Option<&Drag>,
    wind: &Vector3<f64>,
    held: &External,
    h: f64,
) -> (TautState, f64) {
    let mut first = None;
    let y = crate::integrate::rk4(s, h, |x| {
        let mut e = *held;
        if let Some(d) = drag {
            let f = d.forces(p, x, wind);
            e.force_quad += f.force_quad;
            e.force_load += f.force_load;
        }
        let (d, t) = taut_derivative_external(p, x, thrust, moment, &e);
        first.get_or_insert(t);
        d
    });
    (y.project(), first.unwrap_or(f64::NAN))
}

/// The drag forces at the slack state `s` in the air velocity `wind` (m/s, world).
#[inline]
pub fn slack_drag_forces(d: &Drag, s: &crate::state::SlackState, wind: &Vector3<f64>) -> External {
    let u = s.rot.transpose() * (s.v_q - wind);
    let body = d.quad_linear.component_mul(&u) + d.quad_quadratic.component_mul(&u) * u.norm();
    let v_l = s.v_l - wind;
    External {
        force_quad: -(s.rot * body),
        moment: Vector3::zeros(),
        force_load: v_l * (-0.5 * d.air_density * d.load_cd_area * v_l.norm()),
    }
}

/// The drag at the hybrid state `x` in the air velocity `wind`: what the hybrid cable model
/// holds over a step (evaluated at the step's start; see the README's "Wind and drag").
#[inline]
pub fn hybrid_drag(p: &Params, d: &Drag, x: &crate::dynamics::hybrid::HybridState, wind: &Vector3<f64>) -> External {
    match x {
        crate::dynamics::hybrid::HybridState::Taut(s) => d.forces(p, s, wind),
        crate::dynamics::hybrid::HybridState::Slack(s) => slack_drag_forces(d, s, wind),
    }
}

/// Refuses non-finite external forces, naming `field`.
pub fn check_external(field: &str, e: &External) -> Result<()> {
    check_finite(&format!("{field}.force_quad"), e.force_quad.as_slice())?;
    check_finite(&format!("{field}.moment"), e.moment.as_slice())?;
    check_finite(&format!("{field}.force_load"), e.force_load.as_slice())
}

#[cfg(test)]
mod tests {
    //! Zero forces give the paper's derivative; the constraint holds; energy balance.
    use super::*;
    use crate::dynamics::{energy, taut_derivative};
    use crate::math::{e3, rot_x};

    fn state() -> TautState {
        let mut s = TautState::paper_initial();
        s.v_l = Vector3::new(0.4, -0.3, 0.2);
        s.omega = Vector3::new(0.0, 0.7, 0.3);
        s.omega -= s.q * s.q.dot(&s.omega);
        s.rot = rot_x(0.3) * crate::math::rot_z(0.4);
        s.big_omega = Vector3::new(0.3, -0.5, 0.8);
        s
    }

    #[test]
    fn zero_external_forces_give_the_taut_derivative() {
        let p = Params::paper();
        let s = state();
        let (a, ta) = taut_derivative(&p, &s, 6.0, &Vector3::new(0.01, -0.02, 0.003));
        let (b, tb) = taut_derivative_external(&p, &s, 6.0, &Vector3::new(0.01, -0.02, 0.003), &External::default());
        // The external terms are added last: x + 0 = x, so the bits agree.
        assert_eq!(ta, tb);
        assert_eq!(a.to_array(), b.to_array());
    }

    #[test]
    fn the_constraint_holds_with_external_forces() {
        // d²/dt² |x_L − x_S|² / 2 = 0 on the taut manifold: (x_L − x_S)·(a_L − a_S) + |v_L − v_S|² = 0.
        let p = Params::paper();
        let s = state();
        let e = External {
            force_quad: Vector3::new(0.3, -0.2, 0.5),
            moment: Vector3::new(0.01, 0.02, -0.01),
            force_load: Vector3::new(-0.4, 0.1, 0.2),
        };
        let (d, _) = taut_derivative_external(&p, &s, 6.0, &Vector3::new(0.01, -0.02, 0.003), &e);
        // Accelerations of S from the derivative by a finite difference of v_S along it.
        let v_s = |x: &TautState| x.v_l - p.cable_length * x.omega.cross(&x.q);
        let h = 1e-6;
        let a_s = (v_s(&s.axpy(h, &d)) - v_s(&s.axpy(-h, &d))) / (2.0 * h);
        let a_l = d.v_l;
        let rel = s.q * p.cable_length;
        let vr = s.v_l - v_s(&s);
        let c = rel.dot(&(a_l - a_s)) + vr.dot(&vr);
        assert!(c.abs() < 1e-7, "constraint acceleration {c:e}");
        // The load's equation: m_L a_L + m_L g e3 − F_L is along q (the cable force).
        let cable = p.load_mass * (a_l + p.gravity * e3()) - e.force_load;
        assert!(cable.cross(&s.q).norm() < 1e-12, "{cable}");
        let t = -cable.dot(&s.q);
        // The quadrotor's equations with that tension: m_Q a_Q = f b3 − m_Q g e3 + T q + F_Q
        // (a_Q by a finite difference of v_Q along the derivative) and
        // J Ω̇ + Ω × JΩ = M + M_e + T ρ.
        let a_q = (s.axpy(h, &d).quad_velocity(&p) - s.axpy(-h, &d).quad_velocity(&p)) / (2.0 * h);
        let b3 = s.rot.column(2).into_owned();
        let newton = p.quad_mass * (a_q + p.gravity * e3()) - 6.0 * b3 - s.q * t - e.force_quad;
        assert!(newton.norm() < 1e-7, "{newton}");
        let rho = p.offset.cross(&(s.rot.transpose() * s.q));
        let euler =
            p.inertia * d.big_omega + s.big_omega.cross(&(p.inertia * s.big_omega)) - Vector3::new(0.01, -0.02, 0.003) - e.moment - rho * t;
        assert!(euler.norm() < 1e-15 * 1e3, "{euler}");
    }

    #[test]
    fn slack_flight_with_forces_is_newton_for_each_body() {
        let p = Params::paper();
        let xs = crate::dynamics::slack::to_slack(&p, &state());
        let e = External {
            force_quad: Vector3::new(0.3, -0.2, 0.5),
            moment: Vector3::new(0.01, 0.02, -0.01),
            force_load: Vector3::new(-0.4, 0.1, 0.2),
        };
        let d = slack_derivative_external(&p, &xs, 6.0, &Vector3::zeros(), &e);
        let b3 = xs.rot.column(2).into_owned();
        let tol = crate::test_support::rounding_bound(8.0, 20.0, 2.0);
        assert!((p.load_mass * (d.v_l + p.gravity * e3()) - e.force_load).norm() < tol);
        assert!((p.quad_mass * (d.v_q + p.gravity * e3()) - 6.0 * b3 - e.force_quad).norm() < tol);
        let euler = p.inertia * d.big_omega + xs.big_omega.cross(&(p.inertia * xs.big_omega)) - e.moment;
        assert!(euler.norm() < tol, "{euler}");
        // Drag from the slack layout equals drag from the taut layout of the same state.
        let drag = Drag::new(Vector3::repeat(0.1), Vector3::repeat(0.05), 0.01, 1.2).unwrap();
        let w = Vector3::new(2.0, -1.0, 0.5);
        let (a, b) = (drag.forces(&p, &state(), &w), slack_drag_forces(&drag, &xs, &w));
        assert!((a.force_quad - b.force_quad).norm() < tol && (a.force_load - b.force_load).norm() < tol);
    }

    #[test]
    fn energy_falls_by_exactly_the_drag_work_in_still_air() {
        let p = Params::paper();
        let drag = Drag::new(Vector3::new(0.1, 0.1, 0.2), Vector3::new(0.05, 0.05, 0.08), 0.01, 1.225).unwrap();
        let balance = |h: f64| {
            let mut s = state();
            let e0 = energy(&p, &s);
            let n = (1.0 / h).round() as usize;
            let power = |x: &TautState| {
                let f = drag.forces(&p, x, &Vector3::zeros());
                f.force_quad.dot(&x.quad_velocity(&p)) + f.force_load.dot(&x.v_l)
            };
            let mut work = 0.0;
            for _ in 0..n {
                // No input work (f = 0, M = 0); the work by Simpson over the step.
                let mid =
                    step_taut_external(&p, &s, 0.0, &Vector3::zeros(), Some(&drag), &Vector3::zeros(), &External::default(), 0.5 * h).0;
                let next = step_taut_external(&p, &s, 0.0, &Vector3::zeros(), Some(&drag), &Vector3::zeros(), &External::default(), h).0;
                work += h / 6.0 * (power(&s) + 4.0 * power(&mid) + power(&next));
                s = next;
            }
            (energy(&p, &s) - e0, work)
        };
        let (de1, w1) = balance(2e-3);
        let (de2, w2) = balance(1e-3);
        assert!(w1 < -1e-3, "drag did work {w1}");
        // Both errors (RK4 and Simpson) are fourth order: the mismatch falls ≥ 8× per halving.
        let (m1, m2) = ((de1 - w1).abs(), (de2 - w2).abs());
        assert!(m2 < 1e-7 * w2.abs() || m1 / m2 > 8.0, "mismatch {m1:e} -> {m2:e} (work {w2})");
        assert!(m2 < 1e-6 * w2.abs(), "ΔE {de2} vs drag work {w2}");
    }
}

//! The two other tracking goals of Section IV: the load attitude `q_d(t)` (the inner loop
//! of C_O with q_c given instead of computed, Steps 2-5) and the quadrotor attitude
//! `R_d(t)` (Step 5 alone, Prop. 1).

use super::errors::TrackingErrors;
use super::{steps, Controller, Gains, GainsOf, Internals, LawOutput, Memory};
use crate::error::{fmt_vec, Error, Result};
use crate::math::e3;
use crate::params::Params;
use crate::state::{TautState, MANIFOLD_TOL};
use nalgebra::{Matrix3, Vector3};
use std::sync::Arc;

/// A desired load attitude: `q_d(t)` (unit, world), `q̇_d` (1/s), `q̈_d` (1/s²).
pub trait LoadAttitudeReference: Send + Sync {
    /// `(q_d, q̇_d, q̈_d)` at time `t` (s).
    fn at(&self, t: f64) -> [Vector3<f64>; 3];
}

/// A desired quadrotor attitude with its thrust: `R_d(t)` (body to world), `Ω_d` (rad/s,
/// body), `Ω̇_d` (rad/s², body) and the thrust `f_d` (N) to apply.
pub trait AttitudeReference: Send + Sync {
    /// `(R_d, Ω_d, Ω̇_d, f_d)` at time `t` (s).
    fn at(&self, t: f64) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64);
}

/// What every controller of this crate carries besides its law: the model, the gains, the
/// hold-compensation switch, the memory and the last errors.
#[derive(Clone)]
pub(crate) struct Base {
    pub(crate) model: Params,
    pub(crate) gains: Gains,
    pub(crate) hold_compensation: bool,
    pub(crate) memory: Memory,
    pub(crate) errors: TrackingErrors,
    /// `gains.applied()`, computed once.
    applied: (f64, f64),
}

impl Base {
    pub(crate) fn new(model: Params, gains: Gains, hold_compensation: bool) -> Result<Self> {
        let gains = gains.validate()?;
        Ok(Base { model, gains, hold_compensation, memory: Memory::default(), errors: TrackingErrors::default(), applied: gains.applied() })
    }

    /// The gains in the scalar `T` ([`Gains::cast`], the applied ratios not recomputed).
    #[inline(always)]
    pub(crate) fn gains_of<T: crate::math::Real>(&self) -> GainsOf<T> {
        self.gains.cast_applied(self.applied)
    }
}

/// The [`Controller`] methods that read and write a controller's [`Base`] (`self.base`).
macro_rules! base_methods {
    () => {
        fn memory(&self) -> Memory {
            self.base.memory
        }
        fn set_memory(&mut self, mem: Memory, errors: TrackingErrors) {
            self.base.memory = mem;
            self.base.errors = errors;
        }
        fn errors(&self) -> TrackingErrors {
            self.base.errors
        }
        fn model(&self) -> Option<&Params> {
            Some(&self.base.model)
        }
        fn hold_compensation(&self) -> bool {
            self.base.hold_compensation
        }
    };
}
pub(crate) use base_methods;

/// Tracks a load attitude `q_d(t)` (goal (b) of the paper): Steps 2-5 of C_O with the
/// commanded cable direction `q_c := q_d(t)`. There is no load-position loop: `W1 = g e3`
/// (no commanded load acceleration), so `u∥` holds the nominal tension while `u⊥` steers
/// the cable, and the load's position is left free.
#[derive(Clone)]
pub struct LoadAttitudeController {
    base: Base,
    reference: Arc<dyn LoadAttitudeReference>,
}

/// Tracks a quadrotor attitude `R_d(t)` with a given thrust (goal (a), Prop. 1): the
/// moment of Step 5, `M = Ω × JΩ + J W2 − T ρ`, where `W2` is the attitude feedback of
/// eq. 23 and `T` the tension the model predicts when `Ω̇ = W2` (this is eq. 31's
/// `A21 W1 + A22 W2 − G2 u∥ − d2` with the load-side terms taken from the model, so the
/// cable's moment on the body is cancelled).
#[derive(Clone)]
pub struct QuadAttitudeController {
    base: Base,
    reference: Arc<dyn AttitudeReference>,
}

macro_rules! attitude_constructors {
    ($name:ident, $reference:ty, $gains:literal) => {
        impl $name {
            #[doc = concat!("A controller for the model `model` (", $gains, " of `gains` used), hold compensation off.")]
            pub fn new(model: Params, reference: Arc<$reference>, gains: Gains) -> Result<Self> {
                Ok($name { base: Base::new(model, gains, false)?, reference })
            }

            /// Turns the hold compensation of control.md §7 (3) on or off (default off).
            pub fn set_hold_compensation(&mut self, on: bool) {
                self.base.hold_compensation = on;
            }
        }
    };
}
attitude_constructors!(LoadAttitudeController, dyn LoadAttitudeReference, "k_q, k_ω, k_R, k_Ω, ε");
attitude_constructors!(QuadAttitudeController, dyn AttitudeReference, "k_R, k_Ω, ε");

/// A load-attitude reference at `t` on its manifold, to the states' tolerance
/// ([`MANIFOLD_TOL`]): `q_d` unit and `q̇_d ⟂ q_d` (a NaN fails too). The law normalises
/// `q_d` within that tolerance; beyond it the reference is not a cable direction.
fn check_load_reference(t: f64, q_d: &Vector3<f64>, q_d_dot: &Vector3<f64>) -> Result<()> {
    let unit = (q_d.norm() - 1.0).abs() <= MANIFOLD_TOL; // false for NaN too
    if !unit {
        return Err(Error::invalid(
            format!("q_d (the reference at t = {t})"),
            fmt_vec(q_d.as_slice()),
            "a unit vector (| |q_d| - 1 | <= 1e-6)",
        ));
    }
    let perpendicular = q_d.dot(q_d_dot).abs() <= MANIFOLD_TOL * q_d_dot.norm().max(1.0);
    if !perpendicular {
        return Err(Error::invalid(
            format!("q_d_dot (the reference at t = {t})"),
            fmt_vec(q_d_dot.as_slice()),
            "perpendicular to q_d (|q_d . q_d_dot| <= 1e-6 max(1, |q_d_dot|))",
        ));
    }
    Ok(())
}

/// An attitude reference `R_d` at `t` in SO(3) to the states' tolerance ([`MANIFOLD_TOL`]):
/// `max|R_dᵀR_d − I| <= 1e-6` and `det R_d > 0` (a NaN fails too).
fn check_rotation_reference(t: f64, rot_d: &Matrix3<f64>) -> Result<()> {
    let err = (rot_d.transpose() * rot_d - Matrix3::identity()).amax();
    match err <= MANIFOLD_TOL && rot_d.determinant() > 0.0 {
        true => Ok(()),
        false => Err(Error::invalid(
            format!("R_d (the reference at t = {t}, rows)"),
            fmt_vec(rot_d.transpose().as_slice()),
            "a rotation (max|R_d^T R_d - I| <= 1e-6, det R_d > 0)",
        )),
    }
}

impl Controller for LoadAttitudeController {
    base_methods!();

    fn law(&self, t: f64, s: &TautState, mem: &Memory) -> Result<LawOutput> {
        let (p, k) = (&self.base.model.cast::<f64>(), &self.base.gains_of::<f64>());
        let [q_c, q_d_dot, q_d_ddot] = self.reference.at(t);
        check_load_reference(t, &q_c, &q_d_dot)?;
        let q_c = q_c / q_c.norm();
        let w1 = p.gravity * e3();
        let w2 = mem.w2c.unwrap_or_else(Vector3::zeros);
        let c = steps::cable_terms(p, s);
        let (_, u_par) = steps::parallel_input(p, s, &c, &w1, &w2);
        let (u_perp, e_q, e_qdot) = steps::perpendicular_input(k, p, s, &c, &q_c, &q_d_dot, &q_d_ddot);
        let (thrust, rot_c) = steps::thrust_and_attitude(p, s, &u_par, &u_perp, &Vector3::x(), "e1")?;
        // Without a flat reference the commanded attitude carries no feed-forward rate.
        let (w2c, e_r, e_omega) = steps::attitude_wrench(k, s, &rot_c, &Vector3::zeros(), &Vector3::zeros());
        let moment = steps::moment(p, s, &c, &w1, &w2c, &u_par);
        super::check_input(thrust, &moment)?;
        let internals = Internals {
            position_loop: false,
            q_c: Some(q_c),
            rot_c: Some(rot_c),
            w2c: Some(w2c),
            u_par: Some(u_par),
            u_perp: Some(u_perp),
        };
        let errors = TrackingErrors { e_q, e_qdot, e_r, e_omega, ..TrackingErrors::default() };
        Ok(LawOutput { thrust, moment, w2c: Some(w2c), errors, internals })
    }
}

impl Controller for QuadAttitudeController {
    base_methods!();

    fn law(&self, t: f64, s: &TautState, _mem: &Memory) -> Result<LawOutput> {
        let p = &self.base.model.cast::<f64>();
        let (rot_d, om_d, om_d_dot, thrust) = self.reference.at(t);
        check_rotation_reference(t, &rot_d)?;
        let (w2, e_r, e_omega) = steps::attitude_wrench(&self.base.gains_of(), s, &rot_d, &om_d, &om_d_dot);
        let c = steps::cable_terms(p, s);
        let b3 = s.rot.column(2).into_owned();
        // The constraint q·(a_L − a_S) = −L|q̇|² with Ω̇ = W2 gives T.
        let tension = (-c.s_term - thrust * s.q.dot(&b3) / p.quad_mass - c.rho.dot(&w2)) / (1.0 / p.load_mass + 1.0 / p.quad_mass);
        let moment = s.big_omega.cross(&(p.inertia * s.big_omega)) + p.inertia * w2 - tension * c.rho;
        super::check_input(thrust, &moment)?;
        let internals = Internals { rot_c: Some(rot_d), w2c: Some(w2), ..Internals::default() };
        Ok(LawOutput { thrust, moment, w2c: None, errors: TrackingErrors { e_r, e_omega, ..TrackingErrors::default() }, internals })
    }
}

#[cfg(test)]
mod tests {
    //! With the exact moment, the plant's angular acceleration equals the commanded W2.
    use super::*;
    use crate::dynamics::taut_derivative;
    use crate::math::rot_x;

    struct Fixed(Matrix3<f64>);
    impl AttitudeReference for Fixed {
        fn at(&self, _t: f64) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64) {
            (self.0, Vector3::new(0.1, 0.0, 0.2), Vector3::new(0.0, 0.3, 0.0), 6.0)
        }
    }

    #[test]
    fn attitude_controller_makes_the_plant_follow_the_commanded_angular_acceleration() {
        let p = Params::paper();
        let mut c = QuadAttitudeController::new(p, Arc::new(Fixed(rot_x(0.2))), Gains::default()).unwrap();
        let mut s = TautState::paper_initial();
        s.omega = Vector3::new(0.0, 0.3, 0.1);
        s.omega -= s.q * s.q.dot(&s.omega);
        s.big_omega = Vector3::new(0.2, -0.4, 0.1);
        let (f, m) = c.compute(0.0, &s, None).unwrap();
        let (rot_d, om_d, om_d_dot, _) = Fixed(rot_x(0.2)).at(0.0);
        let (w2, _, _) = steps::attitude_wrench(&Gains::default().cast(), &s, &rot_d, &om_d, &om_d_dot);
        let d = taut_derivative(&p, &s, f, &m).0;
        assert!((d.big_omega - w2).norm() < 1e-9 * w2.norm().max(1.0), "Ω̇ = {}, W2 = {}", d.big_omega, w2);
    }
}

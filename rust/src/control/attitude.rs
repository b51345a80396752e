//! The two other tracking goals of Section IV: the load attitude `q_d(t)` (the inner loop
//! of C_O with q_c given instead of computed, Steps 2-5) and the quadrotor attitude
//! `R_d(t)` (Step 5 alone, Prop. 1).

use super::errors::{attitude_error, load_attitude_error, load_rate_error, TrackingErrors};
use super::{Controller, Gains, LawOutput, Memory};
use crate::error::{Error, Result};
use crate::math::e3;
use crate::params::Params;
use crate::state::TautState;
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

/// Attitude feedback of eq. 23 / Step 4: `W2 = −Ω × (RᵀR_cΩ_c) + RᵀR_cΩ̇_c − (k_R/ε²) e_R − (k_Ω/ε) e_Ω`.
fn attitude_wrench(
    g: &Gains,
    s: &TautState,
    rot_c: &Matrix3<f64>,
    om_c: &Vector3<f64>,
    om_c_dot: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let rc = s.rot.transpose() * rot_c;
    let e_r = attitude_error(&s.rot, rot_c);
    let e_om = s.big_omega - rc * om_c;
    let w = -s.big_omega.cross(&(rc * om_c)) + rc * om_c_dot - (g.k_r / (g.eps * g.eps)) * e_r - (g.k_omega / g.eps) * e_om;
    (w, e_r, e_om)
}

/// Tracks a load attitude `q_d(t)` (goal (b) of the paper): Steps 2-5 of C_O with the
/// commanded cable direction `q_c := q_d(t)`. There is no load-position loop: `W1 = g e3`
/// (no commanded load acceleration), so `u∥` holds the nominal tension while `u⊥` steers
/// the cable, and the load's position is left free.
#[derive(Clone)]
pub struct LoadAttitudeController {
    model: Params,
    reference: Arc<dyn LoadAttitudeReference>,
    gains: Gains,
    hold_compensation: bool,
    memory: Memory,
    errors: TrackingErrors,
}

impl LoadAttitudeController {
    /// A load-attitude controller for the model `model` with `gains` (k_q, k_ω, k_R, k_Ω, ε used).
    pub fn new(model: Params, reference: Arc<dyn LoadAttitudeReference>, gains: Gains) -> Result<Self> {
        Ok(LoadAttitudeController {
            model,
            reference,
            gains: gains.validate()?,
            hold_compensation: false,
            memory: Memory::default(),
            errors: TrackingErrors::default(),
        })
    }

    /// Turns the hold compensation of control.md §7 (3) on or off (default off).
    pub fn set_hold_compensation(&mut self, on: bool) {
        self.hold_compensation = on;
    }
}

/// The [`Controller`] methods every memory-carrying controller of this crate shares.
macro_rules! memory_methods {
    () => {
        fn memory(&self) -> Memory {
            self.memory
        }
        fn set_memory(&mut self, mem: Memory, errors: TrackingErrors) {
            self.memory = mem;
            self.errors = errors;
        }
        fn errors(&self) -> TrackingErrors {
            self.errors
        }
        fn model(&self) -> Option<&Params> {
            Some(&self.model)
        }
        fn hold_compensation(&self) -> bool {
            self.hold_compensation
        }
    };
}
pub(crate) use memory_methods;

impl Controller for LoadAttitudeController {
    memory_methods!();

    fn law(&self, t: f64, s: &TautState, mem: &Memory) -> Result<LawOutput> {
        let p = &self.model;
        let k = &self.gains;
        let (m_q, m_l, len, r) = (p.quad_mass, p.load_mass, p.cable_length, p.offset);
        let [q_c, q_d_dot, q_d_ddot] = self.reference.at(t);
        let q_c = q_c / q_c.norm();
        let w1 = p.gravity * e3();
        let q = &s.q;
        let rot = &s.rot;
        let rho = r.cross(&(rot.transpose() * q));
        let q_dot = s.omega.cross(q);
        let centripetal = rot * s.big_omega.cross(&s.big_omega.cross(&r));
        let s_term = q.dot(&centripetal) - len * q_dot.norm_squared();
        let w2 = mem.w2c.unwrap_or_else(Vector3::zeros);
        let n = (m_l + m_q) * w1 - m_q * rho.dot(&w2) * q - m_q * s_term * q;
        let u_par = q * (n.dot(q) / (m_q * len));
        let e_q = load_attitude_error(q, &q_c);
        let e_qdot = load_rate_error(q, &q_dot, &q_c, &q_d_dot);
        let u_perp = k.kq * e_q + k.kw * e_qdot - q.dot(&q_c.cross(&q_d_dot)) * q.cross(&q_dot) - q_c.cross(&q_d_ddot).cross(q)
            + q.cross(&q.cross(&centripetal)) / len;
        let v = m_q * len * (u_par + u_perp);
        let thrust = v.dot(&rot.column(2));
        let b3c = v / v.norm();
        let c = b3c.cross(&Vector3::x());
        if c.norm().is_nan() || c.norm() <= 1e-9 {
            return Err(Error::invalid("commanded thrust direction b3c", crate::params::fmt_vec(b3c.as_slice()), "not parallel to e1"));
        }
        let b1c = -b3c.cross(&c) / c.norm();
        let rot_c = Matrix3::from_columns(&[b1c, b3c.cross(&b1c), b3c]);
        // Without a flat reference the commanded attitude carries no feed-forward rate.
        let (w2c, e_r, e_omega) = attitude_wrench(k, s, &rot_c, &Vector3::zeros(), &Vector3::zeros());
        let moment = s.big_omega.cross(&(p.inertia * s.big_omega))
            + p.inertia * w2c
            + m_q * (-q.dot(&w1) + rho.dot(&w2c) + len * q.dot(&u_par) + s_term) * rho;
        super::check_input(thrust, &moment)?;
        Ok(LawOutput { thrust, moment, w2c: Some(w2c), errors: TrackingErrors { e_q, e_qdot, e_r, e_omega, ..TrackingErrors::default() } })
    }
}

/// Tracks a quadrotor attitude `R_d(t)` with a given thrust (goal (a), Prop. 1): the
/// moment of Step 5, `M = Ω × JΩ + J W2 − T ρ`, where `W2` is the attitude feedback of
/// eq. 23 and `T` the tension the model predicts when `Ω̇ = W2` (this is eq. 31's
/// `A21 W1 + A22 W2 − G2 u∥ − d2` with the load-side terms taken from the model, so the
/// cable's moment on the body is cancelled).
#[derive(Clone)]
pub struct QuadAttitudeController {
    model: Params,
    reference: Arc<dyn AttitudeReference>,
    gains: Gains,
    hold_compensation: bool,
    memory: Memory,
    errors: TrackingErrors,
}

impl QuadAttitudeController {
    /// An attitude controller for the model `model` (k_R, k_Ω, ε of `gains` used).
    pub fn new(model: Params, reference: Arc<dyn AttitudeReference>, gains: Gains) -> Result<Self> {
        Ok(QuadAttitudeController {
            model,
            reference,
            gains: gains.validate()?,
            hold_compensation: false,
            memory: Memory::default(),
            errors: TrackingErrors::default(),
        })
    }

    /// Turns the hold compensation of control.md §7 (3) on or off (default off).
    pub fn set_hold_compensation(&mut self, on: bool) {
        self.hold_compensation = on;
    }
}

impl Controller for QuadAttitudeController {
    memory_methods!();

    fn law(&self, t: f64, s: &TautState, _mem: &Memory) -> Result<LawOutput> {
        let p = &self.model;
        let (rot_d, om_d, om_d_dot, thrust) = self.reference.at(t);
        let (w2, e_r, e_omega) = attitude_wrench(&self.gains, s, &rot_d, &om_d, &om_d_dot);
        let q = &s.q;
        let r = &p.offset;
        let q_b = s.rot.transpose() * q;
        let rho = r.cross(&q_b);
        let q_dot = s.omega.cross(q);
        let b3 = s.rot.column(2).into_owned();
        let centripetal = s.big_omega.cross(&s.big_omega.cross(r));
        // The constraint q·(a_L − a_S) = −L|q̇|² with Ω̇ = W2 gives T.
        let tension = (p.cable_length * q_dot.norm_squared() - thrust * q.dot(&b3) / p.quad_mass - q_b.dot(&centripetal) - rho.dot(&w2))
            / (1.0 / p.load_mass + 1.0 / p.quad_mass);
        let moment = s.big_omega.cross(&(p.inertia * s.big_omega)) + p.inertia * w2 - tension * rho;
        super::check_input(thrust, &moment)?;
        Ok(LawOutput { thrust, moment, w2c: None, errors: TrackingErrors { e_r, e_omega, ..TrackingErrors::default() } })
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
        let (w2, _, _) = attitude_wrench(&Gains::default(), &s, &rot_d, &om_d, &om_d_dot);
        let d = taut_derivative(&p, &s, f, &m).0;
        assert!((d.big_omega - w2).norm() < 1e-9 * w2.norm().max(1.0), "Ω̇ = {}, W2 = {}", d.big_omega, w2);
    }
}

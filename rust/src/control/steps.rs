//! Steps 2-5 of the offset controller (eq. 24-31, control.md §3), one implementation shared
//! by C_O / C_Z ([`super::GeometricController`]) and the attitude-only goals
//! ([`super::LoadAttitudeController`], [`super::QuadAttitudeController`]).
//!
//! Notation of control.md: `q_b = Rᵀq`, `ρ = r × q_b`, `q̇ = ω × q`,
//! `s = q_bᵀ hat(Ω)² r − L‖q̇‖²` (evaluated here as `q · (R hat(Ω)² r) − L‖q̇‖²`).

//!
//! Every step is generic over the scalar (`f64`, or the dual numbers of [`crate::linear`]),
//! with the model and gains cast once by the caller ([`Params::cast`](crate::params::Params::cast),
//! [`Gains::cast`](super::Gains::cast)).

#[cfg(any(doc, test))]
use super::errors::{angular_velocity_error, attitude_error};
use super::errors::{load_attitude_error, load_rate_error};
use super::GainsOf;
use crate::error::{fmt_vec, Error, Result};
use crate::math::{re, Real};
use crate::params::ParamsOf;
use crate::state::TautState;
use nalgebra::{Matrix3, Vector3};

/// The cable and offset quantities that Steps 2, 3 and 5 share, at one state.
#[derive(Debug, Clone, Copy)]
pub struct CableTerms<T = f64> {
    /// `ρ = r × Rᵀq`, body, m.
    pub rho: Vector3<T>,
    /// `q̇ = ω × q`, world, 1/s.
    pub q_dot: Vector3<T>,
    /// `R hat(Ω)² r`, the suspension point's centripetal acceleration, world, m/s².
    pub centripetal: Vector3<T>,
    /// `s = q · (R hat(Ω)² r) − L‖q̇‖²`, m/s².
    pub s_term: T,
}

/// [`CableTerms`] of the state `s` for the controller's model `model`.
#[inline]
pub fn cable_terms<T: Real>(model: &ParamsOf<T>, s: &TautState<T>) -> CableTerms<T> {
    let q = &s.q;
    let q_b = s.rot.transpose() * q;
    let rho = model.offset.cross(&q_b);
    let q_dot = s.omega.cross(q);
    let centripetal = s.rot * s.big_omega.cross(&s.big_omega.cross(&model.offset));
    let s_term = q.dot(&centripetal) - model.cable_length * q_dot.norm_squared();
    CableTerms { rho, q_dot, centripetal, s_term }
}

/// Step 2 (eq. 24-25, A11 at q = q_c): `N = (m_L + m_Q) W1 − m_Q (ρ·W2) q − m_Q s q` and
/// `u∥ = ((N·q)/(m_Q L)) q` (1/s²).
#[inline]
pub fn parallel_input<T: Real>(
    model: &ParamsOf<T>,
    s: &TautState<T>,
    c: &CableTerms<T>,
    w1: &Vector3<T>,
    w2: &Vector3<T>,
) -> (Vector3<T>, Vector3<T>) {
    let (m_q, m_l, len) = (model.quad_mass, model.load_mass, model.cable_length);
    let q = &s.q;
    let n = w1 * (m_l + m_q) - q * (m_q * c.rho.dot(w2)) - q * (m_q * c.s_term);
    let u_par = q * (n.dot(q) / (m_q * len));
    (n, u_par)
}

/// Step 3 (eq. 26, PD sign fixed): `u⊥ = k_q e_q + k_ω e_q̇ − ⟨q, q_c × q̇_d⟩(q × q̇) −
/// (q_c × q̈_d) × q + (1/L) hat(q)² R hat(Ω)² r` (1/s²), with the errors `e_q`, `e_q̇` against
/// the commanded `q_c` (eq. 21). The term `(1/L) hat(q)² R hat(Ω̇) r` is left to the caller.
#[inline]
pub fn perpendicular_input<T: Real>(
    g: &GainsOf<T>,
    model: &ParamsOf<T>,
    s: &TautState<T>,
    c: &CableTerms<T>,
    q_c: &Vector3<T>,
    q_d_dot: &Vector3<T>,
    q_d_ddot: &Vector3<T>,
) -> (Vector3<T>, Vector3<T>, Vector3<T>) {
    let q = &s.q;
    let e_q = load_attitude_error(q, q_c);
    let e_qdot = load_rate_error(q, &c.q_dot, q_c, q_d_dot);
    let u_perp = e_q * g.kq + e_qdot * g.kw - q.cross(&c.q_dot) * q.dot(&q_c.cross(q_d_dot)) - q_c.cross(q_d_ddot).cross(q)
        + hat_q2(q, &c.centripetal) * (T::one() / model.cable_length);
    (u_perp, e_q, e_qdot)
}

/// `hat(q)² a = q × (q × a)`.
#[inline]
pub fn hat_q2<T: Real>(q: &Vector3<T>, a: &Vector3<T>) -> Vector3<T> {
    q.cross(&q.cross(a))
}

/// Step 4 (eq. 27-30): `v = m_Q L (u∥ + u⊥)`, the thrust `f = v · R e3` (N) and the commanded
/// attitude `R_c = [b1c, b3c × b1c, b3c]` with `b3c = v/‖v‖` and `b1c` from the heading
/// `b1d` (world, unit; `heading` names it in the error when b3c is parallel to it).
#[inline(always)]
pub fn thrust_and_attitude<T: Real>(
    model: &ParamsOf<T>,
    s: &TautState<T>,
    u_par: &Vector3<T>,
    u_perp: &Vector3<T>,
    b1d: &Vector3<T>,
    heading: &str,
) -> Result<(T, Matrix3<T>)> {
    let v = (u_par + u_perp) * (model.quad_mass * model.cable_length);
    let b3 = s.rot.column(2).into_owned();
    let thrust = v.dot(&b3);
    // One division per unit vector, then products (a division has ~4x a product's latency
    // and both sit on the chain q_c -> b3c -> b1c -> R_c): `x (1/n)` rounds twice where `x/n`
    // rounds once, i.e. within 1 ulp more of the exact quotient.
    let b3c = v * (T::one() / v.norm());
    let c = b3c.cross(b1d);
    let c_norm = c.norm();
    if re(c_norm).is_nan() || re(c_norm) <= 1e-9 {
        let b3c = b3c.map(re);
        return Err(Error::invalid("commanded thrust direction b3c", fmt_vec(b3c.as_slice()), format!("not parallel to {heading}")));
    }
    let b1c = -b3c.cross(&c) * (T::one() / c_norm);
    Ok((thrust, Matrix3::from_columns(&[b1c, b3c.cross(&b1c), b3c])))
}

/// The feed-forward part of eq. 23, `−Ω × (RᵀR_c Ω_c) + RᵀR_c Ω̇_c` (rad/s², body), for the
/// commanded attitude `rot_c` with rates `om_c` (rad/s) and `om_c_dot` (rad/s²), body.
#[inline]
pub fn feedforward_wrench<T: Real>(s: &TautState<T>, rot_c: &Matrix3<T>, om_c: &Vector3<T>, om_c_dot: &Vector3<T>) -> Vector3<T> {
    feedforward_of(s, &(s.rot.transpose() * rot_c), om_c, om_c_dot)
}

/// [`feedforward_wrench`] with `rc = RᵀR_c` given.
#[inline(always)]
fn feedforward_of<T: Real>(s: &TautState<T>, rc: &Matrix3<T>, om_c: &Vector3<T>, om_c_dot: &Vector3<T>) -> Vector3<T> {
    -s.big_omega.cross(&(rc * om_c)) + rc * om_c_dot
}

/// The attitude feedback of eq. 23 / Step 4, `W2c = −Ω × (RᵀR_cΩ_c) + RᵀR_cΩ̇_c − (k_R/ε²) e_R −
/// (k_Ω/ε) e_Ω` (rad/s², body), with the errors `e_R`, `e_Ω` (eq. 20) against `rot_c`.
///
/// One product `rc = RᵀR_c` serves the feed-forward, `e_R` and `e_Ω`: `R_cᵀR` is `rcᵀ` bit for
/// bit (each entry is the same three products, commuted, summed in the same order), so
/// [`attitude_error`]'s `½ vee(R_cᵀR − RᵀR_c)` is `½ (rc₁₂ − rc₂₁, rc₂₀ − rc₀₂, rc₀₁ − rc₁₀)`
/// exactly (its `vee` of the skew difference doubles and halves, both exact). `e_Ω = Ω −
/// RᵀR_cΩ_c` is eq. 20 with the product associated as `rc Ω_c`, the vector the feed-forward
/// needs anyway: one matrix-vector product instead of the two of
/// [`angular_velocity_error`]'s `Rᵀ(R_c Ω_c)` (the same quantity, rounded differently).
#[inline(always)]
pub fn attitude_wrench<T: Real>(
    g: &GainsOf<T>,
    s: &TautState<T>,
    rot_c: &Matrix3<T>,
    om_c: &Vector3<T>,
    om_c_dot: &Vector3<T>,
) -> (Vector3<T>, Vector3<T>, Vector3<T>) {
    let rc = s.rot.transpose() * rot_c;
    let half: T = crate::math::c(0.5);
    let e_r = Vector3::new(rc[(1, 2)] - rc[(2, 1)], rc[(2, 0)] - rc[(0, 2)], rc[(0, 1)] - rc[(1, 0)]) * half;
    let rc_om = rc * om_c;
    let e_om = s.big_omega - rc_om;
    let w = -s.big_omega.cross(&rc_om) + rc * om_c_dot - e_r * g.k_r_applied - e_om * g.k_omega_applied;
    (w, e_r, e_om)
}

/// Step 5 (eq. 31, expanded): `M = Ω × JΩ + J W2c + m_Q [−(q·W1) + ρ·W2c + L (q·u∥) + s] ρ`
/// (N m, body), i.e. `Ω×JΩ + A21 W1 + A22 W2c − G2 u∥ − d2`.
#[inline(always)]
pub fn moment<T: Real>(
    model: &ParamsOf<T>,
    s: &TautState<T>,
    c: &CableTerms<T>,
    w1: &Vector3<T>,
    w2c: &Vector3<T>,
    u_par: &Vector3<T>,
) -> Vector3<T> {
    let q = &s.q;
    // J's diagonal alone for a diagonal inertia (the sign of a zero entry aside:
    // `ParamsOf::inertia_times`).
    s.big_omega.cross(&model.inertia_times(&s.big_omega))
        + model.inertia_times(w2c)
        + c.rho * (model.quad_mass * (-q.dot(w1) + c.rho.dot(w2c) + model.cable_length * q.dot(u_par) + c.s_term))
}

#[cfg(test)]
mod tests {
    //! `attitude_wrench` shares one product between e_R, e_Ω and the feed-forward: it must give
    //! the bits of the definitions it replaces (eq. 20's `attitude_error`, `feedforward_wrench`)
    //! and eq. 20's `angular_velocity_error` to the rounding of the other association.
    use super::*;
    use crate::control::Gains;
    use crate::math::{rot_x, rot_z};
    use crate::test_support::rounding_bound;

    #[test]
    fn attitude_wrench_is_the_definitions() {
        let g = Gains::default().cast::<f64>();
        let mut s = TautState::paper_initial();
        for i in 0..200 {
            let a = i as f64 * 0.173;
            s.rot = rot_z(a) * rot_x(1.3 - 0.71 * a);
            s.big_omega = Vector3::new(a.sin(), -0.4 * a, 2.0 * a.cos());
            // A commanded attitude near and far from R, with a perturbation off SO(3).
            let rot_c = rot_x(0.2 * a) * rot_z(-a) + Matrix3::from_fn(|r, c| 1e-9 * (r as f64 - c as f64) * a);
            let (om_c, om_c_dot) = (Vector3::new(0.3, -a, 0.1), Vector3::new(a, 0.2, -1.5));
            let (w, e_r, e_om) = attitude_wrench(&g, &s, &rot_c, &om_c, &om_c_dot);
            let e_r_def = attitude_error(&s.rot, &rot_c);
            assert_eq!(e_r, e_r_def, "sample {i}");
            // e_Ω: (RᵀR_c)Ω_c against Rᵀ(R_cΩ_c). Each side is two chained 3-term dot products
            // (6 ops) on entries of |R|, |R_c| <= 1 (to 1e-7) times |Ω_c|; factor 2 for the
            // two sides, 2 for the intermediate sums (up to sqrt(3) |Ω_c|).
            let e_om_def = angular_velocity_error(&s.rot, &s.big_omega, &rot_c, &om_c);
            let tol_om = rounding_bound(6.0, om_c.norm(), 4.0);
            assert!((e_om - e_om_def).amax() <= tol_om, "sample {i}: {e_om} vs {e_om_def}");
            // W2c: the feed-forward and e_R terms are the same bits; the e_Ω term differs by
            // k_Ω/ε times the e_Ω difference, then each of the 3 chained sums rounds anew (|w|).
            let w_def =
                feedforward_wrench(&s, &rot_c, &om_c, &om_c_dot) - e_r_def * (g.k_r / (g.eps * g.eps)) - e_om_def * (g.k_omega / g.eps);
            let tol_w = g.k_omega_applied * tol_om * 2.0 + rounding_bound(3.0, w_def.amax(), 2.0);
            assert!((w - w_def).amax() <= tol_w, "sample {i}: {w} vs {w_def}");
        }
    }
}

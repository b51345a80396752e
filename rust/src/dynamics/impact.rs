//! The slack → taut impact map with the offset (`equations.md` §3, paper Remark 2).
//!
//! When the slack cable reaches its length while separating, an impulse `P` (N s) acts
//! along the cable: `−P q` on the load and `+P q` at the suspension point `S`. The
//! impulse at `S` changes both the quadrotor's velocity and, through the offset, its
//! angular velocity:
//!
//! ```text
//! P = (1 + e) v_rel / (1/m_L + 1/m_Q + cᵀ J⁻¹ c),   c = r × q_b,  q_b = Rᵀ q
//! Δv_L = −P q / m_L,   Δv_Q = P q / m_Q,   ΔΩ = P J⁻¹ c
//! ```
//!
//! after which the separating speed is `−e v_rel`. The two impulses are equal, opposite
//! and on one line (through `S` and the load), so linear momentum and angular momentum
//! about any point are conserved; kinetic energy drops by
//! `(1 − e²) v_rel² / (2 (1/m_L + 1/m_Q + cᵀJ⁻¹c))`.

use super::slack::{cable_direction, suspension_point};
use crate::error::fmt_vec;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::state::SlackState;
use nalgebra::{Matrix3, Vector3};

/// The effective inverse mass `1/m_L + 1/m_Q + cᵀ J⁻¹ c` (1/kg) of the cable direction
/// `q` (world, unit) for the attitude `rot` (body to world), `c = r × Rᵀq` (m, body).
/// Always ≥ `1/m_L + 1/m_Q > 0`. The same quantity is the denominator of the taut tension.
#[inline]
pub fn effective_inverse_mass(p: &Params, rot: &Matrix3<f64>, q: &Vector3<f64>) -> f64 {
    let c = p.offset.cross(&(rot.transpose() * q));
    1.0 / p.load_mass + 1.0 / p.quad_mass + c.dot(&(p.inertia_inv * c))
}

/// Applies the impact map (`equations.md` §3) to the slack state `s` and returns the
/// state just after (slack layout; positions and `R` unchanged) and the impulse `P`
/// (N s; positive pulls the load towards `S`).
///
/// `q = (x_L − x_S)/|x_L − x_S|` (world) and `v_rel = q·(v_L − v_S)` (m/s) are taken from
/// `s`. The map is applied as written: it is meant for the guard (`|x_L − x_S| = L`,
/// `v_rel > 0`), where `P ≥ 0`; elsewhere it still removes `(1 + e) v_rel` of separating
/// speed, which for `v_rel < 0` is a push that a cable cannot give.
///
/// `restitution` is `e ∈ [0, 1]`: 0 is the perfectly inelastic cable (after the jump
/// `v_rel = 0` and [`to_taut`](super::slack::to_taut) loses nothing), 1 is elastic.
///
/// # Errors
/// `restitution` outside `[0, 1]` or not finite; the load on the suspension point (the
/// cable direction is undefined).
///
/// ```
/// use offsetquad::{Params, TautState};
/// use offsetquad::dynamics::{impact::impact, slack::{to_slack, separation_speed}};
/// use nalgebra::Vector3;
/// let p = Params::paper();
/// let mut xs = to_slack(&p, &TautState::hover(Vector3::zeros(), 0.0));
/// xs.v_l = Vector3::new(0.0, 0.0, -2.0);        // the load falling away from S
/// let (after, impulse) = impact(&p, &xs, 0.0).unwrap();
/// assert!(impulse > 0.0);
/// approx::assert_relative_eq!(separation_speed(&p, &after), 0.0, epsilon = 1e-14);
/// ```
pub fn impact(p: &Params, s: &SlackState, restitution: f64) -> Result<(SlackState, f64)> {
    if !(0.0..=1.0).contains(&restitution) {
        return Err(Error::invalid("restitution", restitution, "in [0, 1] (0 inelastic, 1 elastic)"));
    }
    let q = cable_direction(p, s).ok_or_else(|| {
        Error::invalid(
            "state",
            format!("x_L - x_S = {}", fmt_vec((s.x_l - suspension_point(p, s).0).as_slice())),
            "a load away from the suspension point (the cable direction is undefined)",
        )
    })?;
    let (_, v_s) = suspension_point(p, s);
    let v_rel = q.dot(&(s.v_l - v_s));
    let c = p.offset.cross(&(s.rot.transpose() * q));
    let j_inv_c = p.inertia_inv * c;
    let impulse = (1.0 + restitution) * v_rel / (1.0 / p.load_mass + 1.0 / p.quad_mass + c.dot(&j_inv_c));
    let after = SlackState {
        v_l: s.v_l - q * (impulse / p.load_mass),
        v_q: s.v_q + q * (impulse / p.quad_mass),
        big_omega: s.big_omega + j_inv_c * impulse,
        ..*s
    };
    Ok((after, impulse))
}

#[cfg(test)]
mod tests {
    //! The impact conserves momentum, loses the predicted kinetic energy, and leaves the
    //! separating speed at `−e v_rel`.
    use super::*;
    use crate::dynamics::slack::{
        separation_speed, slack_angular_momentum, slack_centre_of_mass, slack_energy, slack_linear_momentum, to_slack,
    };
    use crate::math::{rot_x, rot_z};
    use crate::state::TautState;
    use crate::test_support::rounding_bound;

    /// A slack state at full cable length, separating at about 1.5 m/s, with spin.
    fn at_guard(p: &Params) -> SlackState {
        let q = Vector3::new(0.4, 0.1, -0.9).normalize();
        let s = TautState {
            x_l: Vector3::new(0.2, -0.1, 1.0),
            v_l: Vector3::zeros(),
            q,
            omega: Vector3::zeros(),
            rot: rot_x(0.3) * rot_z(1.0),
            big_omega: Vector3::new(0.3, -0.6, 1.5),
        };
        let mut xs = to_slack(p, &s);
        xs.v_l += Vector3::new(0.3, -0.5, 0.2) + 1.5 * q;
        xs
    }

    #[test]
    fn energy_drops_by_the_closed_form_and_momentum_is_conserved() {
        let p = Params::paper();
        let xs = at_guard(&p);
        let v_rel = separation_speed(&p, &xs);
        let q = cable_direction(&p, &xs).unwrap();
        let m_inv = effective_inverse_mass(&p, &xs.rot, &q);
        // Sizes: the energy, the speeds, the momenta m |v| and the moment arms about the CoM.
        let e_size = slack_energy(&p, &xs).abs() + 0.5 * (p.load_mass * xs.v_l.norm_squared() + p.quad_mass * xs.v_q.norm_squared());
        let speed = xs.v_l.norm() + xs.v_q.norm() + xs.big_omega.norm() * p.offset.norm();
        let o = slack_centre_of_mass(&p, &xs);
        let arm = (xs.x_l - o).norm().max((xs.x_q - o).norm());
        for e in [0.0, 0.3, 1.0] {
            let (after, impulse) = impact(&p, &xs, e).unwrap();
            let mom = p.load_mass * xs.v_l.norm() + p.quad_mass * xs.v_q.norm() + impulse.abs();
            let drop = slack_energy(&p, &xs) - slack_energy(&p, &after);
            let want = (1.0 - e * e) * v_rel * v_rel / (2.0 * m_inv);
            // Two energies of ~10 terms (squares 3, inertia 9, potential) of size e_size.
            assert!((drop - want).abs() < rounding_bound(20.0, e_size, 4.0), "e = {e}: energy drop {drop}, closed form {want}");
            // The same formula on the same operands as in impact, (1 + e), product, quotient: 3.
            assert!((impulse - (1.0 + e) * v_rel / m_inv).abs() < rounding_bound(3.0, impulse.abs(), 4.0));
            // v + P q / m (3), v_S (R (Omega x r): 5), difference and dot (4), twice: 24 on |v|.
            let dv = (separation_speed(&p, &after) + e * v_rel).abs();
            assert!(dv < rounding_bound(24.0, speed, 4.0), "v_rel after {}", separation_speed(&p, &after));
            // m v + P q / m per velocity (3), the two-term sum (2): size m |v|.
            let dp = (slack_linear_momentum(&p, &after) - slack_linear_momentum(&p, &xs)).amax();
            assert!(dp < rounding_bound(5.0, mom, 4.0), "linear momentum change {dp:e}");
            // Besides the linear part (5): the arms' crosses (2); R J Omega (6) on |J Omega| + |P r|.
            let spin = (p.inertia * xs.big_omega).norm() + impulse.abs() * p.offset.norm();
            let dl = (slack_angular_momentum(&p, &after, &o) - slack_angular_momentum(&p, &xs, &o)).amax();
            let dl_tol = rounding_bound(7.0, arm * mom, 4.0) + rounding_bound(6.0, spin, 4.0);
            assert!(dl < dl_tol, "angular momentum change about the CoM {dl:e}");
        }
    }

    #[test]
    fn restitution_outside_zero_one_is_refused() {
        let p = Params::paper();
        let xs = at_guard(&p);
        for e in [-0.1, 1.5, f64::NAN] {
            let msg = impact(&p, &xs, e).unwrap_err().to_string();
            assert!(msg.starts_with("restitution must be in [0, 1]"), "{msg}");
        }
        let mut on_s = xs;
        on_s.x_l = suspension_point(&p, &xs).0;
        assert!(impact(&p, &on_s, 0.0).is_err());
    }
}

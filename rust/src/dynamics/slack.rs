//! Slack-cable flight (paper eq. 12-14) and the maps between the taut and slack layouts
//! (`equations.md` §3).
//!
//! With zero tension the load and the quadrotor fly independently:
//!
//! ```text
//! ẋ_L = v_L,   m_L (v̇_L + g e3) = 0                 (12)
//! ẋ_Q = v_Q,   m_Q (v̇_Q + g e3) = f R e3            (13)
//! Ṙ = R hat(Ω),   J Ω̇ = M − Ω × J Ω                 (14, printed with `hat(Ω)` for `Ω̇`)
//! ```
//!
//! The cable constrains nothing until `|x_L − x_S| = L` again, with the suspension point
//! `x_S = x_Q + R r` and its velocity `v_S = v_Q + R hat(Ω) r` (world).

use crate::error::{check_finite, Error, Result};
use crate::integrate::rk4;
use crate::math::{e3, hat, orthogonality_error, reorthonormalize};
use crate::params::Params;
use crate::state::{SlackState, TautState};
use nalgebra::Vector3;

/// Time derivative of a slack state (paper eq. 12-14), in the same structure as the state:
/// `x_l` holds `v_L`, `v_l` holds `v̇_L = −g e3`, `x_q` holds `v_Q`,
/// `v_q` holds `v̇_Q = (f/m_Q) R e3 − g e3`, `rot` holds `Ṙ = R hat(Ω)` and `big_omega`
/// holds `Ω̇ = J⁻¹ (M − Ω × J Ω)` (body, rad/s²).
///
/// `thrust` is `f` (N, along `b3 = R e3`), `moment` is `M` (N m, body).
///
/// ```
/// use offsetquad::{Params, SlackState};
/// use offsetquad::dynamics::slack::{slack_derivative, to_slack};
/// use nalgebra::Vector3;
/// let p = Params::paper();
/// let xs = to_slack(&p, &offsetquad::TautState::hover(Vector3::zeros(), 0.0));
/// let d = slack_derivative(&p, &xs, p.quad_mass * p.gravity, &Vector3::zeros());
/// approx::assert_relative_eq!(d.v_l, -p.gravity * Vector3::z(), epsilon = 1e-15);
/// approx::assert_relative_eq!(d.v_q, Vector3::zeros(), epsilon = 1e-15);
/// ```
#[inline]
pub fn slack_derivative(p: &Params, s: &SlackState, thrust: f64, moment: &Vector3<f64>) -> SlackState {
    let b3 = s.rot.column(2).into_owned();
    SlackState {
        x_l: s.v_l,
        v_l: -p.gravity * e3(),
        x_q: s.v_q,
        v_q: b3 * (thrust / p.quad_mass) - p.gravity * e3(),
        rot: s.rot * hat(&s.big_omega),
        big_omega: p.inertia_inv * (moment - s.big_omega.cross(&(p.inertia * s.big_omega))),
    }
}

/// One RK4 step (s) of the slack dynamics with `thrust` (N) and `moment` (N m, body) held,
/// followed by re-orthonormalising `R`. The translational parts are integrated exactly
/// (RK4 is exact for the parabolas of eq. 12-13 while `R` is constant).
#[inline]
pub fn step_slack(p: &Params, s: &SlackState, thrust: f64, moment: &Vector3<f64>, dt: f64) -> SlackState {
    let x = rk4(s, dt, |y| slack_derivative(p, y, thrust, moment));
    SlackState { rot: reorthonormalize(&x.rot), ..x }
}

/// The suspension point `x_S = x_Q + R r` (m) and its velocity `v_S = v_Q + R hat(Ω) r`
/// (m/s), both world frame.
#[inline]
pub fn suspension_point(p: &Params, s: &SlackState) -> (Vector3<f64>, Vector3<f64>) {
    (s.x_q + s.rot * p.offset, s.v_q + s.rot * s.big_omega.cross(&p.offset))
}

/// The vector `x_L − x_S` from the suspension point to the load (m, world); the cable
/// is taut-length when its norm is `L`.
#[inline]
pub fn cable_vector(p: &Params, s: &SlackState) -> Vector3<f64> {
    s.x_l - suspension_point(p, s).0
}

/// The unit direction `(x_L − x_S)/|x_L − x_S|` (world), or `None` when the load sits
/// on the suspension point (closer than `1e-12 L`) and the direction is undefined.
#[inline]
pub fn cable_direction(p: &Params, s: &SlackState) -> Option<Vector3<f64>> {
    let d = cable_vector(p, s);
    let n = d.norm();
    (n > 1e-12 * p.cable_length).then(|| d / n)
}

/// The separating speed `v_rel = q · (v_L − v_S)` (m/s) along the unit cable direction
/// `q = (x_L − x_S)/|x_L − x_S|`: the rate of change of `|x_L − x_S|`. Zero when the
/// direction is undefined.
#[inline]
pub fn separation_speed(p: &Params, s: &SlackState) -> f64 {
    match cable_direction(p, s) {
        Some(q) => q.dot(&(s.v_l - suspension_point(p, s).1)),
        None => 0.0,
    }
}

/// Taut layout → slack layout: `x_Q = x_L − L q − R r` (eq. 1) and
/// `v_Q = v_L − L q̇ − R hat(Ω) r`; `x_L, v_L, R, Ω` are copied. Exact (no information lost).
#[inline]
pub fn to_slack(p: &Params, s: &TautState) -> SlackState {
    SlackState { x_l: s.x_l, v_l: s.v_l, x_q: s.quad_position(p), v_q: s.quad_velocity(p), rot: s.rot, big_omega: s.big_omega }
}

/// Slack layout → taut layout: `q = (x_L − x_S)/|x_L − x_S|` and
/// `ω = q × (v_L − v_S)/L` (world, rad/s), with `x_L, v_L, R, Ω` copied.
///
/// Two things are lost, by design (it is a projection onto the taut manifold):
/// - the radial relative velocity `v_rel = q·(v_L − v_S)`: only the part of `v_L − v_S`
///   perpendicular to `q` is kept (`q × ((v_L − v_S) × q) = L ω × q`);
/// - the gap `L − |x_L − x_S|`: the taut state implies `x_Q = x_L − L q − R r`, so a
///   slack quadrotor position closer to the load is not kept.
///
/// The load is the anchor: `x_L` and `v_L` are unchanged. At the slack → taut guard
/// (`|x_L − x_S| = L`) after an inelastic [`impact`](super::impact::impact) (`v_rel = 0`)
/// nothing is lost. If the load sits on the suspension point (no direction, see
/// [`cable_direction`]) the hanging direction `q = −e3` is used.
#[inline]
pub fn to_taut(p: &Params, s: &SlackState) -> TautState {
    let q = cable_direction(p, s).unwrap_or(-e3());
    let (_, v_s) = suspension_point(p, s);
    TautState { x_l: s.x_l, v_l: s.v_l, q, omega: q.cross(&(s.v_l - v_s)) / p.cable_length, rot: s.rot, big_omega: s.big_omega }
}

/// Checks that a slack state is finite and that `R` is a rotation to `tol`
/// (`‖RᵀR − I‖` max entry, `det R > 0`); errors name the argument `name` as the caller
/// spells it: `name[3]`, `R (name[12:21])` (`state` for `hybrid_step`, `xs` for the slack
/// functions).
pub fn check_slack(s: &SlackState, tol: f64, name: &str) -> Result<()> {
    if !s.is_finite() {
        check_finite(name, &s.to_array())?;
    }
    let oe = orthogonality_error(&s.rot);
    let det = s.rot.determinant();
    if oe > tol || det < 0.0 {
        return Err(Error::invalid(
            format!("R ({name}[12:21])"),
            format!("|R^T R - I| = {oe:e}, det = {det}"),
            format!("a rotation matrix (to {tol:e})"),
        ));
    }
    Ok(())
}

/// How far beyond its length `L` a slack cable may be given, relative to `L`: a hybrid run
/// or step refuses a slack state with `|x_L − x_S| > (1 + REACH_TOL) L` (the snap taut
/// would move the quadrotor by the excess). The integrator itself leaves at most one
/// step's travel beyond `L`, and only after the per-step event cap (1e-4 L measured).
pub const REACH_TOL: f64 = 1e-3;

/// `|x_L − x_S|` (m) of the slack state `s` when it is beyond the cable's reach (more than
/// `(1 + REACH_TOL) L`), else `None`.
pub fn beyond_reach(p: &Params, s: &SlackState) -> Option<f64> {
    let d = cable_vector(p, s).norm();
    (d > (1.0 + REACH_TOL) * p.cable_length).then_some(d)
}

/// Checks that the cable of the slack state `s` is not stretched beyond `L` (see
/// [`REACH_TOL`]): the load within reach of the suspension point. `name` is the argument
/// that holds `s` (`state`): the error names its entries.
pub fn check_cable_reach(p: &Params, s: &SlackState, name: &str) -> Result<()> {
    if let Some(d) = beyond_reach(p, s) {
        return Err(Error::invalid(
            format!("|x_L - x_S| of the slack {name} (x_L = {name}[0:3], x_S = {name}[6:9] + R r)"),
            format!("{d} m"),
            format!("at most the cable length L = {} m (to {REACH_TOL:e} L): the load must be within the cable's reach", p.cable_length),
        ));
    }
    Ok(())
}

/// Total mechanical energy of a slack state (J):
/// `½ m_Q |v_Q|² + ½ Ωᵀ J Ω + ½ m_L |v_L|² + g (m_Q z_Q + m_L z_L)`, the same expression
/// as the taut [`energy`](super::taut::energy), so the two agree through [`to_slack`].
pub fn slack_energy(p: &Params, s: &SlackState) -> f64 {
    0.5 * p.quad_mass * s.v_q.norm_squared()
        + 0.5 * s.big_omega.dot(&(p.inertia * s.big_omega))
        + 0.5 * p.load_mass * s.v_l.norm_squared()
        + p.gravity * (p.quad_mass * s.x_q.z + p.load_mass * s.x_l.z)
}

/// Total linear momentum `m_Q v_Q + m_L v_L` of a slack state, kg m/s, world.
pub fn slack_linear_momentum(p: &Params, s: &SlackState) -> Vector3<f64> {
    p.quad_mass * s.v_q + p.load_mass * s.v_l
}

/// Total angular momentum of a slack state about the world point `point` (m),
/// kg m²/s, world: `m_Q (x_Q − o) × v_Q + m_L (x_L − o) × v_L + R J Ω`.
pub fn slack_angular_momentum(p: &Params, s: &SlackState, point: &Vector3<f64>) -> Vector3<f64> {
    p.quad_mass * (s.x_q - point).cross(&s.v_q) + p.load_mass * (s.x_l - point).cross(&s.v_l) + s.rot * (p.inertia * s.big_omega)
}

/// The system's centre of mass `(m_Q x_Q + m_L x_L)/(m_Q + m_L)` of a slack state, m, world.
pub fn slack_centre_of_mass(p: &Params, s: &SlackState) -> Vector3<f64> {
    (p.quad_mass * s.x_q + p.load_mass * s.x_l) / p.total_mass()
}

#[cfg(test)]
mod tests {
    //! Free flight conserves energy; the layout maps are inverse on the taut manifold.
    use super::*;
    use crate::dynamics::taut::{angular_momentum, energy, linear_momentum};
    use crate::math::{rot_x, rot_z};
    use crate::test_support::rounding_bound;

    fn swinging() -> TautState {
        let q = Vector3::new(0.3, -0.2, -0.9).normalize();
        let w = Vector3::new(0.7, 1.1, -0.4);
        TautState {
            x_l: Vector3::new(0.1, 0.2, 1.5),
            v_l: Vector3::new(0.4, -0.3, 0.8),
            q,
            omega: w - q * q.dot(&w),
            rot: rot_x(0.4) * rot_z(-0.8),
            big_omega: Vector3::new(0.5, -1.2, 2.0),
        }
    }

    #[test]
    fn to_taut_inverts_to_slack_on_the_taut_manifold() {
        let p = Params::paper();
        let s = swinging();
        let back = to_taut(&p, &to_slack(&p, &s));
        let err = (back.to_array().iter().zip(s.to_array().iter())).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        // Positions: x_Q = x_L − L q − R r and back (R r 3, differences 4, the norm and
        // division 5); velocities likewise (crosses 6, differences 4, the cable rate 3): 12 ops
        // on the largest position or velocity.
        let pos = s.x_l.norm() + p.cable_length + p.offset.norm();
        let vel = s.v_l.norm() + p.cable_length * s.omega.norm() + s.big_omega.norm() * p.offset.norm();
        let err_tol = rounding_bound(12.0, pos.max(vel), 2.0);
        assert!(err < err_tol, "max |to_taut(to_slack(s)) - s| = {err:e}, bound {err_tol:e}");
        let xs = to_slack(&p, &s);
        // x_L - x_Q - R r (R r: 3, two differences 2) and the norm (4), on |x_L| + L.
        let len_tol = rounding_bound(9.0, s.x_l.norm() + p.cable_length, 4.0);
        assert!((cable_vector(&p, &xs).norm() - p.cable_length).abs() < len_tol);
        // q · (v_L − v_S), zero in exact arithmetic: v_S from v_Q and R(Ω × r) (9), the difference
        // (3) and the dot (3), on the velocity scale.
        assert!(separation_speed(&p, &xs).abs() < rounding_bound(15.0, vel, 2.0), "v_rel = {:e}", separation_speed(&p, &xs));
    }

    #[test]
    fn energy_and_momentum_agree_with_the_taut_expressions() {
        let p = Params::paper();
        let s = swinging();
        let xs = to_slack(&p, &s);
        // Two energies, each ½ m |v|² (v_Q rebuilt: 9, squared: doubles it) + ½ ΩᵀJΩ (8) +
        // m g z (2 each) + sums (4): 32 ops on the sum of the terms' magnitudes.
        let pos = s.x_l.norm() + p.cable_length + p.offset.norm();
        let vel = s.v_l.norm() + p.cable_length * s.omega.norm() + s.big_omega.norm() * p.offset.norm();
        let e_terms = p.total_mass() * (p.gravity * pos + vel * vel) + s.big_omega.norm() * (p.inertia * s.big_omega).norm();
        assert!((slack_energy(&p, &xs) - energy(&p, &s)).abs() < rounding_bound(32.0, e_terms, 2.0));
        // v_Q = v_L - L (omega x q) - R (Omega x r) (cross 2, R 3, differences 2) and m v sums (2).
        let mom = p.load_mass * s.v_l.norm()
            + p.quad_mass * (s.v_l.norm() + p.cable_length * s.omega.norm() + s.big_omega.norm() * p.offset.norm());
        assert!((slack_linear_momentum(&p, &xs) - linear_momentum(&p, &s)).amax() < rounding_bound(9.0, mom, 4.0));
        let o = Vector3::new(1.0, -2.0, 0.5);
        // (x − o) × m v (positions 5, velocities 9, cross 3) and R J Ω (6), sums (2): 25 ops on
        // the total mass times (|x| + |o|) times the velocity scale, plus |J Ω|.
        let l_scale = p.total_mass() * (pos + o.norm()) * vel + (p.inertia * s.big_omega).norm();
        assert!((slack_angular_momentum(&p, &xs, &o) - angular_momentum(&p, &s, &o)).amax() < rounding_bound(25.0, l_scale, 2.0));
    }

    #[test]
    fn free_flight_conserves_energy() {
        let p = Params::paper();
        let mut xs = to_slack(&p, &swinging());
        let e0 = slack_energy(&p, &xs);
        for _ in 0..2000 {
            xs = step_slack(&p, &xs, 0.0, &Vector3::zeros(), 1e-3);
        }
        let rel = (slack_energy(&p, &xs) - e0).abs() / e0.abs();
        assert!(rel < 1e-11, "relative energy drift over 2 s = {rel:e}, bound 1e-11");
        // One final Newton-Schulz pass (x e: 3, subtraction 1) and the check R^T R (3); |R| = 1.
        assert!(orthogonality_error(&xs.rot) < rounding_bound(7.0, 1.0, 4.0));
    }

    #[test]
    fn a_thrust_free_quadrotor_and_the_load_fall_on_exact_parabolas() {
        let p = Params::paper();
        let x0 = to_slack(&p, &swinging());
        let t = 0.3;
        let mut xs = x0;
        for _ in 0..30 {
            xs = step_slack(&p, &xs, 0.0, &Vector3::zeros(), t / 30.0);
        }
        let want = x0.x_l + x0.v_l * t - 0.5 * p.gravity * t * t * e3();
        // RK4 is exact on a parabola; each of the 30 steps rounds its 4 axpys on x and v (8
        // ops), the closed form 5 more: 245 ops on |x| + |v| t + g t² (factor 1: eps per op).
        let tol = |x: &Vector3<f64>, v: &Vector3<f64>| rounding_bound(245.0, x.norm() + v.norm() * t + p.gravity * t * t, 1.0);
        assert!((xs.x_l - want).amax() < tol(&x0.x_l, &x0.v_l), "{:e}", (xs.x_l - want).amax());
        let want_q = x0.x_q + x0.v_q * t - 0.5 * p.gravity * t * t * e3();
        assert!((xs.x_q - want_q).amax() < tol(&x0.x_q, &x0.v_q));
    }

    #[test]
    fn slack_states_with_a_bad_rotation_are_refused() {
        let p = Params::paper();
        let mut xs = to_slack(&p, &swinging());
        assert!(check_slack(&xs, 1e-12, "state").is_ok());
        xs.rot *= 1.01;
        let e = check_slack(&xs, 1e-6, "state").unwrap_err().to_string();
        assert!(e.starts_with("R (state[12:21])"), "{e}");
        let e = check_slack(&xs, 1e-6, "xs").unwrap_err().to_string();
        assert!(e.starts_with("R (xs[12:21])"), "{e}");
    }
}

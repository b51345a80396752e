//! Taut-cable dynamics of the offset quadrotor–load system (paper eq. 7-11,
//! as corrected in `equations.md` §2), evaluated in closed form.
//!
//! The paper's coupled form `A [ẍ_L + g e3; Ω̇] = G u∥ + d + [0; M − Ω × JΩ]` is equivalent
//! to the Newton–Euler form with the tension `T` as the constraint force:
//!
//! ```text
//! m_Q a_Q = f b3 − m_Q g e3 + T q          (quadrotor, force at S)
//! J Ω̇ + Ω × JΩ = M + T ρ,  ρ = r × q_b    (moment of T q about the CoM, q_b = Rᵀq)
//! m_L a_L = −T q − m_L g e3                (load)
//! q · (a_L − a_S) = −L |q̇|²               (second derivative of |x_L − x_S| = L)
//! ```
//!
//! with `a_S = a_Q + R (hat(Ω)² + hat(Ω̇)) r`. Eliminating gives `T` in closed form with the
//! effective inverse mass `1/m_L + 1/m_Q + ρᵀJ⁻¹ρ > 0`, so the step needs no linear solve.

use crate::math::Real;
use crate::params::{Params, ParamsOf};
use crate::state::TautState;
use nalgebra::{Matrix3, SimdRealField, Vector3};

/// The time derivative of a taut state and the cable tension.
///
/// The derivative is returned in the same structure as the state: `x_l` holds `ẋ_L = v_L`,
/// `v_l` holds `ẍ_L`, `q` holds `q̇ = ω × q`, `omega` holds `ω̇ = q × q̈`, `rot` holds
/// `Ṙ = R hat(Ω)` and `big_omega` holds `Ω̇` (body). `thrust` is `f` (N, along `b3 = R e3`),
/// `moment` is `M` (N m, body). The tension `T` (N) is positive when the cable pulls;
/// negative means a real cable would go slack.
///
/// Generic over the scalar `T` (`f64`, or the dual numbers of [`crate::linear`], which
/// differentiate this very code); the `f64` path is the one every simulation runs.
#[inline]
pub fn taut_derivative<T: SimdRealField + Copy>(p: &Params, s: &TautState<T>, thrust: T, moment: &Vector3<T>) -> (TautState<T>, T) {
    taut_derivative_forced(p, s, thrust, moment, None)
}

/// [`taut_derivative`] with external forces `ext = [force_quad, moment_ext, force_load]`:
/// on the quadrotor's CoM (N, world), on its body (N m, body) and on the load (N, world);
/// `None`: none (the force-free form, without the extra operations). Newton–Euler
/// as in the module documentation with `f b3 + F_Q`, `M + M_e` and `−T q + F_L`; eliminating
/// `T` adds `q·F_L/m_L − q·F_Q/m_Q` to the tension's numerator, so a force on the load along
/// the cable loads it. Each external term is added once, after the terms of the force-free
/// form: with zero forces the result is that form's bit for bit (`x + 0 = x`).
#[inline]
pub fn taut_derivative_forced<T: SimdRealField + Copy>(
    p: &Params,
    s: &TautState<T>,
    thrust: T,
    moment: &Vector3<T>,
    ext: Option<&[Vector3<T>; 3]>,
) -> (TautState<T>, T) {
    taut_derivative_of(&p.cast::<T>(), s, thrust, moment, ext)
}

/// [`taut_derivative_forced`] with the parameters already in the scalar `T` (dual numbers for
/// the exact Jacobians; [`crate::lane_kernel`] transcribes it on 4-system lanes, bit for bit).
/// For `f64` the cast is the identity, so both give the same bits.
#[inline]
pub fn taut_derivative_of<T: SimdRealField + Copy>(
    p: &ParamsOf<T>,
    s: &TautState<T>,
    thrust: T,
    moment: &Vector3<T>,
    ext: Option<&[Vector3<T>; 3]>,
) -> (TautState<T>, T) {
    taut_derivative_held(p, &Held::new(p, thrust, moment, ext), s, ext)
}

/// What the taut derivative computes from the parameters and the held input alone, once per
/// step instead of once per RK4 stage: the same operations in the same order, so the stages
/// give the same bits as [`taut_derivative_of`] computing them itself.
#[derive(Clone, Copy)]
struct Held<T> {
    /// `M` (with the external moment added).
    moment: Vector3<T>,
    /// `1/m_L + 1/m_Q`, the state-free part of the effective inverse mass.
    inv_masses: T,
    /// `1/m_L` and `1/L`: the stages multiply by them instead of dividing (a division has
    /// ~4x a product's latency and sits on the tension -> acceleration chain).
    inv_m_l: T,
    inv_len: T,
    /// `f (1/m_Q)`, the thrust's acceleration of the quadrotor.
    thrust_accel: T,
}

impl<T: SimdRealField + Copy> Held<T> {
    #[inline(always)]
    fn new(p: &ParamsOf<T>, thrust: T, moment: &Vector3<T>, ext: Option<&[Vector3<T>; 3]>) -> Self {
        let moment = match ext {
            Some([_, moment_ext, _]) => moment + moment_ext,
            None => *moment,
        };
        let (inv_m_l, inv_m_q) = (T::one() / p.load_mass, T::one() / p.quad_mass);
        let inv_len = T::one() / p.cable_length;
        Held { moment, inv_masses: inv_m_l + inv_m_q, inv_m_l, inv_len, thrust_accel: thrust * inv_m_q }
    }
}

/// The body of [`taut_derivative_of`], with the input part `u` precomputed ([`Held`]).
#[inline(always)]
fn taut_derivative_held<T: SimdRealField + Copy>(
    p: &ParamsOf<T>,
    u: &Held<T>,
    s: &TautState<T>,
    ext: Option<&[Vector3<T>; 3]>,
) -> (TautState<T>, T) {
    let moment = &u.moment;
    let g = p.gravity;
    let r = &p.offset;
    let q = &s.q;
    // Rᵀq without forming Rᵀ: column i · q as `(R₀ᵢq₀ + R₁ᵢq₁) + R₂ᵢq₂`, the products and sums
    // of `s.rot.transpose() * q` in the same order (the lane kernel's `mtv`). Its z entry is
    // `q · b3` (`b3 = R e3`, the same products in the same order).
    let q_b = s.rot.tr_mul(q);
    let rho = r.cross(&q_b);
    let q_dot = s.omega.cross(q);

    // Free angular acceleration (without the cable) and the centripetal term at S.
    // The products by J and J⁻¹ take their diagonals alone for a diagonal inertia (the same
    // numbers but for the sign of a zero entry: `ParamsOf::inertia_times`).
    let j_rho = p.inertia_inv_times(&rho);
    let free_moment = moment - s.big_omega.cross(&p.inertia_times(&s.big_omega)); // M − Ω × JΩ
    let alpha0 = p.inertia_inv_times(&free_moment);
    let centripetal = s.big_omega.cross(&s.big_omega.cross(r)); // hat(Ω)² r, body

    let inv_mass = u.inv_masses + rho.dot(&j_rho);
    let mut numerator = p.cable_length * q_dot.norm_squared() - q_b.z * u.thrust_accel - q_b.dot(&centripetal) - rho.dot(&alpha0);
    if let Some([force_quad, _, force_load]) = ext {
        numerator = numerator + q.dot(force_load) / p.load_mass - q.dot(force_quad) / p.quad_mass;
    }
    let tension = numerator / inv_mass;

    // Ω̇ = J⁻¹ (M − Ω × JΩ + T ρ), the moments summed before J⁻¹ is applied (equal to
    // α0 + J⁻¹ρ T, but a trim moment that cancels T ρ then cancels exactly, so the hover
    // of `Params::hover_input` is an exact fixed point of the discrete step).
    let big_omega_dot = p.inertia_inv_times(&(free_moment + rho * tension));
    // − g e3 on z alone: the x and y entries of g e3 are 0·g = +0 (g finite), and x − (+0) = x.
    let mut a_l = -q * (tension * u.inv_m_l);
    a_l.z -= g;
    // ω̇ = q × q̈ with L q̈ = a_L − a_S = −T q (1/m_L + 1/m_Q) − (f/m_Q) b3 − R (hat(Ω)² r +
    // Ω̇ × r) (+ F_L/m_L − F_Q/m_Q): g cancels, q × q = 0 drops the tension, and b3 = R e3
    // joins the body vector, so ω̇ = (w × q)/L with w = R (hat(Ω)² r + Ω̇ × r + (f/m_Q) e3)
    // (− F_L/m_L + F_Q/m_Q). The same quantity as `q × ((a_L − a_S)/L)`, rounded differently.
    let mut body = centripetal + big_omega_dot.cross(r);
    body.z += u.thrust_accel;
    let mut w = s.rot * body;
    if let Some([force_quad, _, force_load]) = ext {
        a_l += force_load / p.load_mass;
        w += force_quad / p.quad_mass - force_load / p.load_mass;
    }

    let d = TautState {
        x_l: s.v_l,
        v_l: a_l,
        q: q_dot,
        omega: w.cross(q) * u.inv_len,
        rot: rot_hat(&s.rot, &s.big_omega),
        big_omega: big_omega_dot,
    };
    (d, tension)
}

/// `Ṙ = R hat(Ω)` as three cross products: row `i` is `rᵢ × Ω` (`rᵢ` the i-th row of `R`),
/// 18 products and 9 differences instead of the 27 products and 18 sums of the full
/// product with hat's zeros. Entry by entry the full product is `(R_i0 h_0j + R_i1 h_1j) +
/// R_i2 h_2j` with one `h_kj` zero: the product by zero is `±0`, and adding `±0` to the other
/// two terms (or them to it) changes nothing but, on an exact zero, its sign; `x + (−y)` is
/// `x − y`. So the entries are the same numbers (the sign of a zero entry aside, for finite
/// `R`), and [`crate::lane_kernel`] computes them the same way.
#[inline(always)]
fn rot_hat<T: SimdRealField + Copy>(r: &Matrix3<T>, w: &Vector3<T>) -> Matrix3<T> {
    let row = |i: usize| {
        let (a0, a1, a2) = (r[(i, 0)], r[(i, 1)], r[(i, 2)]);
        [a1 * w.z - a2 * w.y, a2 * w.x - a0 * w.z, a0 * w.y - a1 * w.x]
    };
    let ([a, b, c], [d, e, f], [g, h, i]) = (row(0), row(1), row(2));
    Matrix3::new(a, b, c, d, e, f, g, h, i)
}

/// Cable tension `T` (N) for the given state and input; see [`taut_derivative`].
#[inline]
pub fn tension(p: &Params, s: &TautState, thrust: f64, moment: &Vector3<f64>) -> f64 {
    taut_derivative(p, s, thrust, moment).1
}

/// Total mechanical energy (J): `½ m_Q |v_Q|² + ½ Ωᵀ J Ω + ½ m_L |v_L|² + g (m_Q z_Q + m_L z_L)`.
pub fn energy(p: &Params, s: &TautState) -> f64 {
    let v_q = s.quad_velocity(p);
    let x_q = s.quad_position(p);
    0.5 * p.quad_mass * v_q.norm_squared()
        + 0.5 * s.big_omega.dot(&(p.inertia * s.big_omega))
        + 0.5 * p.load_mass * s.v_l.norm_squared()
        + p.gravity * (p.quad_mass * x_q.z + p.load_mass * s.x_l.z)
}

/// Total linear momentum `m_Q v_Q + m_L v_L`, kg m/s, world.
pub fn linear_momentum(p: &Params, s: &TautState) -> Vector3<f64> {
    p.quad_mass * s.quad_velocity(p) + p.load_mass * s.v_l
}

/// Total angular momentum about the world point `point` (m), kg m²/s, world:
/// the two translational parts plus the quadrotor's spin `R J Ω`.
pub fn angular_momentum(p: &Params, s: &TautState, point: &Vector3<f64>) -> Vector3<f64> {
    let x_q = s.quad_position(p) - point;
    let x_l = s.x_l - point;
    p.quad_mass * x_q.cross(&s.quad_velocity(p)) + p.load_mass * x_l.cross(&s.v_l) + s.rot * (p.inertia * s.big_omega)
}

/// One RK4 step (s) of the taut dynamics with `thrust` (N) and `moment` (N m, body) held,
/// followed by [`TautState::project`] (`|q| = 1`, `ω·q = 0`, `R ∈ SO(3)`).
/// Generic over the scalar like [`taut_derivative`].
#[inline]
pub fn step_taut<T: Real>(p: &Params, s: &TautState<T>, thrust: T, moment: &Vector3<T>, dt: f64) -> TautState<T> {
    // Compiled for AVX2 too, chosen at run time: the same bits (crate::multiversion).
    crate::multiversion::run(
        #[inline(always)]
        || rk4_taut_inlined(&p.cast::<T>(), s, thrust, moment, dt).project(),
    )
}

/// The RK4 part of [`step_taut`] (no projection) on any scalar, the parameters already
/// cast: the one source of the step for `f64` and dual numbers ([`crate::lane_kernel`]
/// transcribes it, with [`TautState::project_lanes`], on 4-system lanes, bit for bit).
#[inline]
pub fn rk4_taut<T: SimdRealField + Copy>(p: &ParamsOf<T>, s: &TautState<T>, thrust: T, moment: &Vector3<T>, dt: f64) -> TautState<T> {
    rk4_taut_inlined(p, s, thrust, moment, dt)
}

/// [`rk4_taut`], always inlined: the body of [`step_taut`]'s two builds (an AVX2 build gets
/// only what inlines into it, see `crate::multiversion`).
#[inline(always)]
fn rk4_taut_inlined<T: SimdRealField + Copy>(p: &ParamsOf<T>, s: &TautState<T>, thrust: T, moment: &Vector3<T>, dt: f64) -> TautState<T> {
    let u = Held::new(p, thrust, moment, None);
    crate::integrate::rk4(
        s,
        dt,
        #[inline(always)]
        |x| taut_derivative_held(p, &u, x, None).0,
    )
}

/// [`step_taut`] that also returns the cable tension (N) at the start of the step, which
/// RK4's first stage computes anyway (the same bits as [`tension`] there).
#[inline]
pub fn step_taut_with_tension(p: &Params, s: &TautState, thrust: f64, moment: &Vector3<f64>, dt: f64) -> (TautState, f64) {
    crate::multiversion::run(
        #[inline(always)]
        || {
            let p = &p.cast::<f64>();
            let u = Held::new(p, thrust, moment, None);
            let (y, tension) = crate::integrate::rk4_with(
                s,
                dt,
                #[inline(always)]
                |x| taut_derivative_held(p, &u, x, None),
            );
            (y.project(), tension)
        },
    )
}

#[cfg(test)]
mod tests {
    //! Equilibria of equations.md §2 ("Checks any implementation should pass").
    use super::*;
    use crate::test_support::hover_derivative_tol;

    fn amax(d: &TautState) -> f64 {
        d.to_array().iter().fold(0.0f64, |m, x| m.max(x.abs()))
    }

    #[test]
    fn hanging_at_rest_with_offset_along_b3_is_an_equilibrium_with_tension_m_l_g() {
        let p = Params::new(
            0.5,
            0.087,
            Matrix3::from_diagonal(&Vector3::new(2.32e-3, 2.32e-3, 4e-4)),
            1.0,
            Vector3::new(0.0, 0.0, -0.05),
            9.81,
        )
        .unwrap();
        let s = TautState::hover(Vector3::new(0.3, -1.0, 2.0), 0.7);
        let f = p.total_mass() * p.gravity;
        let (d, t) = taut_derivative(&p, &s, f, &Vector3::zeros());
        assert!(amax(&d) < hover_derivative_tol(&p, f, &Vector3::zeros()), "max |derivative| = {:e}", amax(&d));
        assert!((t - p.load_mass * p.gravity).abs() < crate::test_support::hover_tension_tol(&p), "T = {t}");
    }

    #[test]
    fn the_paper_offset_hovers_with_the_trim_moment() {
        let p = Params::paper();
        let (f, m) = p.hover_input();
        let (d, t) = taut_derivative(&p, &TautState::hover(Vector3::zeros(), 0.0), f, &m);
        assert!(amax(&d) < hover_derivative_tol(&p, f, &m), "max |derivative| = {:e}", amax(&d));
        assert!((t - p.load_mass * p.gravity).abs() < 1e-12, "T = {t}");
    }
}

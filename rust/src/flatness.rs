//! Flat feed-forward: from the load trajectory x_L^d(t) to the nominal load attitude,
//! quadrotor position, attitude, angular velocity and thrust (Remark 3, Lemma 1,
//! eq. 15-18; control.md §1).
//!
//! With the offset r the map is implicit (eq. 15: x_Q depends on R_d, which depends on
//! ẍ_Q). The paper's low-angular-acceleration form (Lemma 1, eq. 17 with its index fixed
//! to `dⁿR/dtⁿ ≈ R hat(Ω)ⁿ`) turns eq. 18 into
//! `x_Q⁽ⁿ⁾ = x_L⁽ⁿ⁾ − L q_d⁽ⁿ⁾ − R_d hat(Ω_d)ⁿ r`, n ≤ 4, implicit in (R_d, Ω_d). It is
//! solved at each t on y = (F, Ḟ) (the thrust vector and its rate, which fix R_d and Ω_d)
//! from the zero-offset map, by cheap fixed-point steps with the closed-form frame (no jets:
//! ≤ 8 steps on the paper's circle; in the AVX2 build on `ymm` registers, module `ymm`) and, where those contract
//! slowly, Newton with a closed-form Jacobian (≤ 3 steps); then one closed-form pass to
//! second order (`final_pass`: the pass of jets written out; issue 15).
//! The fixed-point iteration on (R_d, Ω_d) with full passes of jets from `R_d r = 0` that it
//! replaces (7-10 passes) is kept as the reference and fallback,
//! [`flat_reference_fixed_point`]; they agree to ≤ 1e-15 (rounding).
//! All derivatives are exact for this model, computed with jets ([`crate::jet`]); nothing
//! here uses finite differences.
//!
//! Frames: x, v, a, q and their derivatives in the world frame; `rot_d` maps body to
//! world; `omega_d`, `omega_d_dot` in the body frame. Units SI.
use crate::jet::Jet3;
use crate::math::hat;
use crate::params::Params;
use crate::trajectory::Trajectory;
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

#[cfg(target_arch = "x86_64")]
mod ymm;

/// Maximum number of fixed-point passes after the zero-offset start. On the paper's
/// circle (r1, f = 0.3 Hz) each pass shrinks the change in R_d by a factor ≤ 0.03, and
/// 7-10 passes bring it below [`FIXED_POINT_TOL`].
pub const MAX_PASSES: usize = 10;

/// The iteration stops once `‖R_d⁽ᵏ⁾ − R_d⁽ᵏ⁻¹⁾‖_F` is below this.
pub const FIXED_POINT_TOL: f64 = 1e-15;

/// The nominal (flat) state and input along the desired load trajectory at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatReference {
    /// Load position x_L^d, world, m.
    pub x_l: Vector3<f64>,
    /// Load velocity v_L^d, world, m/s.
    pub v_l: Vector3<f64>,
    /// Load acceleration ẍ_L^d, world, m/s².
    pub a_l: Vector3<f64>,
    /// Cable direction q_d = −(ẍ_L^d + g e3)/‖ẍ_L^d + g e3‖ (S to load), world, unit.
    pub q_d: Vector3<f64>,
    /// q̇_d, world, 1/s.
    pub q_d_dot: Vector3<f64>,
    /// q̈_d, world, 1/s².
    pub q_d_ddot: Vector3<f64>,
    /// Quadrotor position x_Q = x_L^d − L q_d − R_d r (eq. 1, 15), world, m.
    pub x_q: Vector3<f64>,
    /// Desired attitude R_d = [b1 b2 b3] (columns), body to world.
    pub rot_d: Matrix3<f64>,
    /// Ω_d = (b3·ḃ2, b1·ḃ3, b2·ḃ1), i.e. hat(Ω_d) = R_dᵀ Ṙ_d, body, rad/s.
    pub omega_d: Vector3<f64>,
    /// Ω̇_d, the time derivative of `omega_d` along the jets, body, rad/s².
    pub omega_d_dot: Vector3<f64>,
    /// Thrust f_d = F · b3, N (F the thrust vector, see [`flat_reference`]).
    pub thrust_d: f64,
}

impl FlatReference {
    /// A reference whose every entry is NaN (a placeholder that [`FlatReference::is_finite`] refuses).
    pub fn nan() -> Self {
        let v = Vector3::repeat(f64::NAN);
        FlatReference {
            x_l: v,
            v_l: v,
            a_l: v,
            q_d: v,
            q_d_dot: v,
            q_d_ddot: v,
            x_q: v,
            rot_d: Matrix3::repeat(f64::NAN),
            omega_d: v,
            omega_d_dot: v,
            thrust_d: f64::NAN,
        }
    }

    /// The taut state on this reference: `(x_L^d, v_L^d, q_d, ω_d = q_d × q̇_d, R_d, Ω_d)`
    /// (ω_d world, rad/s: `q̇_d = ω_d × q_d` as q̇_d ⊥ q_d), projected on the manifold (the
    /// entries move by rounding only).
    pub fn state(&self) -> crate::state::TautState {
        crate::state::TautState {
            x_l: self.x_l,
            v_l: self.v_l,
            q: self.q_d,
            omega: self.q_d.cross(&self.q_d_dot),
            rot: self.rot_d,
            big_omega: self.omega_d,
        }
        .project()
    }

    /// Whether every entry is finite. (Every entry is tested, without early exit: branch-free,
    /// and the controller asks it at every call.) `x · 0` is ±0 for a finite x and NaN for an
    /// infinite or NaN one, so the sum of those products is zero exactly when every entry is
    /// finite (it cannot overflow): one product and one sum per entry, where `is_finite` per
    /// entry costs an abs, a compare and an and.
    pub fn is_finite(&self) -> bool {
        let vectors = [self.x_l, self.v_l, self.a_l, self.q_d, self.q_d_dot, self.q_d_ddot, self.x_q, self.omega_d, self.omega_d_dot];
        let add = |acc: f64, x: &f64| acc + x * 0.0;
        let sum = vectors.iter().fold(self.thrust_d * 0.0, |acc, v| v.iter().fold(acc, add));
        self.rot_d.iter().fold(sum, add) == 0.0
    }
}

/// How the implicit flat map was solved (Newton or the fixed point on R_d).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedPointInfo {
    /// Steps on y (cheap steps, then Newton steps), or fixed-point passes, after the
    /// zero-offset start (0 when r = 0: the map is explicit).
    pub passes: usize,
    /// `change[k] = ‖R_d⁽ᵏ⁺¹⁾ − R_d⁽ᵏ⁾‖_F`, R_d⁽⁰⁾ the zero-offset map, R_d⁽ᵏ⁾ the k-th
    /// iterate; `passes` entries used.
    pub change: [f64; MAX_PASSES],
    /// The same for Ω_d: `‖Ω_d⁽ᵏ⁺¹⁾ − Ω_d⁽ᵏ⁾‖`, rad/s.
    pub omega_change: [f64; MAX_PASSES],
    /// Whether the solver on y = (F, Ḟ) solved it (false: the fixed-point iteration on
    /// jets, or r = 0).
    pub newton: bool,
    /// Closed-form Jacobians the y-solver computed (0: the cheap fixed-point steps on y
    /// settled by themselves).
    pub jacobians: usize,
}

/// What does not depend on R_d: the load trajectory and the cable direction with their
/// derivatives, and x_S⁽ⁿ⁾ = x_L⁽ⁿ⁾ − L q_d⁽ⁿ⁾ (n = 0..4).
struct LoadSide {
    q: [Vector3<f64>; 5],
    x_s: [Vector3<f64>; 5],
}

impl LoadSide {
    #[inline(always)]
    fn new(p: &Params, derivs: &[Vector3<f64>; 7]) -> Self {
        // q_d = −b, b = a/‖a‖, with a = ẍ_L + g e3 and its derivatives up to order 4 (needs
        // x_L⁽⁶⁾), in closed form (`unit_to_order_4`: the jets' normalisation written out).
        let ge3 = Vector3::new(0.0, 0.0, p.gravity);
        let b = unit_to_order_4(&[derivs[2] + ge3, derivs[3], derivs[4], derivs[5], derivs[6]]);
        let q = b.map(|bk| -bk);
        let x_s = core::array::from_fn(|n| derivs[n] - q[n] * p.cable_length);
        LoadSide { q, x_s }.within(derivs)
    }

    /// `self`, or NaN throughout when a derivative is beyond [`DERIVATIVE_LIMIT`] (the map
    /// then refuses the reference instead of returning finite garbage).
    #[inline(always)]
    fn within(self, derivs: &[Vector3<f64>; 7]) -> Self {
        if derivs.iter().all(|v| v.amax() <= DERIVATIVE_LIMIT) {
            self
        } else {
            LoadSide { q: [Vector3::repeat(f64::NAN); 5], x_s: [Vector3::repeat(f64::NAN); 5] }
        }
    }
}

/// Largest entry (SI units) of a trajectory derivative `x_L⁽ᵏ⁾`, k = 0..6, that the flat map
/// takes: beyond it the map is refused (NaN), and a controller names the derivative as too
/// large. The map multiplies up to four derivatives (q⁽⁴⁾ holds (x_L⁽³⁾)⁴/‖ẍ_L + g e3‖³)
/// and squares norms, so beyond about (1e308)^(1/8) ≈ 1e38 it overflows the f64 range; well
/// before that its outputs are finite but absurd (a jerk of 1e40 m/s³ gave a thrust of
/// 1e77 N). A physical reference is many orders of magnitude below it: a 100 Hz circle of
/// 1 m has ‖x_L⁽⁶⁾‖ ≈ 6e16.
pub const DERIVATIVE_LIMIT: f64 = 1e38;

/// `b = v/‖v‖` and its derivatives to order 4 from `v, v̇, …, v⁽⁴⁾` (`v = n b`, `n = ‖v‖`,
/// differentiated k times by Leibniz: `b⁽ᵏ⁾ = (v⁽ᵏ⁾ − Σⱼ₌₁..ₖ C(k,j) n⁽ʲ⁾ b⁽ᵏ⁻ʲ⁾)/n`; and
/// `n = b·v` with `ḃ·v = n ḃ·b = 0`, so `ṅ = b·v̇` and
/// `n⁽ᵏ⁾ = Σⱼ₌₀..ₖ₋₁ C(k−1,j) b⁽ʲ⁾·v⁽ᵏ⁻ʲ⁾`). The same derivatives as
/// `Jet3::normalize` (`load_side_closed_form_is_the_jets_normalisation`) at about half its
/// operations: 10 dot products and 10 scaled subtractions, no Taylor conversions.
#[inline(always)]
fn unit_to_order_4(v: &[Vector3<f64>; 5]) -> [Vector3<f64>; 5] {
    let n = v[0].norm();
    let n_inv = n.recip();
    let b0 = v[0] * n_inv;
    let n1 = b0.dot(&v[1]);
    let b1 = (v[1] - b0 * n1) * n_inv;
    let n2 = b1.dot(&v[1]) + b0.dot(&v[2]);
    let b2 = (v[2] - b1 * (2.0 * n1) - b0 * n2) * n_inv;
    let n3 = b2.dot(&v[1]) + 2.0 * b1.dot(&v[2]) + b0.dot(&v[3]);
    let b3 = (v[3] - b2 * (3.0 * n1) - b1 * (3.0 * n2) - b0 * n3) * n_inv;
    let n4 = b3.dot(&v[1]) + 3.0 * (b2.dot(&v[2]) + b1.dot(&v[3])) + b0.dot(&v[4]);
    let b4 = (v[4] - b3 * (4.0 * n1) - b2 * (6.0 * n2) - b1 * (4.0 * n3) - b0 * n4) * n_inv;
    [b0, b1, b2, b3, b4]
}

/// One evaluation of the map (R_d, Ω_d) ↦ (R_d, Ω_d, Ω̇_d, f_d) of control.md §1, with the
/// offset terms `(R_d r)⁽ⁿ⁾ ≈ rot hat(omega)ⁿ r` (eq. 17-18, fixed) from the previous pass.
#[inline(always)]
fn pass(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    load: &LoadSide,
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
    rot: &Matrix3<f64>,
    omega: &Vector3<f64>,
) -> FlatReference {
    // w[n] = R hat(Ω)ⁿ r for the orders F uses, n = 2..4 (the products of the lower orders
    // are not needed).
    let h2 = omega.cross(&omega.cross(r));
    let h3 = omega.cross(&h2);
    let h4 = omega.cross(&h3);
    let f = Jet3::<3>::from_derivatives(&thrust_vector(p, derivs, load, &[rot * h2, rot * h3, rot * h4]));
    let b3 = f.normalize();
    // −b3 × (b3 × b1d) = b1d (b3·b3) − b3 (b3·b1d) = b1d − b3 (b3·b1d) for the unit jet b3
    // (b3·b3 = 1 to rounding at every order): one scale instead of two crosses.
    let u = Jet3::constant(b1d) - b3.scale(&b3.dot_constant(b1d));
    let b1 = u.normalize();
    let b2 = b3.cross(&b1);
    let (b1, b2, b3) = (b1.derivatives(), b2.derivatives(), b3.derivatives());
    let omega_d = Vector3::new(b3[0].dot(&b2[1]), b1[0].dot(&b3[1]), b2[0].dot(&b1[1]));
    let omega_d_dot =
        Vector3::new(b3[1].dot(&b2[1]) + b3[0].dot(&b2[2]), b1[1].dot(&b3[1]) + b1[0].dot(&b3[2]), b2[1].dot(&b1[1]) + b2[0].dot(&b1[2]));
    let rot_d = Matrix3::from_columns(&[b1[0], b2[0], b3[0]]);
    flat_output(derivs, load, r, rot_d, omega_d, omega_d_dot, f.value().dot(&b3[0]))
}

/// F, Ḟ, F̈ of eq. 18 (fixed): `F = m_Q(ẍ_Q + g e3) + m_L(ẍ_L + g e3)` with
/// `x_Q⁽ⁿ⁾ = x_S⁽ⁿ⁾ − wₙ`, `w = [w₂, w₃, w₄]` the offset terms `R hat(Ω)ⁿ r` (world), N, N/s, N/s².
#[inline(always)]
fn thrust_vector(p: &Params, derivs: &[Vector3<f64>; 7], load: &LoadSide, w: &[Vector3<f64>; 3]) -> [Vector3<f64>; 3] {
    let (m_q, m_l) = (p.quad_mass, p.load_mass);
    let ge3 = Vector3::new(0.0, 0.0, p.gravity);
    [
        (load.x_s[2] - w[0] + ge3) * m_q + (derivs[2] + ge3) * m_l,
        (load.x_s[3] - w[1]) * m_q + derivs[3] * m_l,
        (load.x_s[4] - w[2]) * m_q + derivs[4] * m_l,
    ]
}

/// The map's output from the desired frame, its rates and the thrust, with the load side.
#[inline(always)]
fn flat_output(
    derivs: &[Vector3<f64>; 7],
    load: &LoadSide,
    r: &Vector3<f64>,
    rot_d: Matrix3<f64>,
    omega_d: Vector3<f64>,
    omega_d_dot: Vector3<f64>,
    thrust_d: f64,
) -> FlatReference {
    FlatReference {
        x_l: derivs[0],
        v_l: derivs[1],
        a_l: derivs[2],
        q_d: load.q[0],
        q_d_dot: load.q[1],
        q_d_ddot: load.q[2],
        x_q: load.x_s[0] - rot_d * r,
        rot_d,
        omega_d,
        omega_d_dot,
        thrust_d,
    }
}

/// The frame to first order from F = `f0` and Ḟ = `f1`: `b3 = F/n` (n = ‖F‖), `ḃ3 = (Ḟ − b3 s)/n`
/// (s = b3·Ḟ), `b1 = u/m` with `u = b1d − b3 k` (k = b3·b1d, m = ‖u‖), `b2 = b3 × b1`, one
/// division per norm; the first step of [`final_pass`]'s rates.
struct FirstOrder {
    n: f64,
    n_inv: f64,
    b3: Vector3<f64>,
    s: f64,
    b3_dot: Vector3<f64>,
    k: f64,
    m_inv: f64,
    b1: Vector3<f64>,
    b2: Vector3<f64>,
}

#[inline(always)]
fn first_order(f0: &Vector3<f64>, f1: &Vector3<f64>, b1d: &Vector3<f64>) -> FirstOrder {
    let n = f0.norm();
    let n_inv = n.recip();
    let b3 = f0 * n_inv;
    let s = b3.dot(f1);
    let b3_dot = (f1 - b3 * s) * n_inv;
    let k = b3.dot(b1d);
    let u = b1d - b3 * k;
    let m = u.norm();
    let m_inv = m.recip();
    let b1 = u * m_inv;
    let b2 = b3.cross(&b1);
    FirstOrder { n, n_inv, b3, s, b3_dot, k, m_inv, b1, b2 }
}

/// The final pass of [`flat_reference_with_offset`] in closed form: the same map as [`pass`]
/// at the frame of `fr` (R_d, Ω_d of the y-solver's last iterate, with its offset terms
/// `(ω×)ⁿ ρ`, n = 2..4, world), with the derivatives of the frame written out instead of
/// carried by jets, and only the scalars Ω_d, Ω̇_d need. With F⁽ⁿ⁾ (n ≤ 2) from eq. 18:
/// `n = ‖F‖`, `b3 = F/n`, `ṅ = b3·Ḟ`, `ḃ3 = (Ḟ − b3 ṅ)/n` and `b̈3 = (F̈ − 2 ṅ ḃ3 − b3 n̈)/n`
/// (`n b3 = F` differentiated); `b1 = u/m`, `m = ‖u‖`, `u = b1d − b3 k`, `k = b3·b1d`, the
/// same way; `b2 = b3 × b1`. Then, with the frame orthonormal (`bᵢ·bⱼ = δᵢⱼ`, which removes
/// every term along the differentiated vector itself) and `ḃᵢ = ω × bᵢ` (ω = R_d Ω_d, so
/// `ḃᵢ·ḃⱼ = −Ωᵢ Ωⱼ` for i ≠ j):
/// `Ω₁ = b3·ḃ2 = −b2·ḃ3`, `Ω₂ = b1·ḃ3`, `Ω₃ = b2·ḃ1 = b2·u̇/m = k Ω₁/m` (`u̇ = −(ḃ3 k + b3 k̇)`);
/// `Ω̇₁ = −(ḃ2·ḃ3 + b2·b̈3) = Ω₂Ω₃ − b2·b̈3`, `Ω̇₂ = ḃ1·ḃ3 + b1·b̈3 = −Ω₁Ω₃ + b1·b̈3`,
/// `Ω̇₃ = ḃ2·ḃ1 + b2·b̈1 = −Ω₁Ω₂ + b2·b̈1`, with `b2·b̈3 = (b2·F̈ + 2ṅ Ω₁)/n`,
/// `b1·b̈3 = (b1·F̈ − 2ṅ Ω₂)/n`, `b2·b̈1 = (b2·ü − 2ṁ Ω₃)/m`, `ṁ = b1·u̇ = −k Ω₂` and
/// `b2·ü = −(k b2·b̈3 − 2k̇ Ω₁)`; `f_d = F·b3 = ‖F‖`. (No b̈3, ḃ1, b̈1 or ḃ2 vector.)
#[inline(always)]
fn final_pass(p: &Params, derivs: &[Vector3<f64>; 7], load: &LoadSide, b1d: &Vector3<f64>, r: &Vector3<f64>, fr: &Frame) -> FlatReference {
    final_pass_with(p, derivs, load, r, &fr.w, |f| rates(f, b1d))
}

/// R_d, Ω_d (body), Ω̇_d and f_d of [`final_pass`].
struct Rates {
    rot_d: Matrix3<f64>,
    omega_d: Vector3<f64>,
    omega_d_dot: Vector3<f64>,
    thrust_d: f64,
}

/// [`final_pass`] with the offset terms `w` and its frame and rates from F, Ḟ, F̈ by `rates`
/// ([`rates`], or its build on AVX2 registers: the same bits).
#[inline(always)]
fn final_pass_with(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    load: &LoadSide,
    r: &Vector3<f64>,
    w: &[Vector3<f64>; 3],
    rates: impl FnOnce(&[Vector3<f64>; 3]) -> Rates,
) -> FlatReference {
    let Rates { rot_d, omega_d, omega_d_dot, thrust_d } = rates(&thrust_vector(p, derivs, load, w));
    flat_output(derivs, load, r, rot_d, omega_d, omega_d_dot, thrust_d)
}

/// [`final_pass`]'s frame and rates from `f` = (F, Ḟ, F̈) (see there).
#[inline(always)]
fn rates([f0, f1, f2]: &[Vector3<f64>; 3], b1d: &Vector3<f64>) -> Rates {
    let FirstOrder { n, n_inv, b3, s: n1, b3_dot: b3_1, k: k0, m_inv, b1, b2 } = first_order(f0, f1, b1d);
    let w1 = -b2.dot(&b3_1);
    let w2 = b1.dot(&b3_1);
    let w3 = k0 * w1 * m_inv;
    let k1 = b3_1.dot(b1d);
    let b2_b3_2 = (b2.dot(f2) + 2.0 * n1 * w1) * n_inv;
    let b1_b3_2 = (b1.dot(f2) - 2.0 * n1 * w2) * n_inv;
    let b2_u2 = -(k0 * b2_b3_2 - 2.0 * k1 * w1);
    let m1 = -(k0 * w2);
    let b2_b1_2 = (b2_u2 - 2.0 * m1 * w3) * m_inv;
    Rates {
        rot_d: Matrix3::from_columns(&[b1, b2, b3]),
        omega_d: Vector3::new(w1, w2, w3),
        omega_d_dot: Vector3::new(w2 * w3 - b2_b3_2, b1_b3_2 - w1 * w3, b2_b1_2 - w1 * w2),
        thrust_d: n,
    }
}

/// The explicit map of r = 0 (no offset terms): [`final_pass`] with w = 0, the closed form of
/// the pass of jets that [`fixed_point`] starts from (`zero_offset_closed_form_is_the_pass_of_jets`).
#[inline(always)]
fn zero_offset_pass(p: &Params, derivs: &[Vector3<f64>; 7], load: &LoadSide, b1d: &Vector3<f64>) -> FlatReference {
    zero_offset_pass_with(p, derivs, load, |f| rates(f, b1d))
}

/// [`zero_offset_pass`] with the frame and rates by `rates` (as [`final_pass_with`]).
#[inline(always)]
fn zero_offset_pass_with(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    load: &LoadSide,
    rates: impl FnOnce(&[Vector3<f64>; 3]) -> Rates,
) -> FlatReference {
    let zero = Vector3::zeros();
    final_pass_with(p, derivs, load, &zero, &[zero; 3], rates)
}

/// The flat map of control.md §1 (Lemma 1, eq. 15-18 with eq. 17 fixed), with the
/// solver's record.
///
/// `derivs` = `[x_L^d, ẋ_L^d, …, x_L^d⁽⁶⁾]` (world, m/sᵏ, as from
/// [`Trajectory::derivatives`]); `b1d` the heading (world, unit, treated as constant in t);
/// `r` the offset used by the map (body, m; zero gives the zero-offset map).
///
/// Steps: `q_d = −(ẍ_L + g e3)/‖·‖` to order 4; `x_Q⁽ⁿ⁾ = x_L⁽ⁿ⁾ − L q_d⁽ⁿ⁾ − R_d hat(Ω_d)ⁿ r`;
/// `F = m_Q(ẍ_Q + g e3) + m_L(ẍ_L + g e3)` to order 2; `b3 = F/‖F‖`,
/// `b1 = −b3 × (b3 × b1d)/‖b3 × b1d‖` (computed as `(b1d − b3 (b3·b1d))/‖·‖`), `b2 = b3 × b1`; R_d, Ω_d from the jets. The map is
/// implicit in (R_d, Ω_d), which depend only on y = (F, Ḟ): it is solved on y from the
/// zero-offset y by cheap fixed-point steps with the closed-form frame, then Newton with the
/// closed-form Jacobian if those contract slowly (see `solve_y`; ≤ 8 cheap steps and no
/// Jacobian on the paper's circle), then evaluated once at the solution (the same pass in
/// closed form, `final_pass`: the jets' steps written out to second order). The solution is the
/// fixed point of [`flat_reference_fixed_point`] (the same to ≤ 1e-14, rounding); if the
/// y-solver does not settle the fixed-point iteration is used instead, and where that has not
/// converged either the reference's thrust is NaN ([`refuse_unconverged`]). Nothing carries over
/// between calls. Needs `ẍ_L + g e3 ≠ 0`, `F ≠ 0` and b3 not parallel to b1d.
/// Allocation-free.
pub fn flat_reference_with_offset(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
) -> (FlatReference, FixedPointInfo) {
    let load = LoadSide::new(p, derivs);
    if *r == Vector3::zeros() {
        let info = FixedPointInfo { passes: 0, change: [0.0; MAX_PASSES], omega_change: [0.0; MAX_PASSES], newton: false, jacobians: 0 };
        return (zero_offset_pass(p, derivs, &load, b1d), info);
    }
    match solve_y::<true>(p, derivs, &load, b1d, r) {
        Some((fr, info)) => (final_pass(p, derivs, &load, b1d, r, &fr), info),
        None => refuse_unconverged(fixed_point(p, derivs, &load, b1d, r)),
    }
}

/// Where the last pass of the fallback fixed-point iteration still changed R_d by this much
/// (Frobenius norm; R_d's columns are unit vectors) it has not converged:
/// [`refuse_unconverged`] refuses its iterate.
pub const FALLBACK_TOL: f64 = 1e-9;

/// The result of the fixed-point iteration run where the y-solver did not settle (neither its
/// cheap steps nor Newton converged: a reference too fast for the offset, e.g. a 3 m circle at
/// 0.6 Hz and above with the paper's r1), its iterate refused when it has not converged: the
/// thrust is then NaN, so the reference is not finite and the controllers stop with an
/// error at that time (a wrong feed-forward is never returned as if it were the map).
fn refuse_unconverged((mut fr, info): (FlatReference, FixedPointInfo)) -> (FlatReference, FixedPointInfo) {
    let last = if info.passes > 0 { info.change[info.passes - 1] } else { 0.0 };
    if last.is_nan() || last >= FALLBACK_TOL {
        fr.thrust_d = f64::NAN;
    }
    (fr, info)
}

/// [`flat_reference_with_offset`] without the solver's record: the same reference, bit for
/// bit, a little faster (the controllers' feed-forward and its table use it). Allocation-free.
pub fn flat_reference_unrecorded(p: &Params, derivs: &[Vector3<f64>; 7], b1d: &Vector3<f64>, r: &Vector3<f64>) -> FlatReference {
    // The steps of `flat_reference_with_offset` (the r = 0 one is `zero_offset_pass`)
    // returning the reference alone: a (reference, record) pair cost two copies per call.
    // Built portable and for AVX2, chosen at run time (the same bits: `crate::multiversion`;
    // `the_unrecorded_map_is_the_recorded_one` compares it with the portable recorded map):
    // the AVX2 build is `unrecorded` compiled for AVX2 with its load side, cheap steps and
    // final pass's rates on AVX2 registers (`ymm`).
    unrecorded_of(p, Source::Derivs(derivs, b1d), r)
}

/// Where a map's trajectory derivatives and heading come from.
#[derive(Clone, Copy)]
enum Source<'a> {
    /// Given (`flat_reference_unrecorded`).
    Derivs(&'a [Vector3<f64>; 7], &'a Vector3<f64>),
    /// A trajectory's, at a time (`flat_reference_of`: its calls inside the dispatched build).
    Traj(&'a dyn Trajectory, f64),
}

/// The unrecorded map of `src` with the offset `r`, dispatched once: one portable and one
/// AVX2 build serve both sources, so that the AVX2 build's load side, cheap steps and rates
/// have one caller each and LLVM inlines them (with an AVX2 entry per source it kept them,
/// or one entry inside the other, out of line in some builds: ~50 instructions per map).
#[inline(always)]
fn unrecorded_of(p: &Params, src: Source<'_>, r: &Vector3<f64>) -> FlatReference {
    crate::multiversion::run_either(
        (p, src, r),
        |(p, src, r)| {
            let (dd, bb);
            let (d, b1d) = match src {
                Source::Derivs(d, b) => (d, b),
                Source::Traj(traj, t) => {
                    (dd, bb) = (traj.derivatives(t), traj.yaw_direction(t));
                    (&dd, &bb)
                }
            };
            unrecorded(p, d, b1d, r, LoadSide::new(p, d), |load| solve_y::<false>(p, d, load, b1d, r), |f| rates(f, b1d))
        },
        #[cfg(target_arch = "x86_64")]
        unrecorded_avx2,
    )
}

/// [`unrecorded_of`]'s AVX2 build (a safe `#[target_feature]` function: the dispatch calls
/// it after checking the CPU).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn unrecorded_avx2((p, src, r): (&Params, Source<'_>, &Vector3<f64>)) -> FlatReference {
    let (dd, bb);
    let (d, b1d) = match src {
        Source::Derivs(d, b) => (d, b),
        Source::Traj(traj, t) => {
            (dd, bb) = (traj.derivatives(t), traj.yaw_direction(t));
            (&dd, &bb)
        }
    };
    unrecorded(p, d, b1d, r, ymm::load_side(p, d), |load| ymm::solve_y(p, d, load, b1d, r), |f| ymm::rates(f, b1d))
}

/// The body of [`flat_reference_unrecorded`] with the load side `load`, the cheap steps'
/// solver `solve` and the final pass's frame and rates `rates` (the portable
/// [`LoadSide::new`], [`solve_y`] and [`rates`] or their builds on AVX2 registers, the same
/// bits).
#[inline(always)]
fn unrecorded(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
    load: LoadSide,
    solve: impl FnOnce(&LoadSide) -> Option<(Frame, FixedPointInfo)>,
    rates: impl FnOnce(&[Vector3<f64>; 3]) -> Rates,
) -> FlatReference {
    if *r == Vector3::zeros() {
        return zero_offset_pass_with(p, derivs, &load, rates);
    }
    match solve(&load) {
        Some((fr, _)) => final_pass_with(p, derivs, &load, r, &fr.w, rates),
        None => refuse_unconverged(fixed_point(p, derivs, &load, b1d, r)).0,
    }
}

/// The flat map of [`flat_reference_with_offset`] solved by the plain fixed-point iteration
/// on (R_d, Ω_d) from `R_d r = 0`: repeated until R_d changes by less than
/// [`FIXED_POINT_TOL`] or [`MAX_PASSES`] passes (7-10 on the paper's circle). The reference
/// the Newton solver is tested against, and its fallback. Allocation-free.
pub fn flat_reference_fixed_point(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
) -> (FlatReference, FixedPointInfo) {
    fixed_point(p, derivs, &LoadSide::new(p, derivs), b1d, r)
}

fn fixed_point(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    load: &LoadSide,
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
) -> (FlatReference, FixedPointInfo) {
    let zero = Vector3::zeros();
    // R_d r = 0 to start: the offset terms vanish whatever R, Ω are.
    let mut out = pass(p, derivs, load, b1d, &zero, &Matrix3::identity(), &zero);
    let mut info = FixedPointInfo { passes: 0, change: [0.0; MAX_PASSES], omega_change: [0.0; MAX_PASSES], newton: false, jacobians: 0 };
    if *r == zero {
        return (out, info);
    }
    for k in 0..MAX_PASSES {
        let next = pass(p, derivs, load, b1d, r, &out.rot_d, &out.omega_d);
        info.change[k] = (next.rot_d - out.rot_d).norm();
        info.omega_change[k] = (next.omega_d - out.omega_d).norm();
        info.passes = k + 1;
        out = next;
        if info.change[k] < FIXED_POINT_TOL {
            break;
        }
    }
    (out, info)
}

/// Most Newton steps [`flat_reference_with_offset`] takes (after its cheap steps) before it
/// falls back to the fixed-point iteration (never reached on the paper's runs: Newton alone
/// from the zero-offset y reaches machine precision in 3 steps).
pub const MAX_NEWTON: usize = 6;

/// The offset terms' unknown, reduced: y = (F, Ḟ) (world, N and N/s), the thrust vector
/// and its rate. (R_d, Ω_d) follow from y by the frame construction, and the offset terms
/// (R_d r)⁽ⁿ⁾ ≈ R_d hat(Ω_d)ⁿ r (n = 2, 3) from (R_d, Ω_d); the map is solved for
/// `y = c − m_Q (w₂(y), w₃(y))`, `c` the offset-free part. Written in world terms:
/// ρ = R_d r, ω = R_d Ω_d, so `R_d hat(Ω_d)ⁿ r = (ω×)ⁿ ρ`.
struct Frame {
    /// R_d = [b1 b2 b3] (columns), body to world.
    rot: Matrix3<f64>,
    /// Ω_d = R_dᵀ ω, body, rad/s.
    omega: Vector3<f64>,
    /// (w₂, w₃, w₄) = ((ω×)ⁿ ρ), n = 2..4, world, m/sⁿ (w₄ for the final pass only).
    w: [Vector3<f64>; 3],
}

/// The frame, the offset terms and (into `jacobian`, if given) their derivative
/// ∂(w₂, w₃)/∂y (6×6) with respect to y = (F, Ḟ), in closed form (forward mode by hand; each δ is a 3×6 or 1×6 block):
/// `b3 = F/‖F‖`, `ḃ3 = (Ḟ − b3 (b3·Ḟ))/‖F‖`, `b1 = u/‖u‖` with `u = b1d − b3 (b3·b1d)`
/// (= −b3 × (b3 × b1d)/‖b3 × b1d‖), `b2 = b3 × b1`, `ω = b3 × ḃ3 + (b2·ḃ1) b3` with
/// `b2·ḃ1 = −(b3·b1d)(b2·ḃ3)/‖u‖`, `ρ = R_d r`.
fn frame(y: &Vector6<f64>, b1d: &Vector3<f64>, r: &Vector3<f64>, jacobian: Option<&mut Matrix6<f64>>) -> Frame {
    let parts = FrameParts::at(y, b1d, r);
    if let Some(dw) = jacobian {
        parts.jacobian(b1d, r, dw);
    }
    parts.frame()
}

/// The intermediates of [`frame`] at one y (world; names as there): what the cheap steps of
/// [`solve_y`] need (`v2`, `v3`), inlined into them, and what the Jacobian reuses.
#[derive(Clone, Copy)]
struct FrameParts {
    f1: Vector3<f64>,
    n: f64,
    s: f64,
    k: f64,
    m: f64,
    p: f64,
    yaw: f64,
    oo: f64,
    b1: Vector3<f64>,
    b2: Vector3<f64>,
    b3: Vector3<f64>,
    b3_dot: Vector3<f64>,
    omega: Vector3<f64>,
    rho: Vector3<f64>,
    v1: Vector3<f64>,
    v2: Vector3<f64>,
    v3: Vector3<f64>,
}

impl FrameParts {
    /// The frame and the offset terms at y (see [`frame`]), by a route with a short chain of
    /// dependent operations (the cheap steps of `solve_y` are latency-bound: each step needs
    /// the last): `b2 = (F × b1d)/‖F × b1d‖` (= b3 × b1 for b1 = −b3 × (b3 × b1d)/‖·‖), so
    /// its norm runs beside ‖F‖ instead of after it; `b1 = b2 × b3`; with b2 ⊥ b3,
    /// `b2·ḃ3 = (b2·Ḟ)/‖F‖` and `‖u‖ = ‖F × b1d‖/‖F‖`, so `b2·ḃ1 = −k (b2·Ḟ)/‖F × b1d‖`;
    /// `b3 × ḃ3 = b3 × Ḟ/‖F‖`; and `(ω×)² ρ = ω (ω·ρ) − ρ ‖ω‖²`,
    /// `(ω×)³ ρ = −‖ω‖² (ω × ρ)`, `(ω×)⁴ ρ = −‖ω‖² (ω×)² ρ`. The same quantities as the
    /// definitions in [`frame`], to rounding (`cheap_frame_is_the_definitions_frame`).
    #[inline(always)]
    fn at(y: &Vector6<f64>, b1d: &Vector3<f64>, r: &Vector3<f64>) -> Self {
        let f0 = Vector3::new(y[0], y[1], y[2]);
        let f1 = Vector3::new(y[3], y[4], y[5]);
        let n = f0.dot(&f0).sqrt();
        let n_inv = n.recip();
        let b3 = f0 * n_inv;
        let c = f0.cross(b1d);
        let c_norm = c.dot(&c).sqrt();
        let c_inv = c_norm.recip();
        let b2 = c * c_inv;
        let b1 = b2.cross(&b3);
        let k = b3.dot(b1d);
        let yaw = -(k * b2.dot(&f1)) * c_inv;
        let omega = b3.cross(&f1) * n_inv + b3 * yaw;
        let rho = b1 * r[0] + b2 * r[1] + b3 * r[2];
        let oo = omega.dot(&omega);
        let v1 = omega.cross(&rho);
        let v2 = omega * omega.dot(&rho) - rho * oo;
        let v3 = v1 * -oo;
        // For the Jacobian only (the cheap steps leave these unused).
        let s = b3.dot(&f1);
        let b3_dot = (f1 - b3 * s) * n_inv;
        let (m, p) = (c_norm * n_inv, b2.dot(&f1) * n_inv);
        FrameParts { f1, n, s, k, m, p, yaw, oo, b1, b2, b3, b3_dot, omega, rho, v1, v2, v3 }
    }

    /// R_d, Ω_d (body) and the offset terms.
    #[inline(always)]
    fn frame(&self) -> Frame {
        let (b1, b2, b3, omega) = (self.b1, self.b2, self.b3, self.omega);
        Frame {
            rot: Matrix3::from_columns(&[b1, b2, b3]),
            omega: Vector3::new(b1.dot(&omega), b2.dot(&omega), b3.dot(&omega)),
            w: [self.v2, self.v3, self.v2 * -self.oo],
        }
    }

    /// ∂(w₂, w₃)/∂y into `dw` (see [`frame`]).
    fn jacobian(&self, b1d: &Vector3<f64>, r: &Vector3<f64>, dw: &mut Matrix6<f64>) {
        let FrameParts { f1, n, s, k, m, p, yaw, b1, b2, b3, b3_dot, omega, rho, v1, v2, .. } = *self;
        // Column j: the derivative along the j-th unit vector of y. Along F (j < 3) every
        // quantity moves; along Ḟ (j ≥ 3) only ḃ3 and what follows from it (b1, b2, b3, ρ
        // stay).
        let unit = |i: usize| Vector3::from_fn(|l, _| if l == i { 1.0 } else { 0.0 });
        let mut put = |j: usize, d_omega: Vector3<f64>, d_rho: Vector3<f64>| {
            let d_v1 = d_omega.cross(&rho) + omega.cross(&d_rho);
            let d_v2 = d_omega.cross(&v1) + omega.cross(&d_v1);
            let d_v3 = d_omega.cross(&v2) + omega.cross(&d_v2);
            for i in 0..3 {
                dw[(i, j)] = d_v2[i];
                dw[(i + 3, j)] = d_v3[i];
            }
        };
        for j in 0..3 {
            let d_f0 = unit(j);
            let d_n = b3[j];
            let d_b3 = (d_f0 - b3 * d_n) / n;
            let d_s = f1.dot(&d_b3);
            let d_b3_dot = (-(b3 * d_s) - d_b3 * s - b3_dot * d_n) / n;
            let d_k = b1d.dot(&d_b3);
            let d_u = -(b3 * d_k) - d_b3 * k;
            let d_m = b1.dot(&d_u);
            let d_b1 = (d_u - b1 * d_m) / m;
            let d_b2 = d_b3.cross(&b1) + b3.cross(&d_b1);
            let d_p = b3_dot.dot(&d_b2) + b2.dot(&d_b3_dot);
            let d_yaw = -(d_k * p + d_p * k + d_m * yaw) / m;
            let d_omega = d_b3.cross(&b3_dot) + b3.cross(&d_b3_dot) + b3 * d_yaw + d_b3 * yaw;
            put(j, d_omega, d_b1 * r[0] + d_b2 * r[1] + d_b3 * r[2]);
        }
        for j in 0..3 {
            let d_f1 = unit(j);
            let d_b3_dot = (d_f1 - b3 * b3[j]) / n;
            let d_yaw = -(b2.dot(&d_b3_dot) * k) / m;
            put(j + 3, b3.cross(&d_b3_dot) + b3 * d_yaw, Vector3::zeros());
        }
    }
}

/// y = (F, Ḟ) as one 6-vector.
#[inline(always)]
fn stack6(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a[0], a[1], a[2], b[0], b[1], b[2])
}

/// `a x = b` for a 6×6 `a` that is strictly diagonally dominant by rows (as `I + m_Q
/// ∂w/∂y` is when the offset terms are small), by Gaussian elimination without pivoting
/// (stable for such matrices; dominance is kept by every elimination step), factored once
/// and solved for a right-hand side. Allocation-free.
struct Lu6 {
    a: [[f64; 6]; 6],
}

impl Lu6 {
    /// Factors `m`; `None` unless it is strictly diagonally dominant by rows and finite.
    fn dominant(m: &Matrix6<f64>) -> Option<Self> {
        let mut a: [[f64; 6]; 6] = core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)]));
        for (i, row) in a.iter().enumerate() {
            let mut off = 0.0;
            for (j, x) in row.iter().enumerate() {
                if j != i {
                    off += x.abs();
                }
            }
            if !(row[i].abs() > off && off.is_finite()) {
                return None;
            }
        }
        for k in 0..6 {
            let (top, rest) = a.split_at_mut(k + 1);
            let pivot = &top[k];
            for row in rest.iter_mut() {
                let l = row[k] / pivot[k];
                row[k] = l;
                for j in k + 1..6 {
                    row[j] -= l * pivot[j];
                }
            }
        }
        Some(Lu6 { a })
    }

    /// The solution x of `a x = b`.
    fn solve(&self, b: &Vector6<f64>) -> Vector6<f64> {
        let a = &self.a;
        let mut x: [f64; 6] = core::array::from_fn(|i| b[i]);
        for i in 1..6 {
            for j in 0..i {
                x[i] -= a[i][j] * x[j];
            }
        }
        for i in (0..6).rev() {
            for j in i + 1..6 {
                x[i] -= a[i][j] * x[j];
            }
            x[i] /= a[i][i];
        }
        Vector6::from(x)
    }
}

/// The Newton step's linear solve: [`Lu6`] for a diagonally dominant Jacobian (the usual
/// case), nalgebra's LU with partial pivoting otherwise.
enum Solver {
    Dominant(Lu6),
    Pivoted(nalgebra::LU<f64, nalgebra::U6, nalgebra::U6>),
}

impl Solver {
    /// Factors `m`; `None` if it is singular.
    fn new(m: &Matrix6<f64>) -> Option<Self> {
        match Lu6::dominant(m) {
            Some(lu) => Some(Solver::Dominant(lu)),
            None => {
                let lu = m.lu();
                lu.is_invertible().then_some(Solver::Pivoted(lu))
            }
        }
    }

    /// The solution x of `m x = b` (`None` from a singular pivoted factor).
    fn solve(&self, b: &Vector6<f64>) -> Option<Vector6<f64>> {
        match self {
            Solver::Dominant(lu) => Some(lu.solve(b)),
            Solver::Pivoted(lu) => lu.solve(b),
        }
    }
}

/// y = (F, Ḟ) without the offset terms: `c = (m_Q(ẍ_S + g e3) + m_L(ẍ_L + g e3), m_Q x_S⁽³⁾
/// + m_L x_L⁽³⁾)`, the zero-offset y; the map is solved for `y = c − m_Q (w₂, w₃)(y)`.
#[inline(always)]
fn offset_free_y(p: &Params, derivs: &[Vector3<f64>; 7], load: &LoadSide) -> Vector6<f64> {
    let (m_q, m_l) = (p.quad_mass, p.load_mass);
    let ge3 = Vector3::new(0.0, 0.0, p.gravity);
    stack6(&((load.x_s[2] + ge3) * m_q + (derivs[2] + ge3) * m_l), &(load.x_s[3] * m_q + derivs[3] * m_l))
}

/// Most cheap fixed-point steps on y before [`solve_y`] gives up on them (at the largest
/// contraction it accepts, [`CHEAP_RATIO`], 17 steps gain 17 digits).
const MAX_CHEAP: usize = 17;

/// [`solve_y`] switches to Newton once a cheap step shrinks by less than this.
const CHEAP_RATIO: f64 = 0.1;

/// [`solve_y`] counts the final pass as one more step where two successive cheap
/// steps shrink by at least this much (the paper's circle: ≤ 0.016 per step).
const FAST_RATIO: f64 = 0.05;

/// Solves `y = G(y) := c − m_Q (w₂, w₃)(y)` from the zero-offset y = c: first by the plain
/// iteration `y ← G(y)` with the closed-form [`frame`] (no jets, no Jacobian: about a tenth
/// of a pass of jets each), which contracts by ≤ 0.03 per step on the paper's circle; it stops
/// once the error left, estimated from the last two steps as `step · ratio/(1 − ratio)`, is
/// below `eps ‖y‖` (`eps ‖c‖`), or, where the last two steps contracted by ≤ [`FAST_RATIO`],
/// once the error the final pass leaves (one more contraction) is. If a step shrinks by less than [`CHEAP_RATIO`] (fast references, heavy
/// offsets: ~0.3 at 0.5 Hz) it continues with [`newton`] from the iterate reached. Same
/// equation, same solution as the fixed point on jets ([`flat_reference_fixed_point`]).
/// Returns (R_d, Ω_d) at the solution (Ω_d body) with the record, `None` as [`newton`].
/// With `RECORD = false` the cheap steps skip the record (`change`, `omega_change` stay 0;
/// the steps, and so the result, are the same: the record only reads the iterates).
#[inline(always)]
fn solve_y<const RECORD: bool>(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    load: &LoadSide,
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
) -> Option<(Frame, FixedPointInfo)> {
    let m_q = p.quad_mass;
    let c = offset_free_y(p, derivs, load);
    let mut y = c;
    let mut info = FixedPointInfo { passes: 0, change: [0.0; MAX_PASSES], omega_change: [0.0; MAX_PASSES], newton: true, jacobians: 0 };
    // The last step's length, the contraction over the last two steps (unknown after the
    // first) and the one before.
    let (mut step, mut ratio, mut last_ratio) = (f64::INFINITY, 1.0, 1.0);
    // The previous iterate's frame, for the record only.
    let mut prev: Option<Frame> = None;
    // The tolerance's scale: ‖y‖ moves from ‖c‖ by the offset terms only (≤ 3 % on the
    // paper's runs), so ‖c‖, once, serves as well as ‖y‖ at every step.
    let scale = f64::EPSILON * c.norm();
    // Iteration k makes the frame at y (the k-th iterate; the frame's intermediates, inlined),
    // tests the stop after step k, and takes step k + 1. Only y and the step lengths carry
    // over from one iteration to the next (the frame is rebuilt from y), which keeps the
    // loop's registers few.
    for k in 0..=MAX_CHEAP {
        let fr = FrameParts::at(&y, b1d, r);
        if k > 0 {
            if RECORD && k <= MAX_PASSES {
                let (a, b) = (fr.frame(), prev.take().unwrap_or_else(|| fr.frame()));
                info.change[k - 1] = (a.rot - b.rot).norm();
                info.omega_change[k - 1] = (a.omega - b.omega).norm();
            }
            info.passes = k;
            // The error left in y is ~ step · q/(1 − q) for a contraction q. Where the steps
            // contract fast and evenly (q ≤ FAST_RATIO over the last two steps, as on the
            // paper's runs), the final pass, which is one more step of the same map (its frame
            // is this frame: newton_frame_is_the_jets_frame), shrinks it by q again, so the
            // loop may stop one step earlier. (`q`: the larger ratio; both are finite.)
            let q = if ratio > last_ratio { ratio } else { last_ratio };
            let left = if q <= FAST_RATIO { step * q * q } else { step * ratio };
            if step <= scale || (ratio < 0.5 && left <= scale * (1.0 - ratio)) {
                return Some((fr.frame(), info));
            }
            if (ratio > CHEAP_RATIO && k > 1) || k == MAX_CHEAP {
                break;
            }
        }
        if RECORD {
            prev = Some(fr.frame());
        }
        let y_next = c - stack6(&fr.v2, &fr.v3) * m_q;
        let last_step = step;
        last_ratio = ratio;
        step = (y_next - y).norm();
        if !step.is_finite() {
            return None;
        }
        ratio = if k == 0 { 1.0 } else { step / last_step };
        y = y_next;
    }
    newton(b1d, r, m_q, &c, y, info)
}

/// Newton on `g(y) = y − c + m_Q (w₂, w₃)(y) = 0` from `y` (where [`solve_y`]'s cheap
/// steps left it; `info` their record, continued), with the
/// Jacobian `I + m_Q ∂(w₂, w₃)/∂y` in closed form ([`frame`]) at the iterates reached by
/// steps above 1e-5 ‖y‖, then kept (chord steps). Stops once the predicted error after a
/// step or the step itself is
/// below `eps ‖y‖`. Returns (R_d, Ω_d) of the solution (Ω_d body) with the record, or
/// `None` when it does not settle within [`MAX_NEWTON`] steps, leaves the finite numbers or
/// meets a singular Jacobian.
fn newton(
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
    m_q: f64,
    c: &Vector6<f64>,
    mut y: Vector6<f64>,
    mut info: FixedPointInfo,
) -> Option<(Frame, FixedPointInfo)> {
    let c = *c;
    let mut dw = Matrix6::zeros();
    let mut fr = frame(&y, b1d, r, Some(&mut dw));
    let mut lu = Solver::new(&(Matrix6::identity() + dw * m_q))?;
    info.jacobians += 1;
    let start = info.passes;
    let (mut last_step, mut fresh) = (f64::INFINITY, true);
    for k in 0..MAX_NEWTON {
        let g = y - c + stack6(&fr.w[0], &fr.w[1]) * m_q;
        let dy = lu.solve(&g)?;
        y -= dy;
        let step = dy.norm();
        if !step.is_finite() {
            return None;
        }
        let scale = f64::EPSILON * y.norm();
        // The error left after this step: K step² (K = step/last_step² observed) after a
        // step with a Jacobian of its own iterate, step × (step/last_step) after a chord step.
        let predicted = match (k, fresh) {
            (0, _) => f64::INFINITY,
            (_, true) => step * step * (step / (last_step * last_step)),
            (_, false) => step * (step / last_step),
        };
        let done = step <= scale || predicted <= scale;
        // A new Jacobian while the steps are large; once a step is below 1e-5 ‖y‖ the
        // Jacobian's further change is of that relative size, and the chord steps (same
        // Jacobian) still gain ~5 digits each.
        let refresh = !done && step > 1e-5 * y.norm();
        fresh = refresh;
        let next = frame(&y, b1d, r, if refresh { Some(&mut dw) } else { None });
        if refresh {
            lu = Solver::new(&(Matrix6::identity() + dw * m_q))?;
            info.jacobians += 1;
        }
        if start + k < MAX_PASSES {
            info.change[start + k] = (next.rot - fr.rot).norm();
            info.omega_change[start + k] = (next.omega - fr.omega).norm();
        }
        info.passes = start + k + 1;
        fr = next;
        if done {
            return Some((fr, info));
        }
        last_step = step;
    }
    None
}

/// The flat reference of control.md §1 at one time: `zero_offset = false` uses the
/// offset `p.offset` (controller C_O), `true` the zero-offset map with r = 0 inside
/// (controller C_Z). See [`flat_reference_with_offset`] for the inputs and the steps.
pub fn flat_reference(p: &Params, derivs: &[Vector3<f64>; 7], b1d: &Vector3<f64>, zero_offset: bool) -> FlatReference {
    let r = if zero_offset { Vector3::zeros() } else { p.offset };
    flat_reference_unrecorded(p, derivs, b1d, &r)
}

/// [`flat_reference`] of a trajectory at time `t` (s), with its heading `yaw_direction(t)`.
pub fn flat_reference_at(p: &Params, traj: &dyn Trajectory, t: f64, zero_offset: bool) -> FlatReference {
    let r = if zero_offset { Vector3::zeros() } else { p.offset };
    flat_reference_of(p, traj, t, &r)
}

/// [`flat_reference_unrecorded`] of a trajectory at time `t` (s) with its heading
/// `yaw_direction(t)` and the offset `r` (body, m): the same reference, bit for bit, with the
/// trajectory's calls inside the dispatched build (one dispatch per map).
pub fn flat_reference_of(p: &Params, traj: &dyn Trajectory, t: f64, r: &Vector3<f64>) -> FlatReference {
    unrecorded_of(p, Source::Traj(traj, t), r)
}

/// Low-angular-acceleration estimate of `(R_d r)⁽ⁿ⁾ ≈ R_d hat(Ω_d)ⁿ r` (eq. 17-18,
/// fixed), world, m/sⁿ. The exact second derivative adds `R_d hat(Ω̇_d) r`, which the
/// paper drops.
pub fn offset_derivative(reference: &FlatReference, r: &Vector3<f64>, n: u32) -> Vector3<f64> {
    let h = hat(&reference.omega_d);
    let mut v = *r;
    for _ in 0..n {
        v = h * v;
    }
    reference.rot_d * v
}

#[cfg(test)]
mod tests {
    //! The flat map on the paper's circle and at hover: SO(3), hover values, fixed-point
    //! convergence, and its derivatives against central finite differences over t.
    use super::*;
    use crate::math::vee;
    use crate::test_support::rounding_bound;
    use crate::trajectory::{Circle, Hover, Lissajous};
    use approx::assert_relative_eq;

    /// Per-entry rounding of a frame b1 = −b3 × (b3 × b1d)/‖·‖, b2 = b3 × b1 from a
    /// normalised b3 (normalisation 5, two crosses 6, norm and reciprocal 5, scale 1, b2's
    /// cross 3, the check's 3-term dot 3 and its second side: 27 ops on unit vectors).
    const FRAME_OPS: f64 = 27.0;

    /// Table II of the paper: r = (0.05, 0.05, −0.05).
    fn paper_params() -> Params {
        let inertia = Matrix3::from_diagonal(&Vector3::new(2.32e-3, 2.32e-3, 0.4e-3));
        Params {
            quad_mass: 0.5,
            load_mass: 0.087,
            inertia,
            inertia_inv: inertia.try_inverse().unwrap(),
            cable_length: 1.0,
            offset: Vector3::new(0.05, 0.05, -0.05),
            gravity: 9.81,
            inertia_diagonal: false,
        }
    }

    /// The circle of eq. 41, A = 3 m, f = 0.3 Hz.
    fn paper_circle() -> Circle {
        Circle::new(3.0, 0.3)
    }

    /// One trajectory of every native kind (the paper's circle, a faster circle, a hover, a
    /// figure eight, a Fourier series and a closed MinSnap through four points).
    fn trajectory_kinds() -> Vec<Box<dyn Trajectory>> {
        vec![
            Box::new(paper_circle()),
            Box::new(Circle::new(3.0, 0.5)),
            Box::new(Hover { point: Vector3::new(1.0, -2.0, 0.5) }),
            Box::new(Lissajous::figure8(Vector3::zeros(), 2.0, 0.2)),
            Box::new(
                crate::fourier::Fourier::new(
                    4.0,
                    Vector3::new(0.0, 0.0, 1.0),
                    vec![Vector3::new(1.0, 0.5, 0.1), Vector3::new(0.1, 0.2, 0.05)],
                    vec![Vector3::new(0.3, 1.0, 0.0), Vector3::new(0.0, 0.1, 0.02)],
                )
                .unwrap(),
            ),
            Box::new(
                crate::min_snap::MinSnap::new(
                    vec![Vector3::zeros(), Vector3::new(2.0, 1.0, 0.5), Vector3::new(3.0, -1.0, 1.0), Vector3::new(0.0, 0.0, 0.0)],
                    vec![0.0, 2.0, 4.0, 6.0],
                    true,
                )
                .unwrap(),
            ),
        ]
    }

    /// The closed-form final pass against the pass of jets (`closed_form_final_pass_is_the_pass_of_jets`
    /// derives it): 80 ops, factor 2 for the two sides, on the scale `scale`.
    fn final_pass_tol(scale: f64) -> f64 {
        rounding_bound(80.0, scale, 2.0)
    }

    /// The differences of R_d, Ω_d, Ω̇_d and f_d between `a` and `b` with their bounds
    /// ([`final_pass_tol`]) at the thrust vector's
    /// derivatives `f` (F, Ḟ, F̈) and heading `b1d`: b's unit, ḃ ≤ s1 = ‖Ḟ‖/(‖F‖ ‖u‖), b̈ ≤ s2 =
    /// ‖F̈‖/(‖F‖ ‖u‖) + 3 s1² (u = b1d across b3), Ω_d on s1, Ω̇_d on s2 + s1², f_d on ‖F‖.
    fn final_pass_errors(a: &FlatReference, b: &FlatReference, f: &[Vector3<f64>; 3], b1d: &Vector3<f64>) -> [(f64, f64); 4] {
        let b3 = f[0].normalize();
        let m = (b1d - b3 * b3.dot(b1d)).norm();
        let s1 = f[1].norm() / (f[0].norm() * m);
        let s2 = f[2].norm() / (f[0].norm() * m) + 3.0 * s1 * s1;
        [
            ((a.rot_d - b.rot_d).amax(), final_pass_tol(1.0)),
            ((a.omega_d - b.omega_d).amax(), final_pass_tol(1.0 + s1)),
            ((a.omega_d_dot - b.omega_d_dot).amax(), final_pass_tol(1.0 + s2 + s1 * s1)),
            ((a.thrust_d - b.thrust_d).abs(), final_pass_tol(f[0].norm())),
        ]
    }

    const TIMES: [f64; 4] = [0.0, 0.9, 2.1, 3.3];

    fn at(p: &Params, t: f64, zero_offset: bool) -> FlatReference {
        flat_reference_at(p, &paper_circle(), t, zero_offset)
    }

    /// Max over TIMES of ‖(measured) − FD‖ for a quantity and its claimed derivative.
    fn fd_error(
        p: &Params,
        zero_offset: bool,
        value: impl Fn(&FlatReference) -> Vector3<f64>,
        claimed: impl Fn(&FlatReference) -> Vector3<f64>,
    ) -> f64 {
        let h = 1e-4;
        TIMES
            .iter()
            .map(|&t| {
                let fd = (value(&at(p, t + h, zero_offset)) - value(&at(p, t - h, zero_offset))) / (2.0 * h);
                (fd - claimed(&at(p, t, zero_offset))).norm()
            })
            .fold(0.0, f64::max)
    }

    /// vee(R_dᵀ Ṙ_d) with Ṙ_d by central differences (the skew part).
    fn omega_fd(p: &Params, t: f64, zero_offset: bool) -> Vector3<f64> {
        let h = 1e-4;
        let rd = (at(p, t + h, zero_offset).rot_d - at(p, t - h, zero_offset).rot_d) / (2.0 * h);
        let m = at(p, t, zero_offset).rot_d.transpose() * rd;
        vee(&((m - m.transpose()) * 0.5))
    }

    fn omega_fd_error(p: &Params, zero_offset: bool) -> f64 {
        TIMES.iter().map(|&t| (omega_fd(p, t, zero_offset) - at(p, t, zero_offset).omega_d).norm()).fold(0.0, f64::max)
    }

    #[test]
    fn hover_hangs_straight_down() {
        let p = paper_params();
        let point = Vector3::new(1.0, 2.0, 3.0);
        let hover = Hover { point };
        let (m, g) = (p.quad_mass + p.load_mass, p.gravity);
        // A hover uses no libm, so these are pure IEEE arithmetic; the bounds still come
        // from the op counts (factor 2: the two sides of each comparison).
        for zero_offset in [true, false] {
            let f = flat_reference_at(&p, &hover, 7.0, zero_offset);
            // q_d = −a/‖a‖: norm 4 + division 1, unit.
            assert_relative_eq!(f.q_d, -Vector3::z(), epsilon = rounding_bound(5.0, 1.0, 2.0));
            assert_relative_eq!(f.rot_d, Matrix3::identity(), epsilon = rounding_bound(FRAME_OPS, 1.0, 2.0));
            // F = m_Q(ẍ_Q + g e3) + m_L(ẍ_L + g e3) (4 ops) and f_d = F · b3 (3), on m g.
            assert_relative_eq!(f.thrust_d, m * g, epsilon = rounding_bound(7.0, m * g, 2.0));
            assert_eq!(f.omega_d, Vector3::zeros());
            assert_eq!(f.omega_d_dot, Vector3::zeros());
            assert_eq!(f.q_d_dot, Vector3::zeros());
            let r = if zero_offset { Vector3::zeros() } else { p.offset };
            // x_L − L q_d (2) − R_d r (3-term dots, R_d's own FRAME_OPS error times |r|), on |x_L| + L + |r|.
            let x_tol = rounding_bound(5.0 + FRAME_OPS, point.norm() + p.cable_length + r.norm(), 2.0);
            assert_relative_eq!(f.x_q, point + Vector3::z() - r, epsilon = x_tol);
        }
    }

    #[test]
    fn attitude_is_in_so3() {
        let p = paper_params();
        for zero_offset in [true, false] {
            for t in [0.0, 0.4, 1.7, 2.9] {
                let r = at(&p, t, zero_offset).rot_d;
                let e = (r.transpose() * r - Matrix3::identity()).norm();
                let det = r.determinant() - 1.0;
                // The circle goes through libm, the frame's rounding does not depend on it:
                // FRAME_OPS per entry, Frobenius norm over 9 entries ≤ 3 × max.
                let e_tol = 3.0 * rounding_bound(FRAME_OPS, 1.0, 2.0);
                // det R − 1 ≈ ½ tr(RᵀR − I) ≤ 1.5 × the entry error, plus the 3x3 determinant (9).
                let det_tol = 1.5 * rounding_bound(FRAME_OPS, 1.0, 2.0) + rounding_bound(9.0, 1.0, 2.0);
                assert!(e < e_tol, "‖RᵀR − I‖ = {e:e} at t = {t} (bound {e_tol:e})");
                assert!(det.abs() < det_tol, "det R − 1 = {det:e} at t = {t} (bound {det_tol:e})");
            }
        }
    }

    #[test]
    fn zero_offset_flag_is_the_map_with_r_zero() {
        let mut p = paper_params();
        let a = at(&p, 1.3, true);
        p.offset = Vector3::zeros();
        let (b, info) = flat_reference_with_offset(&p, &paper_circle().derivatives(1.3), &Vector3::x(), &p.offset);
        assert_eq!(a, b);
        assert_eq!(info.passes, 0);
        assert_eq!(a, at(&p, 1.3, false));
    }

    #[test]
    fn fixed_point_converges_on_the_paper_circle() {
        // The reference iteration (the pre-Newton solver, kept as the fallback).
        // Contracts by ≤ 0.03 per pass; 7-10 passes reach ‖ΔR_d‖ ≤ 1e-15 over a period.
        let p = paper_params();
        let c = paper_circle();
        let fmt = |v: &[f64]| v.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(" ");
        for i in 0..200 {
            let t = i as f64 * (1.0 / 0.3) / 200.0;
            let d = c.derivatives(t);
            let (f, info) = flat_reference_fixed_point(&p, &d, &Vector3::x(), &p.offset);
            let n = info.passes;
            if i % 40 == 0 {
                eprintln!(
                    "t = {t:.3}: {n} passes, ΔR per pass [{}], ΔΩ per pass [{}]",
                    fmt(&info.change[..n]),
                    fmt(&info.omega_change[..n])
                );
            }
            let last = info.change[n - 1];
            // Two passes at the fixed point differ by their own rounding only: ≤ FRAME_OPS ulp
            // per entry (factor 1: eps/2 per op, two evaluations), Frobenius ≤ 3 × max. Below
            // FIXED_POINT_TOL the loop stops; if this platform's floor is above it the loop
            // runs MAX_PASSES and ends at the floor.
            let floor_r = 3.0 * rounding_bound(FRAME_OPS, 1.0, 1.0);
            assert!(
                last < FIXED_POINT_TOL || (n == MAX_PASSES && last <= floor_r),
                "t = {t}: last ΔR = {last:e} after {n} passes (floor {floor_r:e})"
            );
            for k in 1..4 {
                let ratio = info.change[k] / info.change[k - 1];
                assert!(ratio < 0.05, "t = {t}: contraction ratio {ratio} at pass {k} (bound 0.05)");
            }
            // One more pass moves nothing beyond rounding.
            let again = pass(&p, &d, &LoadSide::new(&p, &d), &Vector3::x(), &p.offset, &f.rot_d, &f.omega_d);
            let dr = (again.rot_d - f.rot_d).norm();
            let dw = (again.omega_d - f.omega_d).norm();
            // ≤ 0.05 × the last change (the contraction) plus one pass's rounding; Ω_d = b·ḃ
            // from first-order jet coefficients: twice the frame's ops plus the dot (57), on
            // 1 + |Ω_d| (the unit value coefficients enter every first-order product).
            let (tol_r, tol_w) =
                (0.05 * last + floor_r, 0.05 * info.omega_change[n - 1] + rounding_bound(57.0, 1.0 + f.omega_d.norm(), 2.0));
            assert!(dr < tol_r && dw < tol_w, "t = {t}: residual ΔR {dr:e}, ΔΩ {dw:e} (bounds {tol_r:e}, {tol_w:e})");
        }
    }

    #[test]
    fn cable_direction_derivatives_match_finite_differences() {
        let p = paper_params();
        let e1 = fd_error(&p, false, |f| f.q_d, |f| f.q_d_dot);
        let e2 = fd_error(&p, false, |f| f.q_d_dot, |f| f.q_d_ddot);
        let ev = fd_error(&p, false, |f| f.x_l, |f| f.v_l);
        eprintln!("q̇_d vs FD {e1:.2e}, q̈_d vs FD {e2:.2e}, v_L vs FD {ev:.2e}");
        assert!(e1 < 1e-7 && e2 < 1e-7 && ev < 1e-7, "q̇ {e1:e}, q̈ {e2:e}, v {ev:e} (bound 1e-7)");
        for t in TIMES {
            let f = at(&p, t, false);
            // One normalisation (5) and the check's norm (4), unit.
            assert_relative_eq!(f.q_d.norm(), 1.0, epsilon = rounding_bound(9.0, 1.0, 2.0));
            // q̇ = (ȧ − q (q·ȧ))/‖a‖ (dot 3, scale and subtract 2, division 1), q's own error
            // (9) and the check dot (3): 18 ops on ‖ȧ‖/‖a‖ (the terms, not their difference).
            let d = paper_circle().derivatives(t);
            let mag = d[3].norm() / (d[2] + Vector3::new(0.0, 0.0, p.gravity)).norm();
            assert!(f.q_d.dot(&f.q_d_dot).abs() < rounding_bound(18.0, mag, 2.0));
        }
    }

    #[test]
    fn zero_offset_angular_velocity_matches_finite_differences() {
        let p = paper_params();
        let ew = omega_fd_error(&p, true);
        let ewd = fd_error(&p, true, |f| f.omega_d, |f| f.omega_d_dot);
        eprintln!("r = 0: Ω_d vs FD {ew:.2e}, Ω̇_d vs FD {ewd:.2e}");
        assert!(ew < 1e-6, "Ω_d vs vee(R_dᵀ Ṙ_d) by FD: {ew:e} (bound 1e-6)");
        assert!(ewd < 1e-6, "Ω̇_d vs FD of Ω_d: {ewd:e} (bound 1e-6)");
    }

    #[test]
    fn zero_offset_thrust_is_the_newton_euler_force() {
        // f_d b3 = m_Q(ẍ_Q + g e3) + m_L(ẍ_L + g e3), ẍ_Q by central differences of x_q.
        let p = paper_params();
        let h = 1e-3;
        let ge3 = Vector3::new(0.0, 0.0, p.gravity);
        for t in TIMES {
            let a_q = (at(&p, t + h, true).x_q - 2.0 * at(&p, t, true).x_q + at(&p, t - h, true).x_q) / (h * h);
            let f = at(&p, t, true);
            let force = (a_q + ge3) * p.quad_mass + (f.a_l + ge3) * p.load_mass;
            let e = (force - f.rot_d.column(2) * f.thrust_d).norm();
            assert!(e < 1e-5, "‖F − f_d b3‖ = {e:e} at t = {t} (bound 1e-5)");
        }
    }

    #[test]
    fn offset_map_derivatives_carry_the_low_angular_acceleration_error() {
        // With r ≠ 0, Ω_d and Ω̇_d come from jets that take (R_d r)⁽ⁿ⁾ ≈ R_d hat(Ω_d)ⁿ r
        // (eq. 17, fixed). The true derivative of the resulting R_d(t) also sees how R_d, Ω_d
        // themselves move (the R_d hat(Ω̇_d) r-type terms), so finite differences agree only
        // to the size of those terms (control.md §7: "off by 3e-2"). Measured, bounded loosely.
        let p = paper_params();
        let ew = omega_fd_error(&p, false);
        let ewd = fd_error(&p, false, |f| f.omega_d, |f| f.omega_d_dot);
        eprintln!("r = r1: Ω_d vs FD {ew:.2e}, Ω̇_d vs FD {ewd:.2e}");
        assert!(ew < 0.1 && ewd < 1.0, "Ω {ew:e} (bound 0.1), Ω̇ {ewd:e} (bound 1)");
    }

    #[test]
    fn low_angular_acceleration_terms_versus_the_exact_derivatives_of_rd_r() {
        // Documents, does not assert: exact (R_d r)' and (R_d r)'' by FD against the
        // approximations R_d hat(Ω_d) r and R_d hat(Ω_d)² r, and the dropped R_d hat(Ω̇_d) r.
        let p = paper_params();
        let r = p.offset;
        let h = 1e-3;
        for t in TIMES {
            let rr = |s: f64| at(&p, s, false).rot_d * r;
            let d1 = (rr(t + h) - rr(t - h)) / (2.0 * h);
            let d2 = (rr(t + h) - 2.0 * rr(t) + rr(t - h)) / (h * h);
            let f = at(&p, t, false);
            let a1 = offset_derivative(&f, &r, 1);
            let a2 = offset_derivative(&f, &r, 2);
            let dropped = f.rot_d * f.omega_d_dot.cross(&r);
            eprintln!(
                "t = {t}: |(R r)' − R Ω^ r| = {:.2e} (|(R r)'| {:.2e}); \
                 |(R r)'' − R Ω^² r| = {:.2e}, |(R r)'' − R(Ω^² + Ω̇^) r| = {:.2e} (|R Ω̇^ r| {:.2e})",
                (d1 - a1).norm(),
                d1.norm(),
                (d2 - a2).norm(),
                (d2 - a2 - dropped).norm(),
                dropped.norm()
            );
        }
    }

    #[test]
    fn heading_is_respected() {
        let p = paper_params();
        let b1d = Vector3::new(1.0, 1.0, 0.0).normalize();
        let traj = Lissajous::figure8(Vector3::zeros(), 2.0, 0.2);
        for t in TIMES {
            let f = flat_reference(&p, &traj.derivatives(t), &b1d, false);
            let (b1, b3) = (f.rot_d.column(0).into_owned(), f.rot_d.column(2).into_owned());
            // b1 = −b3 × c/‖c‖, c = b3 × b1d: b1 carries 3 + 5 ops, the check recomputes c (3)
            // and dots (3): 14 ops on unit vectors (‖c‖ ≈ 1, b3 near vertical, b1d level).
            assert!(b1.dot(&b3.cross(&b1d)).abs() < rounding_bound(14.0, 1.0, 2.0), "b1 leaves the (b3, b1d) plane");
            assert!(b1.dot(&b1d) > 0.9);
        }
    }

    /// Every field of two references, the largest difference relative to max(1, |field|).
    fn max_rel_diff(a: &FlatReference, b: &FlatReference) -> f64 {
        let v = |x: &Vector3<f64>, y: &Vector3<f64>| (x - y).amax() / y.amax().max(1.0);
        [
            v(&a.x_q, &b.x_q),
            (a.rot_d - b.rot_d).amax(),
            v(&a.omega_d, &b.omega_d),
            v(&a.omega_d_dot, &b.omega_d_dot),
            (a.thrust_d - b.thrust_d).abs() / b.thrust_d.abs().max(1.0),
        ]
        .into_iter()
        .fold(0.0, f64::max)
    }

    /// Random parameters, trajectories (circles, figure eights, tilted Lissajous curves and raw
    /// derivative stacks) and headings.
    fn random_cases(n: usize, mut check: impl FnMut(&Params, &[Vector3<f64>; 7], &Vector3<f64>, &Vector3<f64>)) {
        use rand::{rngs::StdRng, Rng, SeedableRng};
        let mut rng = StdRng::seed_from_u64(15);
        let base = paper_params();
        for i in 0..n {
            let mut p = base;
            p.quad_mass = rng.random_range(0.2..2.0);
            p.load_mass = rng.random_range(0.02..1.0);
            p.cable_length = rng.random_range(0.3..2.0);
            let mut u = || Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let r = u() * 0.1;
            let c = u();
            let raw: [Vector3<f64>; 7] = core::array::from_fn(|_| u() * 2.0);
            let amp = u().abs() * 2.0;
            let phase = u() * 3.0;
            let yaw = std::f64::consts::PI * rng.random_range(-1.0..1.0);
            let b1d = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
            let t = rng.random_range(0.0..10.0);
            let d = match i % 4 {
                0 => Circle::new(rng.random_range(0.5..4.0), rng.random_range(0.05..0.5)).derivatives(t),
                1 => Lissajous::figure8(c, rng.random_range(0.5..3.0), rng.random_range(0.05..0.4)).derivatives(t),
                2 => Lissajous { center: c, amplitude: amp, frequency: Vector3::new(0.2, 0.3, 0.1) * rng.random_range(0.3..1.5), phase }
                    .derivatives(t),
                _ => raw,
            };
            check(&p, &d, &b1d, &r);
        }
    }

    /// The flat map with Newton from the zero-offset y (no cheap steps first): the other
    /// route of [`solve_y`], forced.
    fn newton_only(p: &Params, d: &[Vector3<f64>; 7], b1d: &Vector3<f64>, r: &Vector3<f64>) -> Option<(FlatReference, FixedPointInfo)> {
        let load = LoadSide::new(p, d);
        let c = offset_free_y(p, d, &load);
        let info0 = FixedPointInfo { passes: 0, change: [0.0; MAX_PASSES], omega_change: [0.0; MAX_PASSES], newton: true, jacobians: 0 };
        let (fr, info) = newton(b1d, r, p.quad_mass, &c, c, info0)?;
        Some((pass(p, d, &load, b1d, r, &fr.rot, &fr.omega), info))
    }

    #[test]
    fn y_solver_and_newton_equal_the_fixed_point() {
        // The paper's circle over a period with r1, then random models, offsets and curves,
        // each solved three ways: the library's (cheap steps on y, Newton if they are slow),
        // Newton alone from the zero-offset y, and the fixed point on jets. All solve the same
        // equation; they differ by the rounding of the last pass (the library's in closed form,
        // `final_pass`, the others' of jets, `pass`: the same steps, FRAME_OPS on the
        // frame, twice that plus the dot for Ω_d and Ω̇_d, on unit sizes) and the fixed point's
        // remainder below FIXED_POINT_TOL; issue 15 asks ≤ 1e-14.
        let tol = (rounding_bound(2.0 * FRAME_OPS + 3.0, 1.0, 2.0) + FIXED_POINT_TOL).min(1e-14);
        let p = paper_params();
        let c = paper_circle();
        let mut worst = (0.0f64, 0usize, 0usize);
        for i in 0..400 {
            let t = i as f64 * (1.0 / 0.3) / 400.0;
            let d = c.derivatives(t);
            let (a, info) = flat_reference_with_offset(&p, &d, &Vector3::x(), &p.offset);
            let (b, fp) = flat_reference_fixed_point(&p, &d, &Vector3::x(), &p.offset);
            let (n, ninfo) = newton_only(&p, &d, &Vector3::x(), &p.offset).expect("Newton settles");
            // The paper's circle contracts by ≤ 0.03 per step (fixed_point_converges_on_the_
            // paper_circle): the cheap steps settle alone, no Jacobian.
            assert!(info.newton && info.jacobians == 0 && info.passes <= MAX_CHEAP, "t = {t}: {info:?}");
            assert!(ninfo.passes <= 3, "t = {t}: Newton alone {ninfo:?}");
            assert!(!fp.newton && fp.passes >= 5, "the fixed point takes several passes: {fp:?}");
            let e = max_rel_diff(&a, &b).max(max_rel_diff(&n, &b));
            assert!(e <= tol, "t = {t}: y-solver or Newton vs fixed point {e:e} (bound {tol:e})");
            worst = (worst.0.max(e), worst.1.max(info.passes), worst.2.max(ninfo.passes));
        }
        eprintln!("paper circle: max difference {:.1e}, at most {} cheap steps, Newton alone {} steps", worst.0, worst.1, worst.2);
        let mut worst = (0.0f64, 0usize, 0usize, 0usize);
        let (mut compared, mut diverged, mut with_newton) = (0, 0, 0);
        random_cases(4000, |p, d, b1d, r| {
            let (a, info) = flat_reference_with_offset(p, d, b1d, r);
            let (b, fp) = flat_reference_fixed_point(p, d, b1d, r);
            if !fp.change[..fp.passes].iter().any(|&c| c < FIXED_POINT_TOL) {
                // Aggressive curves (snap ~1e3 m/s⁴ and a heavy offset) where the fixed point
                // does not converge: no reference to compare with.
                diverged += 1;
                return;
            }
            compared += 1;
            assert!(info.newton && info.jacobians <= 3, "{info:?} for {p:?} {d:?} {r:?}");
            let (n, ninfo) = newton_only(p, d, b1d, r).expect("Newton settles where the fixed point does");
            assert!(ninfo.passes <= 3, "Newton alone {ninfo:?} for {p:?} {d:?} {r:?}");
            let e = max_rel_diff(&a, &b).max(max_rel_diff(&n, &b));
            assert!(e <= tol, "y-solver or Newton vs fixed point {e:e} (bound {tol:e}) for {p:?} {d:?} {r:?}");
            with_newton += usize::from(info.jacobians > 0);
            worst = (worst.0.max(e), worst.1.max(info.passes), worst.2.max(ninfo.passes), worst.3.max(fp.passes));
        });
        eprintln!(
            "random: {compared} compared ({diverged} where the fixed point diverges), max difference {:.1e}, \
             at most {} steps ({with_newton} needing Newton), Newton alone {} steps ({} fixed-point passes)",
            worst.0, worst.1, worst.2, worst.3
        );
        assert!(compared >= 3400, "only {compared} of 4000 random cases converge");
    }

    #[test]
    fn closed_form_final_pass_is_the_pass_of_jets() {
        // `final_pass` (the frame's derivatives written out) against `pass` (the same map
        // carried by jets) at the same frame: the solver's frame and, away from any solution,
        // the zero-offset frame `frame(c)`, on every trajectory kind of the crate (circles at
        // 0.3 and 0.5 Hz, hover, Lissajous, Fourier, minimum snap), the paper's two offsets,
        // random models, offsets, curves and raw derivative stacks, and near-singular headings
        // (b1d 0.1°-1° from b3, ‖u‖ = ‖b3 × b1d‖ down to ~2e-3) and thrusts (ẍ_L within 1 %
        // of −g e3). The two differ by rounding only. The jets' longest chain (to Ω̇_d): ‖F‖, b3,
        // ṅ, ḃ3, n̈, b̈3 (≈ 23 ops), k and u to order 2 (12), b1 and its derivatives (23), b2 to
        // order 2 (11), the Ω̇ dots (7): ≈ 80 ops; `final_pass`'s scalar chain is shorter (‖F‖,
        // b3, ṅ, ḃ3, k, u, ‖u‖, b1, b2, Ω, b2·b̈3, b2·ü, b2·b̈1, Ω̇: ≈ 50), and the identities it
        // uses (bᵢ·bⱼ = δᵢⱼ, ḃᵢ = ω × bᵢ) hold for the computed frame to a few ops on the same
        // scales, so 80 bounds it too; factor 2 for the two sides. Sizes: b's are unit; ḃ ≤ s1 = ‖Ḟ‖/(‖F‖ ‖u‖), b̈ ≤ s2 =
        // ‖F̈‖/(‖F‖ ‖u‖) + 3 s1² (the 1/‖u‖ of b1 = u/‖u‖ enters each order); Ω_d is on the scale
        // s1, Ω̇_d on s2 + s1². The offset terms differ by the rounding of R hat(Ω)ⁿ r against
        // (ω×)ⁿ ρ (≤ 4n + 5 ops on ‖Ω‖ⁿ ‖r‖), through m_Q/‖F‖ into b3: inside the same bound,
        // as F's own rounding is.
        let check = |p: &Params, d: &[Vector3<f64>; 7], b1d: &Vector3<f64>, r: &Vector3<f64>| -> usize {
            let load = LoadSide::new(p, d);
            let c = offset_free_y(p, d, &load);
            let mut frames = vec![frame(&c, b1d, r, None)];
            if let Some((fr, _)) = solve_y::<true>(p, d, &load, b1d, r) {
                frames.push(fr);
            }
            for fr in &frames {
                let (a, b) = (final_pass(p, d, &load, b1d, r, fr), pass(p, d, &load, b1d, r, &fr.rot, &fr.omega));
                let f = thrust_vector(p, d, &load, &fr.w);
                let x_q = ((a.x_q - b.x_q).amax(), final_pass_tol(r.norm()) + final_pass_tol(load.x_s[0].amax()));
                for (i, (err, bound)) in final_pass_errors(&a, &b, &f, b1d).into_iter().chain([x_q]).enumerate() {
                    assert!(err <= bound, "entry {i}: {err:e} > {bound:e} for {p:?} {d:?} {b1d:?} {r:?}");
                }
            }
            frames.len()
        };
        let base = paper_params();
        let offsets = [base.offset, Vector3::new(0.0, 0.0, -0.05)];
        let trajectories = trajectory_kinds();
        let mut solved = 0;
        for traj in &trajectories {
            for r in &offsets {
                for i in 0..100 {
                    let t = i as f64 * 0.061;
                    solved += check(&base, &traj.derivatives(t), &traj.yaw_direction(t), r) - 1;
                }
            }
        }
        random_cases(2000, |p, d, b1d, r| {
            solved += check(p, d, b1d, r) - 1;
        });
        // Near-singular: b1d tilted towards b3 (vertical at hover), and ẍ_L near −g e3.
        let hover = Hover { point: Vector3::zeros() }.derivatives(0.0);
        for deg in [89.0f64, 89.5, 89.9] {
            let th = deg.to_radians();
            for r in &offsets {
                let b1d = Vector3::new(th.cos(), 0.0, th.sin());
                let mut d = paper_circle().derivatives(0.7);
                solved += check(&base, &d, &b1d, r) - 1;
                d[2] = Vector3::new(0.05, 0.0, -0.99 * base.gravity);
                solved += check(&base, &d, &Vector3::x(), r) - 1;
                solved += check(&base, &hover, &b1d, r) - 1;
            }
        }
        assert!(solved >= 2000, "the solver settled in only {solved} cases");
    }

    #[test]
    fn newton_jacobian_matches_finite_differences() {
        // The closed-form ∂(w₂, w₃)/∂y against central differences of w(y) (step h = 1e-5 |y|:
        // truncation ~h² and rounding ~eps/h, both far below the bound).
        random_cases(200, |p, d, b1d, r| {
            let load = LoadSide::new(p, d);
            let ge3 = Vector3::new(0.0, 0.0, p.gravity);
            let y = stack6(
                &((load.x_s[2] + ge3) * p.quad_mass + (d[2] + ge3) * p.load_mass),
                &(load.x_s[3] * p.quad_mass + d[3] * p.load_mass),
            );
            let mut dw = Matrix6::zeros();
            frame(&y, b1d, r, Some(&mut dw));
            let fd = |j: usize, h: f64| {
                let e = Vector6::from_fn(|i, _| if i == j { h } else { 0.0 });
                let (a, b) = (frame(&(y + e), b1d, r, None), frame(&(y - e), b1d, r, None));
                (stack6(&a.w[0], &a.w[1]) - stack6(&b.w[0], &b.w[1])) / (2.0 * h)
            };
            for j in 0..6 {
                // Central differences err by (h²/6) w‴ + O(h⁴) + rounding ~eps |w|/h: halving h
                // divides the error by 4 when the Jacobian is right (h = 1e-3 |y| keeps the
                // rounding below 1e-10 |w|, far under the truncation); a wrong column would
                // leave a constant error instead.
                let h = 1e-3 * y.norm();
                let col = dw.column(j).into_owned();
                let (e1, e2) = ((fd(j, h) - col).norm(), (fd(j, 0.5 * h) - col).norm());
                let floor = 1e-9 * (1.0 + col.norm());
                assert!(e2 <= 0.3 * e1 || e1 <= floor, "column {j}: FD errors {e1:e} (h) and {e2:e} (h/2) for |col| {:e}", col.norm());
            }
        });
    }

    #[test]
    fn cheap_frame_is_the_definitions_frame() {
        // `FrameParts::at` takes a short-latency route (b2 from F × b1d, the powers of ω× by
        // identities); here it is compared with the definitions of `frame`, written out as
        // they read, at the zero-offset y and at y moved by up to 30 % (the iterates the
        // solvers visit lie between).
        use rand::{rngs::StdRng, Rng, SeedableRng};
        let mut rng = StdRng::seed_from_u64(16);
        let mut checked = 0;
        random_cases(400, |p, d, b1d, r| {
            let c = offset_free_y(p, d, &LoadSide::new(p, d));
            for trial in 0..4 {
                let y = if trial == 0 {
                    c
                } else {
                    c + Vector6::from_fn(|i, _| rng.random_range(-0.3..0.3) * c.fixed_rows::<3>(i / 3 * 3).norm())
                };
                let (f0, f1) = (Vector3::new(y[0], y[1], y[2]), Vector3::new(y[3], y[4], y[5]));
                let n = f0.norm();
                let b3 = f0 / n;
                let b3_dot = (f1 - b3 * b3.dot(&f1)) / n;
                let k = b3.dot(b1d);
                let u = b1d - b3 * k;
                let m = u.norm();
                let b1 = u / m;
                let b2 = b3.cross(&b1);
                let yaw = -k * b2.dot(&b3_dot) / m;
                let omega = b3.cross(&b3_dot) + b3 * yaw;
                let rho = Matrix3::from_columns(&[b1, b2, b3]) * r;
                let w2 = omega.cross(&omega.cross(&rho));
                let w = [w2, omega.cross(&w2), omega.cross(&omega.cross(&w2))];
                let parts = FrameParts::at(&y, b1d, r);
                let fr = parts.frame();
                // Both sides build unit vectors in ≤ FRAME_OPS + 10 operations; the cancellation
                // in u (or in F × b1d) scales their error by 1/m = 1/‖b3 × b1d‖. ω's error is
                // that, relative to |ḃ3| + |yaw| (its two terms); each power of ω× adds a
                // cross (6 ops, two sides) and carries the relative error once more.
                let rel = rounding_bound(FRAME_OPS + 10.0, 1.0, 2.0) / m;
                let big_w = b3_dot.norm() + yaw.abs();
                let tol_rot = rel;
                let tol_omega = rel * big_w;
                assert!(
                    (fr.rot - Matrix3::from_columns(&[b1, b2, b3])).amax() <= tol_rot,
                    "R_d: {:e}",
                    (fr.rot - Matrix3::from_columns(&[b1, b2, b3])).amax()
                );
                assert!((parts.omega - omega).amax() <= tol_omega, "ω: {:e} (bound {tol_omega:e})", (parts.omega - omega).amax());
                assert!((parts.b3_dot - b3_dot).amax() <= rel * b3_dot.norm().max(f64::MIN_POSITIVE));
                assert!((parts.m - m).abs() <= rel * m && (parts.yaw - yaw).abs() <= rel * big_w);
                for (j, (a, b)) in fr.w.iter().zip(&w).enumerate() {
                    let order = (j + 2) as f64;
                    let tol = order * (rel + rounding_bound(6.0 * order, 1.0, 2.0)) * big_w.powi(j as i32 + 2) * r.norm();
                    assert!((a - b).amax() <= tol, "w{}: {:e} (bound {tol:e})", j + 2, (a - b).amax());
                }
                checked += 1;
            }
        });
        assert_eq!(checked, 1600);
    }

    #[test]
    fn newton_frame_is_the_jets_frame() {
        // At the solution, the closed-form (R_d, Ω_d) of `frame` and the jets' (of `pass`)
        // are the same functions of y: the final pass moves them by rounding only.
        // (At a y converged by 60 cheap steps: `solve_y` may stop one step short of it, the
        // final pass being that step.)
        random_cases(500, |p, d, b1d, r| {
            let load = LoadSide::new(p, d);
            let c = offset_free_y(p, d, &load);
            let g = |y: &Vector6<f64>| {
                let f = FrameParts::at(y, b1d, r);
                c - stack6(&f.v2, &f.v3) * p.quad_mass
            };
            let y = (0..60).fold(c, |y, _| g(&y));
            let settled = (g(&y) - y).norm() <= 4.0 * f64::EPSILON * y.norm();
            if !settled {
                return; // the fixed point does not converge here (a NaN step included)
            }
            let Frame { rot, omega, .. } = frame(&y, b1d, r, None);
            let out = pass(p, d, &load, b1d, r, &rot, &omega);
            let tol = rounding_bound(2.0 * FRAME_OPS + 3.0, 1.0 + omega.norm(), 4.0);
            assert!(
                (out.rot_d - rot).amax() <= tol && (out.omega_d - omega).amax() <= tol,
                "{:e} {:e}",
                (out.rot_d - rot).amax(),
                (out.omega_d - omega).amax()
            );
        });
    }

    #[test]
    fn newton_solution_is_a_fixed_point() {
        // Where the fixed-point iteration is slow (0.5 Hz: ~0.3 per pass, not converged in
        // MAX_PASSES), Newton's solution is still a fixed point of the pass: one more pass
        // moves R_d and Ω_d by rounding only (the bound of newton_frame_is_the_jets_frame).
        let p = paper_params();
        let c = Circle::new(3.0, 0.5);
        for i in 0..200 {
            let t = i as f64 * 0.01;
            let d = c.derivatives(t);
            let (f, info) = flat_reference_with_offset(&p, &d, &Vector3::x(), &p.offset);
            assert!(info.newton && info.jacobians <= 3, "t = {t}: {info:?}");
            let again = pass(&p, &d, &LoadSide::new(&p, &d), &Vector3::x(), &p.offset, &f.rot_d, &f.omega_d);
            let tol = rounding_bound(2.0 * FRAME_OPS + 3.0, 1.0 + f.omega_d.norm(), 4.0);
            let (dr, dw) = ((again.rot_d - f.rot_d).amax(), (again.omega_d - f.omega_d).amax());
            assert!(dr <= tol && dw <= tol, "t = {t}: one more pass moves R_d by {dr:e}, Ω_d by {dw:e} (bound {tol:e})");
        }
    }

    #[test]
    fn a_reference_too_fast_for_the_offset_is_refused_never_returned_wrong() {
        // 3 m circles from 0.6 Hz up with the paper's r1 (trial finding M3): at some phases
        // neither the y-solver nor the fixed-point iteration converges, and the fixed point's
        // last iterate is no solution (one more pass moved R_d by O(1)). Every time of a period
        // of each: a reference that is returned (finite) is a fixed point of the pass (one more
        // pass moves R_d and Ω_d by rounding only, the bound of newton_solution_is_a_fixed_point,
        // widened by the fallback's accepted remainder FALLBACK_TOL), the recorded and the
        // controllers' maps agree on which times are refused, and the refused ones are those
        // whose raw fixed point did not converge. Both kinds occur on these circles.
        let p = paper_params();
        let (mut refused, mut returned) = (0, 0);
        for f in [0.6, 0.8, 1.2] {
            let c = Circle::new(3.0, f);
            for i in 0..100 {
                let t = i as f64 * 0.01 / f;
                let d = c.derivatives(t);
                let b1d = Vector3::x();
                let (fr, info) = flat_reference_with_offset(&p, &d, &b1d, &p.offset);
                let fast = flat_reference_unrecorded(&p, &d, &b1d, &p.offset);
                assert_eq!(fr.is_finite(), fast.is_finite(), "f = {f}, t = {t}");
                if !fr.is_finite() {
                    refused += 1;
                    let (raw, raw_info) = flat_reference_fixed_point(&p, &d, &b1d, &p.offset);
                    assert!(!info.newton || raw_info.passes == MAX_PASSES, "f = {f}, t = {t}: {info:?}");
                    assert!(raw.is_finite() && raw_info.change[raw_info.passes - 1] >= FALLBACK_TOL, "f = {f}, t = {t}: {raw_info:?}");
                    continue;
                }
                returned += 1;
                let again = pass(&p, &d, &LoadSide::new(&p, &d), &b1d, &p.offset, &fr.rot_d, &fr.omega_d);
                let tol = rounding_bound(2.0 * FRAME_OPS + 3.0, 1.0 + fr.omega_d.norm(), 4.0) + 10.0 * FALLBACK_TOL;
                let (dr, dw) = ((again.rot_d - fr.rot_d).amax(), (again.omega_d - fr.omega_d).amax());
                assert!(
                    dr <= tol && dw <= tol * (1.0 + fr.omega_d.norm()),
                    "f = {f}, t = {t}: one more pass moves R_d by {dr:e}, Ω_d by {dw:e}"
                );
            }
        }
        assert!(refused > 0 && returned > 0, "refused {refused}, returned {returned}");
    }

    #[test]
    fn one_sin_cos_moves_the_map_by_rounding_only() {
        // Issue 15: the circle's derivatives come from one sine and cosine of wt (the cycle
        // s, c, −s, −c times wᵏ) instead of a sine of wt + φ + kπ/2 per order (14 libm calls,
        // wᵏ by powi), the formula before. Per order, on its scale A wᵏ: wᵏ (≤ 5 products each
        // side), the libm value (1 ulp each), × wᵏ, × A, + centre (3 each): 18 ops; and the
        // arguments, wt (1 op) vs wt + φ + kπ/2 (3 ops) on |wt| + 3π, through a sine of
        // slope ≤ 1. Through the map: each side rounds on its own path (the y-solver test's bound,
        // 2 FRAME_OPS + 3 ops on unit sizes, both sides), plus the inputs' relative change (the
        // arguments' rounding; b3 = F/‖F‖ and the jets after it move by the relative change of
        // F, a Lipschitz constant ~1). Over the first 10 s (wt ≤ 32); the old formula's own
        // argument rounding grows with t, the new one's is a third of it.
        let old = |c: &Circle, t: f64| -> [Vector3<f64>; 7] {
            let w = std::f64::consts::TAU * c.frequency;
            let sin_d = |phase: f64| -> [f64; 7] {
                core::array::from_fn(|k| w.powi(k as i32) * (w * t + phase + k as f64 * std::f64::consts::FRAC_PI_2).sin())
            };
            let (x, y) = (sin_d(-std::f64::consts::FRAC_PI_2), sin_d(0.0));
            let mut d: [Vector3<f64>; 7] = core::array::from_fn(|k| Vector3::new(x[k], y[k], 0.0) * c.radius);
            d[0] += c.center;
            d
        };
        let p = paper_params();
        let mut worst = 0.0f64;
        for c in [paper_circle(), Circle::new(3.0, 0.5), Circle::eq41(1.0, 0.2, 1.5)] {
            let w = std::f64::consts::TAU * c.frequency;
            for i in 0..200 {
                let t = i as f64 * 0.05;
                let (new, was) = (c.derivatives(t), old(&c, t));
                for (k, (a, b)) in new.iter().zip(&was).enumerate() {
                    let scale = c.radius * w.powi(k as i32);
                    let tol = rounding_bound(18.0, scale, 2.0) + rounding_bound(4.0, scale * (w * t + 3.0 * std::f64::consts::PI), 2.0);
                    assert!((a - b).amax() <= tol, "t = {t}, order {k}: {:e} (bound {tol:e})", (a - b).amax());
                }
                for zero_offset in [false, true] {
                    let (a, b) =
                        (flat_reference(&p, &new, &Vector3::x(), zero_offset), flat_reference(&p, &was, &Vector3::x(), zero_offset));
                    let e = max_rel_diff(&a, &b);
                    worst = worst.max(e);
                    let tol =
                        rounding_bound(2.0 * FRAME_OPS + 3.0, 1.0, 2.0) + rounding_bound(4.0, w * t + 3.0 * std::f64::consts::PI, 2.0);
                    assert!(e <= tol, "t = {t}: the map moves by {e:e} (bound {tol:e})");
                }
            }
        }
        eprintln!("one sin_cos vs a sine per order: the flat map moves by at most {worst:.1e}");
    }

    #[test]
    fn the_unrecorded_map_is_the_recorded_one() {
        // The record only reads the iterates: the same reference, bit for bit (Debug prints
        // the shortest round trip of each f64, sign of zero and NaN included), on the paper's
        // circle (cheap steps), at 0.5 Hz (Newton) and on random cases (the fixed-point
        // fallback too), with the offset and with r = 0. On a CPU with AVX2 this is also the
        // AVX2 build of the unrecorded map against the portable recorded one.
        let bits = |a: &FlatReference, b: &FlatReference| format!("{a:?}") == format!("{b:?}");
        let p = paper_params();
        for c in [paper_circle(), Circle::new(3.0, 0.5)] {
            for i in 0..200 {
                let d = c.derivatives(i as f64 * 0.017);
                let (a, b) = (
                    flat_reference_unrecorded(&p, &d, &Vector3::x(), &p.offset),
                    flat_reference_with_offset(&p, &d, &Vector3::x(), &p.offset).0,
                );
                assert!(bits(&a, &b), "{a:?} vs {b:?}");
            }
        }
        random_cases(1000, |p, d, b1d, r| {
            let (a, b) = (flat_reference_unrecorded(p, d, b1d, r), flat_reference_with_offset(p, d, b1d, r).0);
            assert!(bits(&a, &b), "{a:?} vs {b:?}");
            let zero = Vector3::zeros();
            let (a, b) = (flat_reference_unrecorded(p, d, b1d, &zero), flat_reference_with_offset(p, d, b1d, &zero).0);
            assert!(bits(&a, &b), "r = 0: {a:?} vs {b:?}");
        });
        // The AVX2 build's own cheap steps and load side (`ymm`) at the edges: a hover (Ω = 0,
        // signed zeros), −0 entries, a heading nearly along b3, huge and tiny scales, and
        // non-finite derivatives (NaN, ±inf: the NaN paths must agree too).
        let mut edge: Vec<([Vector3<f64>; 7], Vector3<f64>)> = Vec::new();
        edge.push((Hover { point: Vector3::new(1.0, -2.0, 0.5) }.derivatives(0.0), Vector3::x()));
        let mut d = paper_circle().derivatives(0.7);
        d[1] = Vector3::new(-0.0, 0.0, -0.0);
        edge.push((d, Vector3::new(0.0, -1.0, 0.0)));
        let th = 89.99f64.to_radians();
        edge.push((paper_circle().derivatives(1.1), Vector3::new(th.cos(), 0.0, th.sin())));
        for s in [1e-150, 1e150] {
            edge.push((paper_circle().derivatives(2.3).map(|v| v * s), Vector3::x()));
        }
        for (k, x) in [(2, f64::NAN), (3, f64::INFINITY), (4, f64::NEG_INFINITY), (6, f64::NAN), (0, f64::NAN)] {
            let mut d = paper_circle().derivatives(0.4);
            d[k][1] = x;
            edge.push((d, Vector3::x()));
        }
        for (d, b1d) in &edge {
            for r in [p.offset, Vector3::zeros()] {
                let (a, b) = (flat_reference_unrecorded(&p, d, b1d, &r), flat_reference_with_offset(&p, d, b1d, &r).0);
                assert!(bits(&a, &b), "edge case {d:?} {b1d:?} r = {r:?}: {a:?} vs {b:?}");
            }
        }
        // A trajectory's map (`flat_reference_of`, what the controllers call) is the map of its
        // derivatives and heading.
        for traj in trajectory_kinds() {
            for i in 0..50 {
                let t = i as f64 * 0.13;
                for r in [p.offset, Vector3::zeros()] {
                    let a = flat_reference_of(&p, &*traj, t, &r);
                    let b = flat_reference_unrecorded(&p, &traj.derivatives(t), &traj.yaw_direction(t), &r);
                    assert!(bits(&a, &b), "t = {t}: {a:?} vs {b:?}");
                }
            }
        }
    }

    #[test]
    fn is_finite_refuses_any_one_non_finite_entry() {
        // Against the plain per-entry test, with each entry in turn set to ±inf and NaN, and
        // with extreme finite values (largest, smallest subnormal, −0: x·0 stays ±0, the sum
        // cannot overflow) everywhere.
        let base = at(&paper_params(), 0.9, false);
        let entries = |f: &FlatReference| {
            let mut v: Vec<f64> = [f.x_l, f.v_l, f.a_l, f.q_d, f.q_d_dot, f.q_d_ddot, f.x_q, f.omega_d, f.omega_d_dot]
                .iter()
                .flat_map(|x| x.iter().copied())
                .collect();
            v.extend(f.rot_d.iter().copied());
            v.push(f.thrust_d);
            v
        };
        let n = entries(&base).len();
        assert_eq!(n, 37);
        let set = |f: &mut FlatReference, i: usize, x: f64| {
            let vectors = [
                &mut f.x_l,
                &mut f.v_l,
                &mut f.a_l,
                &mut f.q_d,
                &mut f.q_d_dot,
                &mut f.q_d_ddot,
                &mut f.x_q,
                &mut f.omega_d,
                &mut f.omega_d_dot,
            ];
            match i {
                0..27 => vectors.into_iter().nth(i / 3).unwrap()[i % 3] = x,
                27..36 => f.rot_d[i - 27] = x,
                _ => f.thrust_d = x,
            }
        };
        assert!(base.is_finite() && !FlatReference::nan().is_finite());
        for i in 0..n {
            for x in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN, f64::MAX, -f64::MAX, 5e-324, -0.0] {
                let mut f = base;
                set(&mut f, i, x);
                assert_eq!(entries(&f)[i].to_bits(), x.to_bits(), "entry {i}");
                assert_eq!(f.is_finite(), entries(&f).iter().all(|v| v.is_finite()), "entry {i} = {x}");
            }
        }
        let mut big = base;
        (0..n).for_each(|i| set(&mut big, i, f64::MAX));
        assert!(big.is_finite());
    }

    #[test]
    fn newton_result_does_not_depend_on_call_history() {
        // Same inputs, same bits, whatever was solved before.
        let p = paper_params();
        let d = paper_circle().derivatives(1.234);
        let first = flat_reference_with_offset(&p, &d, &Vector3::x(), &p.offset);
        random_cases(50, |p, d, b1d, r| {
            flat_reference_with_offset(p, d, b1d, r);
        });
        assert_eq!(first, flat_reference_with_offset(&p, &d, &Vector3::x(), &p.offset));
    }

    mod cheap_steps_tests {
        //! `solve_y`'s cheap steps against the plain iteration `y ← c − m_Q (w₂, w₃)(y)` written
        //! out here from `FrameParts::at`: the same iterates, the same record, the same result.
        use super::*;

        #[test]
        fn the_cheap_steps_are_the_plain_iteration_with_its_record() {
            let mut checked = 0;
            let mut check = |p: &Params, d: &[Vector3<f64>; 7], b1d: &Vector3<f64>, r: &Vector3<f64>| {
                let (out, info) = flat_reference_with_offset(p, d, b1d, r);
                if info.jacobians > 0 || info.passes == 0 || !out.is_finite() {
                    return; // Newton took over (or the fallback): not the cheap steps alone
                }
                let load = LoadSide::new(p, d);
                let c = offset_free_y(p, d, &load);
                // The iterates y_0 = c, y_k = G(y_{k−1}), k ≤ passes, and their frames.
                let mut frames = vec![FrameParts::at(&c, b1d, r)];
                for _ in 0..info.passes {
                    let f = frames.last().unwrap();
                    let y = c - stack6(&f.v2, &f.v3) * p.quad_mass;
                    frames.push(FrameParts::at(&y, b1d, r));
                }
                for k in 1..=info.passes.min(MAX_PASSES) {
                    let (a, b) = (frames[k].frame(), frames[k - 1].frame());
                    // Bit for bit: the same operations on the same numbers.
                    assert_eq!(info.change[k - 1].to_bits(), (a.rot - b.rot).norm().to_bits(), "change {k}");
                    assert_eq!(info.omega_change[k - 1].to_bits(), (a.omega - b.omega).norm().to_bits(), "omega change {k}");
                }
                let last = frames[info.passes].frame();
                assert_eq!(out, final_pass(p, d, &load, b1d, r, &last));
                checked += 1;
            };
            let p = paper_params();
            let circle = paper_circle();
            for i in 0..200 {
                let t = 0.05 * i as f64;
                check(&p, &circle.derivatives(t), &circle.yaw_direction(t), &p.offset);
            }
            random_cases(300, &mut check);
            // Most cases settle by the cheap steps alone (the paper's circle always does).
            assert!(checked >= 300, "{checked} cases checked");
        }
    }

    mod rest_tests {
        //! The map outside its cheap steps: the load side in closed form.
        use super::*;

        #[test]
        fn load_side_closed_form_is_the_jets_normalisation() {
            // `unit_to_order_4` against `Jet3::normalize` on a = ẍ_L + g e3 and its derivatives
            // (every trajectory kind, random curves and raw derivative stacks, ẍ_L near −g e3).
            // Sizes: with n = ‖a‖ and ρ = maxₖ (‖a⁽ᵏ⁾‖/n)^(1/k), k = 1..4, the recursions give
            // |n⁽ᵏ⁾|/n ≤ Aₖ ρᵏ and ‖b⁽ᵏ⁾‖ ≤ Bₖ ρᵏ with A = (1, 3, 13, 87) and
            // B = (1, 2, 8, 56, 560) (A_k = Σ C(k−1,j) B_j, B_k = 1 + Σ C(k,j) A_j B_{k−j}), and
            // every term of order k is within that scale. Each side's longest chain to b⁽⁴⁾ is
            // ≈ 60 ops (the norm 6, then per order its dot products and scaled subtractions;
            // the jets' Cauchy sums, sqrt, reciprocal, scale and two Taylor conversions are
            // about as many); factor 2 for the two sides.
            const B: [f64; 5] = [1.0, 2.0, 8.0, 56.0, 560.0];
            let mut checked = 0;
            let mut check = |p: &Params, d: &[Vector3<f64>; 7]| {
                let ge3 = Vector3::new(0.0, 0.0, p.gravity);
                let v = [d[2] + ge3, d[3], d[4], d[5], d[6]];
                let closed = unit_to_order_4(&v);
                let jets = Jet3::<5>::from_derivatives(&v).normalize().derivatives();
                let n = v[0].norm();
                let rho = (1..5).map(|k| (v[k].norm() / n).powf(1.0 / k as f64)).fold(0.0, f64::max);
                for k in 0..5 {
                    let err = (closed[k] - jets[k]).amax();
                    let bound = rounding_bound(60.0, B[k] * rho.powi(k as i32), 2.0);
                    assert!(err <= bound, "order {k}: {err:e} > {bound:e} for {d:?}");
                }
                checked += 1;
            };
            let base = paper_params();
            let trajectories = trajectory_kinds();
            for traj in &trajectories {
                for i in 0..200 {
                    check(&base, &traj.derivatives(i as f64 * 0.061));
                }
            }
            random_cases(2000, |p, d, _, _| check(p, d));
            // ẍ_L within 1 %, 0.1 % of −g e3: n small, ρ large.
            for s in [0.99, 0.999] {
                let mut d = paper_circle().derivatives(0.7);
                d[2] = Vector3::new(0.05 * (1.0 - s), 0.0, -s * base.gravity);
                check(&base, &d);
            }
            assert_eq!(checked, 6 * 200 + 2000 + 2);
        }

        #[test]
        fn zero_offset_closed_form_is_the_pass_of_jets() {
            // The r = 0 map (`zero_offset_pass`: `final_pass` with no offset terms) against the
            // pass of jets (`fixed_point`'s, which is the whole map at r = 0), on every
            // trajectory kind, random models, curves, raw derivative stacks and headings, and
            // near-singular headings and thrusts: rounding only, with the bound (and its
            // derivation) of `closed_form_final_pass_is_the_pass_of_jets`.
            let zero = Vector3::zeros();
            let mut checked = 0;
            let mut check = |p: &Params, d: &[Vector3<f64>; 7], b1d: &Vector3<f64>| {
                let (a, info) = flat_reference_with_offset(p, d, b1d, &zero);
                let (b, _) = flat_reference_fixed_point(p, d, b1d, &zero);
                assert_eq!(info.passes, 0);
                let load = LoadSide::new(p, d);
                let f = thrust_vector(p, d, &load, &[Vector3::zeros(); 3]);
                for (i, (err, bound)) in final_pass_errors(&a, &b, &f, b1d).into_iter().enumerate() {
                    assert!(err <= bound, "entry {i}: {err:e} > {bound:e} for {p:?} {d:?} {b1d:?}");
                }
                assert_eq!((a.x_q, a.q_d, a.q_d_dot, a.q_d_ddot), (b.x_q, b.q_d, b.q_d_dot, b.q_d_ddot));
                checked += 1;
            };
            let base = paper_params();
            let trajectories = trajectory_kinds();
            for traj in &trajectories {
                for i in 0..100 {
                    let t = i as f64 * 0.061;
                    check(&base, &traj.derivatives(t), &traj.yaw_direction(t));
                }
            }
            random_cases(2000, |p, d, b1d, _| check(p, d, b1d));
            let hover = Hover { point: Vector3::zeros() }.derivatives(0.0);
            for deg in [89.0f64, 89.5, 89.9] {
                let th = deg.to_radians();
                let b1d = Vector3::new(th.cos(), 0.0, th.sin());
                let mut d = paper_circle().derivatives(0.7);
                check(&base, &d, &b1d);
                d[2] = Vector3::new(0.05, 0.0, -0.99 * base.gravity);
                check(&base, &d, &Vector3::x());
                check(&base, &hover, &b1d);
            }
            assert_eq!(checked, trajectories.len() * 100 + 2000 + 9);
        }
    }
}

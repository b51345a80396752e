//! Flat feed-forward: from the load trajectory x_L^d(t) to the nominal load attitude,
//! quadrotor position, attitude, angular velocity and thrust (Remark 3, Lemma 1,
//! eq. 15-18; control.md §1).
//!
//! With the offset r the map is implicit (eq. 15: x_Q depends on R_d, which depends on
//! ẍ_Q). The paper's low-angular-acceleration form (Lemma 1, eq. 17 with its index fixed
//! to `dⁿR/dtⁿ ≈ R hat(Ω)ⁿ`) turns eq. 18 into
//! `x_Q⁽ⁿ⁾ = x_L⁽ⁿ⁾ − L q_d⁽ⁿ⁾ − R_d hat(Ω_d)ⁿ r`, n ≤ 4, which is solved at each t by a
//! fixed-point iteration on (R_d, Ω_d) starting from `R_d r = 0` (the zero-offset map).
//! All derivatives are exact for this model, computed with jets ([`crate::jet`]); nothing
//! here uses finite differences.
//!
//! Frames: x, v, a, q and their derivatives in the world frame; `rot_d` maps body to
//! world; `omega_d`, `omega_d_dot` in the body frame. Units SI.
use crate::jet::Jet3;
use crate::math::hat;
use crate::params::Params;
use crate::trajectory::Trajectory;
use nalgebra::{Matrix3, Vector3};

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

    /// Whether every entry is finite.
    pub fn is_finite(&self) -> bool {
        [self.x_l, self.v_l, self.a_l, self.q_d, self.q_d_dot, self.q_d_ddot, self.x_q, self.omega_d, self.omega_d_dot]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
            && self.rot_d.iter().all(|x| x.is_finite())
            && self.thrust_d.is_finite()
    }
}

/// How the fixed point on R_d converged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedPointInfo {
    /// Passes run after the zero-offset start (0 when r = 0: the map is explicit).
    pub passes: usize,
    /// `change[k] = ‖R_d⁽ᵏ⁺¹⁾ − R_d⁽ᵏ⁾‖_F`, R_d⁽⁰⁾ the zero-offset map; `passes` entries used.
    pub change: [f64; MAX_PASSES],
    /// The same for Ω_d: `‖Ω_d⁽ᵏ⁺¹⁾ − Ω_d⁽ᵏ⁾‖`, rad/s.
    pub omega_change: [f64; MAX_PASSES],
}

/// What does not depend on R_d: the load trajectory and the cable direction with their
/// derivatives, and x_S⁽ⁿ⁾ = x_L⁽ⁿ⁾ − L q_d⁽ⁿ⁾ (n = 0..4).
struct LoadSide {
    q: [Vector3<f64>; 5],
    x_s: [Vector3<f64>; 5],
}

impl LoadSide {
    fn new(p: &Params, derivs: &[Vector3<f64>; 7]) -> Self {
        let ge3 = Vector3::new(0.0, 0.0, p.gravity);
        // ẍ_L + g e3 and its derivatives up to order 4 (needs x_L⁽⁶⁾).
        let a = Jet3::<5>::from_derivatives(&core::array::from_fn(|k| derivs[k + 2] + if k == 0 { ge3 } else { Vector3::zeros() }));
        let q = (-a.normalize()).derivatives();
        let x_s = core::array::from_fn(|n| derivs[n] - q[n] * p.cable_length);
        LoadSide { q, x_s }
    }
}

/// One evaluation of the map (R_d, Ω_d) ↦ (R_d, Ω_d, Ω̇_d, f_d) of control.md §1, with the
/// offset terms `(R_d r)⁽ⁿ⁾ ≈ rot hat(omega)ⁿ r` (eq. 17-18, fixed) from the previous pass.
fn pass(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    load: &LoadSide,
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
    rot: &Matrix3<f64>,
    omega: &Vector3<f64>,
) -> FlatReference {
    let (m_q, m_l) = (p.quad_mass, p.load_mass);
    let ge3 = Vector3::new(0.0, 0.0, p.gravity);
    // w[n] = R hat(Ω)ⁿ r, n = 0..4.
    let mut w = [*r; 5];
    for n in 1..5 {
        w[n] = omega.cross(&w[n - 1]);
    }
    let w = w.map(|v| rot * v);
    // x_Q⁽ⁿ⁾ (eq. 18, fixed), then F = m_Q(ẍ_Q + g e3) + m_L(ẍ_L + g e3) to order 2.
    let x_q: [Vector3<f64>; 5] = core::array::from_fn(|n| load.x_s[n] - w[n]);
    let f = Jet3::<3>::from_derivatives(&[
        (x_q[2] + ge3) * m_q + (derivs[2] + ge3) * m_l,
        x_q[3] * m_q + derivs[3] * m_l,
        x_q[4] * m_q + derivs[4] * m_l,
    ]);
    let b3 = f.normalize();
    let c = b3.cross(&Jet3::constant(b1d));
    let b1 = -b3.cross(&c).scale(&c.norm().recip());
    let b2 = b3.cross(&b1);
    let [b1, b2, b3] = [b1, b2, b3].map(|b| b.derivatives());
    let omega_d = Vector3::new(b3[0].dot(&b2[1]), b1[0].dot(&b3[1]), b2[0].dot(&b1[1]));
    let omega_d_dot =
        Vector3::new(b3[1].dot(&b2[1]) + b3[0].dot(&b2[2]), b1[1].dot(&b3[1]) + b1[0].dot(&b3[2]), b2[1].dot(&b1[1]) + b2[0].dot(&b1[2]));
    let rot_d = Matrix3::from_columns(&[b1[0], b2[0], b3[0]]);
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
        thrust_d: f.value().dot(&b3[0]),
    }
}

/// The flat map of control.md §1 (Lemma 1, eq. 15-18 with eq. 17 fixed), with the
/// fixed-point record.
///
/// `derivs` = `[x_L^d, ẋ_L^d, …, x_L^d⁽⁶⁾]` (world, m/sᵏ, as from
/// [`Trajectory::derivatives`]); `b1d` the heading (world, unit, treated as constant in t);
/// `r` the offset used by the map (body, m; zero gives the zero-offset map).
///
/// Steps: `q_d = −(ẍ_L + g e3)/‖·‖` to order 4; `x_Q⁽ⁿ⁾ = x_L⁽ⁿ⁾ − L q_d⁽ⁿ⁾ − R_d hat(Ω_d)ⁿ r`;
/// `F = m_Q(ẍ_Q + g e3) + m_L(ẍ_L + g e3)` to order 2; `b3 = F/‖F‖`,
/// `b1 = −b3 × (b3 × b1d)/‖b3 × b1d‖`, `b2 = b3 × b1`; R_d, Ω_d from the jets; repeated
/// from `R_d r = 0` until R_d changes by less than [`FIXED_POINT_TOL`] or
/// [`MAX_PASSES`] passes. Needs `ẍ_L + g e3 ≠ 0`, `F ≠ 0` and b3 not parallel to b1d.
/// Allocation-free.
pub fn flat_reference_with_offset(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
) -> (FlatReference, FixedPointInfo) {
    let load = LoadSide::new(p, derivs);
    let zero = Vector3::zeros();
    // R_d r = 0 to start: the offset terms vanish whatever R, Ω are.
    let mut out = pass(p, derivs, &load, b1d, &zero, &Matrix3::identity(), &zero);
    let mut info = FixedPointInfo { passes: 0, change: [0.0; MAX_PASSES], omega_change: [0.0; MAX_PASSES] };
    if *r == zero {
        return (out, info);
    }
    for k in 0..MAX_PASSES {
        let next = pass(p, derivs, &load, b1d, r, &out.rot_d, &out.omega_d);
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

/// The flat reference of control.md §1 at one time: `zero_offset = false` uses the
/// offset `p.offset` (controller C_O), `true` the zero-offset map with r = 0 inside
/// (controller C_Z). See [`flat_reference_with_offset`] for the inputs and the steps.
pub fn flat_reference(p: &Params, derivs: &[Vector3<f64>; 7], b1d: &Vector3<f64>, zero_offset: bool) -> FlatReference {
    let r = if zero_offset { Vector3::zeros() } else { p.offset };
    flat_reference_with_offset(p, derivs, b1d, &r).0
}

/// [`flat_reference`] of a trajectory at time `t` (s), with its heading `yaw_direction(t)`.
pub fn flat_reference_at(p: &Params, traj: &dyn Trajectory, t: f64, zero_offset: bool) -> FlatReference {
    flat_reference(p, &traj.derivatives(t), &traj.yaw_direction(t), zero_offset)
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
        }
    }

    /// The circle of eq. 41, A = 3 m, f = 0.3 Hz.
    fn paper_circle() -> Circle {
        Circle::new(3.0, 0.3)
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
        // Contracts by ≤ 0.03 per pass; 7-10 passes reach ‖ΔR_d‖ ≤ 1e-15 over a period.
        let p = paper_params();
        let c = paper_circle();
        let fmt = |v: &[f64]| v.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(" ");
        for i in 0..200 {
            let t = i as f64 * (1.0 / 0.3) / 200.0;
            let d = c.derivatives(t);
            let (f, info) = flat_reference_with_offset(&p, &d, &Vector3::x(), &p.offset);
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
}

//! Hat/vee maps and helpers on SO(3) and S².
//!
//! `hat(a) b = a × b`; [`vee`] is its inverse on skew matrices.

use nalgebra::{Matrix3, RealField, SimdBool, SimdRealField, Vector3};

/// The scalars the generic dynamics and control run on: `f64` (every simulation) and the
/// dual numbers of [`crate::linear`] (exact Jacobians by forward-mode differentiation of the
/// same code). Comparisons (the projection's iteration, the controller's checks) read the
/// real part.
pub trait Real: RealField + Copy {}
impl<T: RealField + Copy> Real for T {}

/// The scalar `x` (an `f64` constant: a parameter, a gain, a literal) in the scalar type `T`
/// (exact: `f64 -> f64` is the identity, a dual number gets a zero derivative).
#[inline(always)]
pub fn c<T: SimdRealField>(x: f64) -> T {
    T::from_subset(&x)
}

/// The real part of `x` (itself for `f64`), for checks and error messages.
#[inline(always)]
pub fn re<T: SimdRealField>(x: T) -> f64 {
    x.to_subset_unchecked()
}

/// `v` (f64 entries) in the scalar type `T`.
#[inline]
pub fn lift3<T: SimdRealField + Copy>(v: &Vector3<f64>) -> Vector3<T> {
    v.map(c)
}

/// `m` (f64 entries) in the scalar type `T`.
#[inline]
pub fn lift33<T: SimdRealField + Copy>(m: &Matrix3<f64>) -> Matrix3<T> {
    m.map(c)
}

/// The skew matrix of `a`: `hat(a) b = a × b`.
#[inline]
pub fn hat<T: SimdRealField + Copy>(a: &Vector3<T>) -> Matrix3<T> {
    let z = T::zero();
    Matrix3::new(z, -a.z, a.y, a.z, z, -a.x, -a.y, a.x, z)
}

/// The inverse of [`hat`], reading the skew part `(m - mᵀ)/2` of `m`.
#[inline]
pub fn vee<T: SimdRealField + Copy>(m: &Matrix3<T>) -> Vector3<T> {
    let h: T = c(0.5);
    Vector3::new(h * (m[(2, 1)] - m[(1, 2)]), h * (m[(0, 2)] - m[(2, 0)]), h * (m[(1, 0)] - m[(0, 1)]))
}

/// World up, `e3`.
#[inline]
pub fn e3<T: SimdRealField + Copy>() -> Vector3<T> {
    Vector3::z()
}

/// Whether every entry of `v` is finite, without a branch per entry: `x * 0` is ±0 for a
/// finite x and NaN for ±inf or NaN, so four independent sums of them (kept in vector lanes)
/// are all 0 exactly when every entry is finite.
#[inline]
pub fn all_finite(v: &[f64]) -> bool {
    let mut z = [0.0f64; 4];
    let four = v.chunks_exact(4);
    let rest = four.remainder().iter().fold(0.0, |acc, x| acc + x * 0.0);
    for c in four {
        // (An index loop: a build without LTO calls `Zip::new` out of line per chunk.)
        for k in 0..4 {
            z[k] += c[k] * 0.0;
        }
    }
    (z[0] + z[1]) + (z[2] + z[3]) + rest == 0.0
}

/// Rotation by `angle` (rad) about world x.
pub fn rot_x(angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation by `angle` (rad) about world z (a yaw).
pub fn rot_z(angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// `‖RᵀR − I‖` (max-abs entry): how far `r` is from orthogonal.
#[inline]
pub fn orthogonality_error(r: &Matrix3<f64>) -> f64 {
    (r.transpose() * r - Matrix3::identity()).amax()
}

/// Pulls a nearly orthogonal `r` back onto SO(3): the orthogonal polar factor, computed by
/// Newton–Schulz iterations `R ← R (3I − RᵀR)/2` (quadratic convergence, no inverse).
///
/// Meant for the integrator, where `r` is within ~1e-8 of SO(3); farther away (error
/// above 0.1) it falls back to [`nearest_rotation`]. Where no rotation is near `r`
/// (singular or not finite) the result is NaN, never a matrix that is no rotation: the
/// callers' finite checks then refuse the step ([`far_rotation`]).
#[inline]
pub fn reorthonormalize<T: Real>(r: &Matrix3<T>) -> Matrix3<T> {
    let (x, far) = reorthonormalize_lanes(r);
    if far {
        return far_rotation(r);
    }
    x
}

/// The rotation nearest to an `r` far from SO(3) ([`nearest_rotation`]; body to world, as
/// `R` is), or NaN entries where there is none (singular or not finite `r`).
#[cold]
pub fn far_rotation<T: Real>(r: &Matrix3<T>) -> Matrix3<T> {
    nearest_rotation(r).unwrap_or(Matrix3::from_element(c(f64::NAN)))
}

/// The most Newton–Schulz passes [`reorthonormalize_lanes`] makes: enough to reach the stop
/// test from anywhere in its range (see there).
pub const NEWTON_SCHULZ_PASSES: usize = 5;

/// Below this error (max |entry| of `xᵀx − I`) one more Newton–Schulz pass reaches the
/// rounding floor, so [`reorthonormalize_lanes`] makes that pass and stops (see there).
pub const NEWTON_SCHULZ_LAST: f64 = 1e-8;

/// The Newton–Schulz iterations of [`reorthonormalize`] on any scalar, lane by lane (one
/// source for `f64` and dual numbers; [`crate::lane_kernel`] transcribes it): each lane
/// stops where it would stop alone, so a lane's bits are those of the scalar call. Returns
/// the iterate and the mask of the lanes whose error exceeded 0.1 (their iterate is frozen
/// there; the caller takes [`nearest_rotation`] of `r` for them, which has no lane form).
///
/// The stop rule. Write `x = R (I + S)` (polar decomposition, `S` symmetric) and
/// `e = xᵀx − I = 2S + S²`, with eigenvalues `λ`. A pass `x ← x − (x/2) e` gives
/// `R (I + S)(I − S − S²/2)`, whose `e` has eigenvalues `λ' = −¾λ² + ¼λ³`, and moves `x` by
/// `(x/2) e`. With `err = max |e_ij|`, `|λ| ≤ ‖e‖_F ≤ 3 err`. So:
/// - `err ≤` [`NEWTON_SCHULZ_LAST`] (1e-8): after this one pass `|λ'| ≤ ¾ (3e-8)² < 7e-16`,
///   the size of the rounding of `xᵀx − I` itself (a few ulp); a second pass would only trade
///   rounding for rounding. The lane makes the pass and stops. (After an RK4 step `err` is
///   ~1e-15: one `e`, one pass.)
/// - `err > 0.1`: far; frozen and flagged.
/// - between: pass and test again. From `|λ| ≤ 0.3` the `|λ|` after each pass are at most
///   0.075, 4.3e-3, 1.4e-5, 1.5e-10, so the fifth `e` is below 1e-8 and the fifth pass
///   ([`NEWTON_SCHULZ_PASSES`]) reaches the floor: every lane not flagged far ends there.
///
/// (The earlier rule stopped below 1e-16, under the rounding floor of `e`, so it made every
/// pass it was allowed, 4, after each RK4 step.)
#[inline(always)]
pub fn reorthonormalize_lanes<T: SimdRealField + Copy>(r: &Matrix3<T>) -> (Matrix3<T>, T::SimdBool) {
    let one = T::one();
    let no = one.simd_ne(one);
    let (far_limit, last_limit): (T, T) = (c(0.1), c(NEWTON_SCHULZ_LAST));
    let (mut far, mut done) = (no, no);
    let mut x = *r;
    for _ in 0..NEWTON_SCHULZ_PASSES {
        // `xᵀx` without forming `xᵀ`: entry (i, j) is column i · column j, `(a₀b₀ + a₁b₁) + a₂b₂`,
        // the products and sums of `x.transpose() * x` in the same order (the same bits).
        let e = x.tr_mul(&x) - Matrix3::identity();
        let err = e.amax();
        let now_far = err.simd_gt(far_limit) & !done;
        far = far | now_far;
        done = done | now_far;
        if done.all() {
            break;
        }
        let next = x - x * c::<T>(0.5) * e;
        x = x.zip_map(&next, |old, new| old.select(done, new));
        // This pass was the last one for the lanes that were within `last_limit`.
        done = done | err.simd_le(last_limit);
        if done.all() {
            break;
        }
    }
    (x, far)
}

/// The rotation nearest to `m` in the Frobenius norm (SVD, with the sign of the smallest
/// singular direction flipped when `det m < 0`). `None` if `m` is singular or not finite.
pub fn nearest_rotation<T: Real>(m: &Matrix3<T>) -> Option<Matrix3<T>> {
    if !m.iter().all(|x| re(*x).is_finite()) {
        return None;
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    if re(svd.singular_values.min()) <= 1e-12 * re(svd.singular_values.max()).max(1e-300) {
        return None;
    }
    let mut d = Matrix3::identity();
    if re((u * vt).determinant()) < 0.0 {
        // Flip the direction of the smallest singular value (nalgebra sorts them descending).
        d[(2, 2)] = -T::one();
    }
    Some(u * d * vt)
}

/// Normalises `q` onto S² and removes the part of `omega` along it: the tangent
/// projection used after every integration step (`|q| = 1`, `ω·q = 0`).
#[inline(always)]
pub fn project_sphere<T: SimdRealField + Copy>(q: &Vector3<T>, omega: &Vector3<T>) -> (Vector3<T>, Vector3<T>) {
    let qn = q / q.norm();
    (qn, omega - qn * qn.dot(omega))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::rounding_bound;
    use approx::assert_relative_eq;

    #[test]
    fn all_finite_is_the_per_entry_test() {
        // Each entry in turn ±inf or NaN among extreme finite values (largest, smallest
        // subnormal, −0: x·0 stays ±0 and the sums cannot overflow), lengths 0..=9 (every
        // remainder of the four lanes).
        let finite = [f64::MAX, -f64::MAX, f64::MIN_POSITIVE * f64::EPSILON, -0.0, 1.0, -3.5, 0.0, 1e300, -1e-300];
        for n in 0..=finite.len() {
            let v = &finite[..n];
            assert!(all_finite(v), "n = {n}");
            for k in 0..n {
                for bad in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
                    let mut w = v.to_vec();
                    w[k] = bad;
                    assert_eq!(all_finite(&w), w.iter().all(|x| x.is_finite()), "n = {n}, k = {k}, {bad}");
                }
            }
        }
    }

    #[test]
    fn hat_is_the_cross_product_and_vee_inverts_it() {
        let a = Vector3::new(0.3, -1.2, 2.0);
        let b = Vector3::new(-0.7, 0.4, 0.9);
        // Two products and a sum per entry (3 ops) on |a||b|, in either summation order.
        assert_relative_eq!(hat(&a) * b, a.cross(&b), epsilon = rounding_bound(3.0, a.norm() * b.norm(), 2.0));
        // 0.5 (a − (−a)) = a exactly in IEEE arithmetic (negation, doubling, halving are exact).
        assert_eq!(vee(&hat(&a)), a);
    }

    #[test]
    fn reorthonormalize_reaches_so3_and_agrees_with_the_svd_polar_factor() {
        let r = rot_x(0.4) * rot_z(-1.1);
        let perturbed = r + Matrix3::from_fn(|i, j| 1e-7 * ((i * 3 + j) as f64 - 4.0));
        let a = reorthonormalize(&perturbed);
        let b = nearest_rotation(&perturbed).unwrap();
        // The last Newton-Schulz pass (x e: 3, scale 1, subtract 1) and the check xᵀx − I (4),
        // |R| = 1; the libm rounding of rot_x, rot_z is removed by the passes themselves.
        let ns_tol = rounding_bound(9.0, 1.0, 2.0);
        assert!(orthogonality_error(&a) < ns_tol, "{}", orthogonality_error(&a));
        // Both are the polar factor to rounding: Newton-Schulz as above, the SVD's U D Vᵀ
        // (U, V orthogonal to 3 ops each, the product 3+3, factor 8 for the Givens sweeps).
        let svd_tol = rounding_bound(12.0, 1.0, 8.0);
        assert_relative_eq!(a, b, epsilon = ns_tol + svd_tol);
        assert!(a.determinant() > 0.0);
    }

    /// The stop rule of [`reorthonormalize_lanes`] on many random `x = R (I + S)` (`S`
    /// symmetric, scaled so that `max |xᵀx − I|` is a chosen size, on both sides of
    /// [`NEWTON_SCHULZ_LAST`]): the result is orthogonal to the rounding floor, is the SVD
    /// polar factor of `x` and the result of the earlier rule (4 passes, stop below 1e-16) to
    /// the bounds derived below, and within `NEWTON_SCHULZ_LAST` it is exactly one pass.
    #[test]
    fn newton_schulz_stop_rule_reaches_the_rounding_floor_and_the_polar_factor() {
        use rand::{rngs::StdRng, Rng, SeedableRng};
        let mut rng = StdRng::seed_from_u64(15);
        // The earlier rule, for comparison.
        let four_passes = |r: &Matrix3<f64>| {
            let mut x = *r;
            for _ in 0..4 {
                let e = x.transpose() * x - Matrix3::identity();
                if e.amax() < 1e-16 {
                    break;
                }
                x -= x * 0.5 * e;
            }
            x
        };
        // Truncation: the last pass starts at err <= 1e-8, so the eigenvalues of e after it
        // are at most (3/4)(3 err)^2 (see reorthonormalize_lanes); x's distance from its polar
        // factor is half that (e = 2S + S^2).
        let truncation = 0.75 * (3.0 * NEWTON_SCHULZ_LAST).powi(2);
        // Rounding of the last pass and of the check, as in the test above.
        let ns_tol = rounding_bound(9.0, 1.0, 2.0);
        // Each pass rounds x by a few ulp (x e: 3 ops on |e| < 1, the subtraction: 1 op on
        // |x| ~ 1); that moves the polar factor as much (its derivative at SO(3) has norm
        // <= 1) and later passes keep it: the drift of `passes` passes.
        let drift = |passes: f64| passes * rounding_bound(4.0, 1.0, 2.0);
        // The SVD's U D Vᵀ, as in the test above.
        let svd_tol = rounding_bound(12.0, 1.0, 8.0);
        let sizes = [1e-16, 1e-14, 1e-12, 1e-10, 3e-9, 0.99e-8, 1.01e-8, 3e-8, 1e-6, 1e-4, 1e-3, 1e-2, 0.09];
        for &size in &sizes {
            for _ in 0..200 {
                let r = rot_z(rng.random_range(-3.0..3.0)) * rot_x(rng.random_range(-3.0..3.0)) * rot_z(rng.random_range(-3.0..3.0));
                let a: Matrix3<f64> = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
                let a = (a + a.transpose()) * 0.5;
                // e = 2tA + t^2 A^2: t from the linear part, then one correction for the square.
                let mut t = size / (2.0 * a.amax());
                t *= size / (2.0 * t * a + t * t * a * a).amax();
                let x = r * (Matrix3::identity() + a * t);
                let err = orthogonality_error(&x);
                // The sizes next to the limit stay on their side of it (x's own rounding is
                // ~1e-16, far below the 1 % margin).
                if size == 0.99e-8 {
                    assert!(err <= NEWTON_SCHULZ_LAST, "{err}");
                }
                if size == 1.01e-8 {
                    assert!(err > NEWTON_SCHULZ_LAST, "{err}");
                }
                let (y, far) = reorthonormalize_lanes(&x);
                assert!(!far, "size {size}: err {err}");
                assert!(orthogonality_error(&y) <= truncation + ns_tol, "size {size}: {}", orthogonality_error(&y));
                assert!(y.determinant() > 0.0);
                let polar = nearest_rotation(&x).unwrap();
                let passes = NEWTON_SCHULZ_PASSES as f64;
                assert_relative_eq!(y, polar, epsilon = truncation / 2.0 + ns_tol + drift(passes) + svd_tol);
                if size <= 1e-3 {
                    // The earlier rule reaches the floor in 4 passes from here (3e-3 -> 7e-6
                    // -> 4e-11 -> floor): both are the polar factor, each to its own bounds.
                    assert_relative_eq!(y, four_passes(&x), epsilon = truncation / 2.0 + 2.0 * (ns_tol + drift(passes)));
                }
                if err <= NEWTON_SCHULZ_LAST {
                    // Exactly one pass, bit for bit.
                    let e = x.transpose() * x - Matrix3::identity();
                    assert_eq!(y, x - x * 0.5 * e, "size {size}");
                }
            }
        }
        // Above 0.1: flagged far (the caller takes the SVD).
        let x = rot_x(0.3) * (Matrix3::identity() + Matrix3::from_diagonal(&Vector3::new(0.06, 0.0, 0.0)));
        assert!(reorthonormalize_lanes(&x).1);
    }

    #[test]
    fn nearest_rotation_refuses_singular_and_fixes_reflections() {
        assert!(nearest_rotation(&Matrix3::<f64>::zeros()).is_none());
        let refl = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        let r = nearest_rotation(&refl).unwrap();
        // det of the SVD product: 1.5 × its orthogonality error (as above) plus the 3x3 determinant (9).
        assert_relative_eq!(r.determinant(), 1.0, epsilon = 1.5 * rounding_bound(12.0, 1.0, 8.0) + rounding_bound(9.0, 1.0, 2.0));
    }
}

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
/// above 0.1) it falls back to [`nearest_rotation`].
#[inline]
pub fn reorthonormalize<T: Real>(r: &Matrix3<T>) -> Matrix3<T> {
    let (x, far) = reorthonormalize_lanes(r);
    if far {
        return nearest_rotation(r).unwrap_or(x);
    }
    x
}

/// The Newton–Schulz iterations of [`reorthonormalize`] on any scalar, lane by lane (one
/// source for `f64` and dual numbers; [`crate::lane_kernel`] transcribes it): each lane
/// stops where it would stop alone (error below 1e-16, or after 4 iterations), so a lane's
/// bits are those of the scalar call. Returns the iterate and the mask of the lanes whose
/// error exceeded 0.1 (their iterate is frozen there; the caller takes [`nearest_rotation`]
/// of `r` for them, which has no lane form).
#[inline]
pub fn reorthonormalize_lanes<T: SimdRealField + Copy>(r: &Matrix3<T>) -> (Matrix3<T>, T::SimdBool) {
    let one = T::one();
    let no = one.simd_ne(one);
    let (far_limit, done_limit): (T, T) = (c(0.1), c(1e-16));
    let (mut far, mut done) = (no, no);
    let mut x = *r;
    for _ in 0..4 {
        let e = x.transpose() * x - Matrix3::identity();
        let err = e.amax();
        let now_far = err.simd_gt(far_limit) & !done;
        far = far | now_far;
        done = done | now_far | err.simd_lt(done_limit);
        if done.all() {
            break;
        }
        let next = x - x * c::<T>(0.5) * e;
        x = x.zip_map(&next, |old, new| old.select(done, new));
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
#[inline]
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

    #[test]
    fn nearest_rotation_refuses_singular_and_fixes_reflections() {
        assert!(nearest_rotation(&Matrix3::<f64>::zeros()).is_none());
        let refl = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        let r = nearest_rotation(&refl).unwrap();
        // det of the SVD product: 1.5 × its orthogonality error (as above) plus the 3x3 determinant (9).
        assert_relative_eq!(r.determinant(), 1.0, epsilon = 1.5 * rounding_bound(12.0, 1.0, 8.0) + rounding_bound(9.0, 1.0, 2.0));
    }
}

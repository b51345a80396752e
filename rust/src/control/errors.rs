//! The geometric configuration errors of the paper (eq. 19-22, control.md §2).

use crate::math::{c, vee, Real};
use nalgebra::{Matrix3, Vector3};

/// All tracking errors of one control evaluation. World frame for the load errors, body
/// frame for the attitude errors; SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingErrors<T = f64> {
    /// Load position error `e_x = x_L − x_L^d` (eq. 22), m.
    pub e_x: Vector3<T>,
    /// Load velocity error `e_v = v_L − v_L^d` (eq. 22), m/s.
    pub e_v: Vector3<T>,
    /// Load-attitude error `e_q = q̂² q_c` (eq. 21), against the commanded `q_c`.
    pub e_q: Vector3<T>,
    /// Load-attitude rate error `e_q̇ = q̇ − (q_c × q̇_d) × q` (eq. 21), 1/s.
    pub e_qdot: Vector3<T>,
    /// Attitude error `e_R = ½ vee(R_cᵀR − RᵀR_c)` (eq. 20), against the commanded `R_c`.
    pub e_r: Vector3<T>,
    /// Angular-velocity error `e_Ω = Ω − RᵀR_c Ω_c` (eq. 20), rad/s, body.
    pub e_omega: Vector3<T>,
}

impl Default for TrackingErrors {
    fn default() -> Self {
        let z = Vector3::zeros();
        TrackingErrors { e_x: z, e_v: z, e_q: z, e_qdot: z, e_r: z, e_omega: z }
    }
}

impl<T: Real> TrackingErrors<T> {
    /// The real parts (the errors themselves for `f64`).
    pub fn real(&self) -> TrackingErrors {
        let r = |v: &Vector3<T>| v.map(crate::math::re);
        TrackingErrors {
            e_x: r(&self.e_x),
            e_v: r(&self.e_v),
            e_q: r(&self.e_q),
            e_qdot: r(&self.e_qdot),
            e_r: r(&self.e_r),
            e_omega: r(&self.e_omega),
        }
    }
}

/// Attitude error `e_R = ½ vee(R_dᵀR − RᵀR_d)` (eq. 20).
#[inline]
pub fn attitude_error<T: Real>(rot: &Matrix3<T>, rot_d: &Matrix3<T>) -> Vector3<T> {
    let m = rot_d.transpose() * rot - rot.transpose() * rot_d;
    // vee reads the skew part (m − mᵀ)/2 = m here, since m is already skew.
    vee(&m) * c::<T>(0.5)
}

/// Angular-velocity error `e_Ω = Ω − RᵀR_d Ω_d` (eq. 20), body, rad/s.
#[inline]
pub fn angular_velocity_error<T: Real>(rot: &Matrix3<T>, big_omega: &Vector3<T>, rot_d: &Matrix3<T>, omega_d: &Vector3<T>) -> Vector3<T> {
    big_omega - rot.transpose() * (rot_d * omega_d)
}

/// Load-attitude error `e_q = q̂² q_d = (q·q_d) q − q_d` (eq. 21).
#[inline]
pub fn load_attitude_error<T: Real>(q: &Vector3<T>, q_d: &Vector3<T>) -> Vector3<T> {
    q * q.dot(q_d) - q_d
}

/// Load-attitude rate error `e_q̇ = q̇ − (q_d × q̇_d) × q` (eq. 21), 1/s.
#[inline]
pub fn load_rate_error<T: Real>(q: &Vector3<T>, q_dot: &Vector3<T>, q_d: &Vector3<T>, q_d_dot: &Vector3<T>) -> Vector3<T> {
    q_dot - q_d.cross(q_d_dot).cross(q)
}

/// The configuration error `Ψ_R = ½ tr(I − R_dᵀR)` (eq. 19), in [0, 2].
#[inline]
pub fn attitude_error_function(rot: &Matrix3<f64>, rot_d: &Matrix3<f64>) -> f64 {
    0.5 * (3.0 - (rot_d.transpose() * rot).trace())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{rot_x, rot_z};
    use crate::test_support::rounding_bound;

    #[test]
    fn errors_vanish_at_the_reference_and_e_r_is_sin_of_the_angle_for_small_rotations() {
        let r = rot_z(0.3) * rot_x(-0.2);
        // RᵀR − RᵀR: 3-term dots (3), difference (1), vee and ½ (2), on |R| = 1; the norm (4).
        assert!(attitude_error(&r, &r).norm() < rounding_bound(10.0, 1.0, 2.0));
        // ½(3 − tr RᵀR): R = rot_z rot_x is orthogonal only to its libm sin/cos (1 ulp each,
        // 2 per entry) and its product (3); the 9-term trace (9) and the subtraction (1), on 3.
        assert!(attitude_error_function(&r, &r).abs() < rounding_bound(15.0, 3.0, 1.0));
        let e = attitude_error(&(r * rot_x(1e-3)), &r);
        assert!((e - Vector3::new(1e-3, 0.0, 0.0)).norm() < 1e-9, "{e}");
        let q = Vector3::new(0.0, 0.0, -1.0);
        // q̂² q_d with q = −e3 exact: two crosses (3 each) on unit vectors and the norm (4).
        let eq_tol = rounding_bound(10.0, 1.0, 2.0);
        assert!(load_attitude_error(&q, &q).norm() < eq_tol);
        // Opposite directions: e_q vanishes (the antipodal equilibrium) but Ψ_q = 2.
        assert!(load_attitude_error(&q, &-q).norm() < eq_tol);
    }
}

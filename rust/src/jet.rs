//! Truncated Taylor series ("jets") for exact time derivatives of the flat map.
//!
//! A jet `Jet<N>` about a time t0 stores the Taylor coefficients
//! `c[k] = x⁽ᵏ⁾(t0)/k!`, `k = 0..N` (so it carries derivatives up to order `N − 1`; the
//! flat map of control.md §1 uses `N ≤ 5`, and `N = 7` holds the six derivatives of a
//! trajectory). Arithmetic is exact up to the truncation order: products are Cauchy
//! products, reciprocal and square root use the standard recursions. Everything lives in
//! fixed-size arrays: no heap allocation.
//!
//! `Jet3<N>` is a 3-vector jet (coefficients `[Vector3<f64>; N]`, frame and unit those of
//! the vector it expands) with dot, cross, norm and normalise.
//!
//! ```
//! use approx::assert_relative_eq;
//! use offsetquad::jet::Jet;
//! // sqrt(1 + t²) about t0 = 0: 1 + t²/2 − t⁴/8 + ...
//! let t = Jet::<5>::variable(0.0);
//! let y = (t * t + 1.0).sqrt();
//! assert_relative_eq!(y.c[2], 0.5, epsilon = 1e-15);
//! assert_relative_eq!(y.c[4], -0.125, epsilon = 1e-15);
//! ```
use core::ops::{Add, Mul, Neg, Sub};
use nalgebra::Vector3;

/// `k!` as f64 (exact for `k ≤ 22`).
pub const fn factorial(k: usize) -> f64 {
    let mut f = 1.0;
    let mut i = 2;
    while i <= k {
        f *= i as f64;
        i += 1;
    }
    f
}

/// `k!` for k = 0..=22 (the same values as [`factorial`], looked up instead of multiplied out
/// at each call).
const FACTORIALS: [f64; 23] = {
    let mut f = [1.0; 23];
    let mut k = 0;
    while k < 23 {
        f[k] = factorial(k);
        k += 1;
    }
    f
};

/// The start of the sums of products below: what `Iterator::sum` of f64 starts from (−0.0,
/// so that the loops give the same bits as the sums they replace; `−0.0 + x = x` for
/// every x).
const SUM_START: f64 = -0.0;

/// `k!` from the table for k ≤ 22, else computed.
#[inline(always)]
fn fact(k: usize) -> f64 {
    if k < FACTORIALS.len() {
        FACTORIALS[k]
    } else {
        factorial(k)
    }
}

/// Taylor coefficients `x⁽ᵏ⁾/k!` from derivatives `x⁽ᵏ⁾`, k = 0..N.
#[inline(always)]
pub fn derivatives_to_taylor<T, const N: usize>(d: &[T; N]) -> [T; N]
where
    T: Copy + Mul<f64, Output = T>,
{
    let mut c = *d;
    for (k, ck) in c.iter_mut().enumerate() {
        *ck = *ck * (1.0 / fact(k));
    }
    c
}

/// Derivatives `x⁽ᵏ⁾ = k! c[k]` from Taylor coefficients, k = 0..N.
#[inline(always)]
pub fn taylor_to_derivatives<T, const N: usize>(c: &[T; N]) -> [T; N]
where
    T: Copy + Mul<f64, Output = T>,
{
    let mut d = *c;
    for (k, dk) in d.iter_mut().enumerate() {
        *dk = *dk * fact(k);
    }
    d
}

/// Scalar truncated Taylor series: `c[k] = x⁽ᵏ⁾(t0)/k!`, k = 0..N (order N − 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jet<const N: usize> {
    /// Taylor coefficients, `c[k] = x⁽ᵏ⁾(t0)/k!`.
    pub c: [f64; N],
}

impl<const N: usize> Jet<N> {
    /// The constant `x0` (all higher coefficients zero).
    pub fn constant(x0: f64) -> Self {
        let mut c = [0.0; N];
        c[0] = x0;
        Jet { c }
    }

    /// The independent variable t expanded about `t0`: `t0 + (t − t0)`.
    pub fn variable(t0: f64) -> Self {
        let mut c = [0.0; N];
        c[0] = t0;
        if N > 1 {
            c[1] = 1.0;
        }
        Jet { c }
    }

    /// From the derivatives `x⁽ᵏ⁾(t0)`, k = 0..N.
    #[inline(always)]
    pub fn from_derivatives(d: &[f64; N]) -> Self {
        Jet { c: derivatives_to_taylor(d) }
    }

    /// The derivatives `x⁽ᵏ⁾(t0)`, k = 0..N.
    #[inline(always)]
    pub fn derivatives(&self) -> [f64; N] {
        taylor_to_derivatives(&self.c)
    }

    /// `x(t0)`.
    pub fn value(&self) -> f64 {
        self.c[0]
    }

    /// The k-th derivative `x⁽ᵏ⁾(t0) = k! c[k]`.
    pub fn derivative(&self, k: usize) -> f64 {
        self.c[k] * fact(k)
    }

    /// The time derivative as a jet. Its top coefficient is unknown at this truncation
    /// and is set to 0: read the result as a jet of order N − 2.
    pub fn diff(&self) -> Self {
        let mut c = [0.0; N];
        for k in 0..N.saturating_sub(1) {
            c[k] = (k + 1) as f64 * self.c[k + 1];
        }
        Jet { c }
    }

    /// The truncated polynomial evaluated at `t0 + dt` (Horner).
    pub fn eval(&self, dt: f64) -> f64 {
        self.c.iter().rev().fold(0.0, |acc, &ck| acc * dt + ck)
    }

    /// `1/x`: `y0 = 1/x0`, `y_k = −(1/x0) Σ_{j=1..k} x_j y_{k−j}`. Needs `x0 ≠ 0`.
    #[inline(always)]
    pub fn recip(&self) -> Self {
        let inv0 = 1.0 / self.c[0];
        let mut y = [0.0; N];
        y[0] = inv0;
        for k in 1..N {
            let mut s = SUM_START;
            for j in 1..=k {
                s += self.c[j] * y[k - j];
            }
            y[k] = -inv0 * s;
        }
        Jet { c: y }
    }

    /// `√x`: `y0 = √x0`, `y_k = (x_k − Σ_{j=1..k−1} y_j y_{k−j})/(2 y0)`. Needs `x0 > 0`.
    #[inline(always)]
    pub fn sqrt(&self) -> Self {
        let mut y = [0.0; N];
        y[0] = self.c[0].sqrt();
        let inv2y0 = 0.5 / y[0];
        for k in 1..N {
            let mut s = SUM_START;
            for j in 1..k {
                s += y[j] * y[k - j];
            }
            y[k] = (self.c[k] - s) * inv2y0;
        }
        Jet { c: y }
    }
}

impl<const N: usize> Add for Jet<N> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Jet { c: core::array::from_fn(|k| self.c[k] + o.c[k]) }
    }
}

impl<const N: usize> Sub for Jet<N> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Jet { c: core::array::from_fn(|k| self.c[k] - o.c[k]) }
    }
}

impl<const N: usize> Neg for Jet<N> {
    type Output = Self;
    fn neg(self) -> Self {
        Jet { c: self.c.map(|x| -x) }
    }
}

/// Cauchy product: `(xy)_k = Σ_{j=0..k} x_j y_{k−j}`.
impl<const N: usize> Mul for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut c = [SUM_START; N];
        for (k, ck) in c.iter_mut().enumerate() {
            for j in 0..=k {
                *ck += self.c[j] * o.c[k - j];
            }
        }
        Jet { c }
    }
}

impl<const N: usize> Mul<f64> for Jet<N> {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Jet { c: self.c.map(|x| x * s) }
    }
}

/// Adds a constant to the value coefficient.
impl<const N: usize> Add<f64> for Jet<N> {
    type Output = Self;
    fn add(mut self, s: f64) -> Self {
        self.c[0] += s;
        self
    }
}

/// 3-vector truncated Taylor series: `c[k] = v⁽ᵏ⁾(t0)/k!`, k = 0..N, in the frame and
/// units of the vector it expands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jet3<const N: usize> {
    /// Taylor coefficients, `c[k] = v⁽ᵏ⁾(t0)/k!`.
    pub c: [Vector3<f64>; N],
}

impl<const N: usize> Jet3<N> {
    /// The constant vector `v0`.
    pub fn constant(v0: &Vector3<f64>) -> Self {
        let mut c = [Vector3::zeros(); N];
        c[0] = *v0;
        Jet3 { c }
    }

    /// From the derivatives `v⁽ᵏ⁾(t0)`, k = 0..N.
    #[inline(always)]
    pub fn from_derivatives(d: &[Vector3<f64>; N]) -> Self {
        Jet3 { c: derivatives_to_taylor(d) }
    }

    /// The derivatives `v⁽ᵏ⁾(t0)`, k = 0..N.
    #[inline(always)]
    pub fn derivatives(&self) -> [Vector3<f64>; N] {
        taylor_to_derivatives(&self.c)
    }

    /// `v(t0)`.
    pub fn value(&self) -> Vector3<f64> {
        self.c[0]
    }

    /// The k-th derivative `v⁽ᵏ⁾(t0) = k! c[k]`.
    pub fn derivative(&self, k: usize) -> Vector3<f64> {
        self.c[k] * fact(k)
    }

    /// Component `i` (0, 1, 2) as a scalar jet.
    pub fn component(&self, i: usize) -> Jet<N> {
        Jet { c: core::array::from_fn(|k| self.c[k][i]) }
    }

    /// The time derivative; as for [`Jet::diff`], the top coefficient is set to 0.
    pub fn diff(&self) -> Self {
        let mut c = [Vector3::zeros(); N];
        for k in 0..N.saturating_sub(1) {
            c[k] = self.c[k + 1] * (k + 1) as f64;
        }
        Jet3 { c }
    }

    /// The truncated polynomial evaluated at `t0 + dt`.
    pub fn eval(&self, dt: f64) -> Vector3<f64> {
        self.c.iter().rev().fold(Vector3::zeros(), |acc, ck| acc * dt + ck)
    }

    /// `u · v` (Cauchy product of the dot products).
    #[inline(always)]
    pub fn dot(&self, o: &Self) -> Jet<N> {
        let mut c = [SUM_START; N];
        for (k, ck) in c.iter_mut().enumerate() {
            for j in 0..=k {
                *ck += self.c[j].dot(&o.c[k - j]);
            }
        }
        Jet { c }
    }

    /// `u × v` (Cauchy product of the cross products).
    // Inlined always, as every jet operation: the flat map's AVX2 build
    // (`flatness::flat_reference_unrecorded`, `crate::multiversion`) gets only what inlines
    // into it (callgrind, examples/profile_count.rs: fewer instructions than out of line).
    #[inline(always)]
    pub fn cross(&self, o: &Self) -> Self {
        let mut c = [Vector3::zeros(); N];
        for (k, ck) in c.iter_mut().enumerate() {
            for j in 0..=k {
                *ck += self.c[j].cross(&o.c[k - j]);
            }
        }
        Jet3 { c }
    }

    /// `u × v` for a constant `v` (the Cauchy product with a constant jet, without its zero
    /// terms: the same values, except that an exact zero may come out as −0 where the full
    /// sum, which starts from +0, gives +0).
    #[inline(always)]
    pub fn cross_constant(&self, v: &Vector3<f64>) -> Self {
        Jet3 { c: self.c.map(|u| u.cross(v)) }
    }

    /// `u · v` for a constant `v` (the Cauchy product with a constant jet, without its zero
    /// terms).
    #[inline(always)]
    pub fn dot_constant(&self, v: &Vector3<f64>) -> Jet<N> {
        Jet { c: self.c.map(|u| u.dot(v)) }
    }

    /// `‖v‖²`.
    #[inline(always)]
    pub fn norm_squared(&self) -> Jet<N> {
        self.dot(self)
    }

    /// `‖v‖ = √(v·v)`. Needs `v(t0) ≠ 0`.
    #[inline(always)]
    pub fn norm(&self) -> Jet<N> {
        self.norm_squared().sqrt()
    }

    /// `s v` for a scalar jet `s`.
    #[inline(always)]
    pub fn scale(&self, s: &Jet<N>) -> Self {
        let mut c = [Vector3::zeros(); N];
        for (k, ck) in c.iter_mut().enumerate() {
            for j in 0..=k {
                *ck += self.c[j] * s.c[k - j];
            }
        }
        Jet3 { c }
    }

    /// `v/‖v‖` and its derivatives. Needs `v(t0) ≠ 0`.
    #[inline(always)]
    pub fn normalize(&self) -> Self {
        self.scale(&self.norm().recip())
    }
}

impl<const N: usize> Add for Jet3<N> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Jet3 { c: core::array::from_fn(|k| self.c[k] + o.c[k]) }
    }
}

impl<const N: usize> Sub for Jet3<N> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Jet3 { c: core::array::from_fn(|k| self.c[k] - o.c[k]) }
    }
}

impl<const N: usize> Neg for Jet3<N> {
    type Output = Self;
    fn neg(self) -> Self {
        Jet3 { c: self.c.map(|v| -v) }
    }
}

impl<const N: usize> Mul<f64> for Jet3<N> {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Jet3 { c: self.c.map(|v| v * s) }
    }
}

#[cfg(test)]
mod tests {
    //! Jet arithmetic reproduces closed-form Taylor coefficients and finite differences.
    use super::*;
    use crate::test_support::rounding_bound;
    use approx::assert_relative_eq;

    /// Jet recursions (recip, sqrt, normalize) build coefficient k from all lower ones: about
    /// 2k + 2 own ops plus what the lower coefficients carry, (k + 1)² in all.
    fn recursion_ops(k: usize) -> f64 {
        ((k + 1) * (k + 1)) as f64
    }

    #[test]
    fn factorials_and_conversions_round_trip() {
        assert_eq!(factorial(0), 1.0);
        assert_eq!(factorial(6), 720.0);
        let d = [1.0, -2.0, 3.0, 4.5, -6.0, 7.0, 8.0];
        let j = Jet::<7>::from_derivatives(&d);
        assert_eq!(j.c[3], 4.5 / 6.0);
        for (a, b) in j.derivatives().iter().zip(d.iter()) {
            // Divide by k!, multiply by k! (2 ops) on |d_k|; no libm.
            assert_relative_eq!(*a, *b, epsilon = rounding_bound(2.0, b.abs(), 2.0));
        }
    }

    #[test]
    fn cauchy_product_is_polynomial_product() {
        // (1 + 2t)(3 − t + t²) = 3 + 5t − t² + 2t³
        let a = Jet { c: [1.0, 2.0, 0.0, 0.0, 0.0] };
        let b = Jet { c: [3.0, -1.0, 1.0, 0.0, 0.0] };
        assert_eq!((a * b).c, [3.0, 5.0, -1.0, 2.0, 0.0]);
        assert_eq!((a + b).c, [4.0, 1.0, 1.0, 0.0, 0.0]);
        assert_eq!((a - b * 2.0).c, [-5.0, 4.0, -2.0, 0.0, 0.0]);
    }

    #[test]
    fn reciprocal_of_one_plus_t() {
        // 1/(1+t) about t0: c_k = (−1)^k / (1+t0)^(k+1)
        for &t0 in &[0.0, 0.3, 2.0] {
            let y = (Jet::<7>::variable(t0) + 1.0).recip();
            for k in 0..7 {
                let exact = (-1f64).powi(k as i32) / (1.0 + t0).powi(k as i32 + 1);
                // recip: c_k = −c_{k−1}/(1+t0), k + 1 divisions; powi ≤ 2 log2(k+2) + 1 products
                // and the division: 2(k + 1) + 4 ops relative, no libm.
                assert_relative_eq!(y.c[k], exact, epsilon = 0.0, max_relative = rounding_bound((2 * k + 6) as f64, 1.0, 2.0));
            }
        }
    }

    #[test]
    fn sqrt_of_one_plus_t_squared() {
        // About 0: binomial series 1 + t²/2 − t⁴/8 + t⁶/16.
        let t = Jet::<7>::variable(0.0);
        let y = (t * t + 1.0).sqrt();
        let exact = [1.0, 0.0, 0.5, 0.0, -0.125, 0.0, 0.0625];
        for k in 0..7 {
            // Dyadic coefficients on unit magnitudes, recursion_ops(k) each.
            assert_relative_eq!(y.c[k], exact[k], epsilon = rounding_bound(recursion_ops(k), 1.0, 2.0));
        }
        // About t0 = 0.7: closed-form derivatives of y = √(1+t²).
        let t0: f64 = 0.7;
        let y0 = (1.0 + t0 * t0).sqrt();
        let d = [
            y0,
            t0 / y0,
            1.0 / y0.powi(3),
            -3.0 * t0 / y0.powi(5),
            (12.0 * t0 * t0 - 3.0) / y0.powi(7),
            (45.0 * t0 - 60.0 * t0.powi(3)) / y0.powi(9),
        ];
        let t = Jet::<6>::variable(t0);
        let y = (t * t + 1.0).sqrt().derivatives();
        for k in 0..6 {
            // The jet: recursion_ops(k) and k! (1); the closed form: sqrt, powi (≤ 4), ≤ 4 more
            // (10), relative to the largest term 60 t³/y0⁹ ≤ 3 |d_k| (mild cancellation).
            let ops = recursion_ops(k) + 11.0;
            assert_relative_eq!(y[k], d[k], epsilon = 0.0, max_relative = rounding_bound(ops, 3.0, 2.0));
        }
    }

    #[test]
    fn diff_shifts_coefficients() {
        let t = Jet::<5>::variable(0.5);
        let y = t * t * t; // y' = 3t²
        let dy = y.diff();
        let expect = Jet::<5>::variable(0.5) * Jet::<5>::variable(0.5) * 3.0;
        for k in 0..4 {
            // Products and sums of small dyadic numbers (0.5, 3): every op is exact.
            assert_eq!(dy.c[k], expect.c[k]);
        }
    }

    /// An elliptic helix, its jet about t0 from closed-form derivatives.
    fn helix(t0: f64) -> Jet3<5> {
        let p = |k: usize| {
            let ph = t0 + k as f64 * core::f64::consts::FRAC_PI_2;
            Vector3::new(
                ph.cos(),
                2.0 * ph.sin(),
                if k == 0 {
                    0.3 * t0
                } else if k == 1 {
                    0.3
                } else {
                    0.0
                },
            )
        };
        Jet3::from_derivatives(&core::array::from_fn(p))
    }

    #[test]
    fn normalize_obeys_its_identities_to_every_order() {
        let p = helix(0.9);
        let u = p.normalize();
        let uu = u.dot(&u);
        let par = u.cross(&p);
        let along = u.dot(&p) - p.norm();
        // The helix goes through libm; the identities' rounding does not: normalize's
        // coefficient k (recursion_ops) plus the check's Cauchy dot/cross (3 (k + 1)), on
        // Σ‖p_k‖/‖p_0‖ (u's coefficients) and that times ‖p_0‖ (p's).
        let rel = p.c.iter().map(|v| v.norm()).sum::<f64>() / p.c[0].norm();
        let tol = |k: usize, mag: f64| rounding_bound(recursion_ops(k) + 3.0 * (k + 1) as f64, mag, 2.0);
        assert_relative_eq!(uu.c[0], 1.0, epsilon = tol(0, rel));
        for k in 0..5 {
            if k > 0 {
                assert!(uu.c[k].abs() < tol(k, rel), "u·u coefficient {k}: {}", uu.c[k]);
            }
            let pm = rel * p.c[0].norm();
            assert!(par.c[k].norm() < tol(k, pm), "u×p coefficient {k}: {}", par.c[k].norm());
            assert!(along.c[k].abs() < tol(k, pm) + tol(k, pm), "u·p − ‖p‖ coefficient {k}: {}", along.c[k]);
        }
    }

    #[test]
    fn normalize_matches_finite_differences() {
        let t0 = 0.9;
        let u = |t: f64| helix(t).value().normalize();
        let h = 1e-3;
        let fd1 = (u(t0 + h) - u(t0 - h)) / (2.0 * h);
        let fd2 = (u(t0 + h) - 2.0 * u(t0) + u(t0 - h)) / (h * h);
        let fd3 = (u(t0 + 2.0 * h) - 2.0 * u(t0 + h) + 2.0 * u(t0 - h) - u(t0 - 2.0 * h)) / (2.0 * h * h * h);
        let j = helix(t0).normalize();
        let e1 = (j.derivative(1) - fd1).norm();
        let e2 = (j.derivative(2) - fd2).norm();
        let e3 = (j.derivative(3) - fd3).norm();
        assert!(e1 < 1e-6, "first derivative vs FD: {e1:e} (bound 1e-6)");
        assert!(e2 < 1e-5, "second derivative vs FD: {e2:e} (bound 1e-5)");
        assert!(e3 < 1e-4, "third derivative vs FD: {e3:e} (bound 1e-4)");
    }

    #[test]
    fn cross_and_scale_obey_product_rule() {
        let a = helix(0.2);
        let b = helix(1.3);
        let c = a.cross(&b);
        let d1 = a.derivative(1).cross(&b.value()) + a.value().cross(&b.derivative(1));
        // Two crosses (3 each) and their sum (1), either order, on |a'||b| + |a||b'|.
        let mag = a.derivative(1).norm() * b.value().norm() + a.value().norm() * b.derivative(1).norm();
        assert_relative_eq!(c.derivative(1), d1, epsilon = rounding_bound(7.0, mag, 2.0));
        let s = a.norm();
        let sb = b.scale(&s);
        let d1 = b.derivative(1) * s.value() + b.value() * s.derivative(1);
        // s' = (a·a')/s (dot 3, division 1, s's own 5), then b' s + b s' (3), on |b'| s + |b| |s'|.
        let mag = b.derivative(1).norm() * s.value() + b.value().norm() * s.derivative(1).abs();
        assert_relative_eq!(sb.derivative(1), d1, epsilon = rounding_bound(12.0, mag, 2.0));
        assert_relative_eq!(a.eval(0.0), a.value(), epsilon = 0.0);
        assert_relative_eq!((a - a).c[3].norm(), 0.0, epsilon = 0.0);
        assert_relative_eq!((a + (-a) * 1.0).c[2].norm(), 0.0, epsilon = 0.0);
    }
}

//! Minimum-snap load trajectories through waypoints: the path `x_L^d(t)` through the given
//! points at the given times minimising `∫ |x⁽⁴⁾|² dt`, per world axis.
//!
//! ## Formulation
//! The minimiser over functions with square-integrable 4th derivative is piecewise of degree
//! 7 (Euler-Lagrange `x⁽⁸⁾ = 0` between the knots) and continuous up to the 6th derivative at
//! every interior waypoint (only `x⁽⁷⁾` jumps there). Each segment `[t_i, t_{i+1}]`, `h_i =
//! t_{i+1} − t_i`, is written in Hermite form: its value and first three derivatives at both
//! ends fix its 8 coefficients. The snap energy is then a quadratic form in the unknown knot
//! derivatives `u_j = (ẋ, ẍ, x⁽³⁾)(t_j)`: segment i contributes `h_i⁻⁷ cᵀ S G S c`, `c` its
//! Hermite data, `S = diag(1, h, h², h³, 1, h, h², h³)` and `G` the 8×8 snap Gram matrix of
//! the Hermite basis on `[0, 1]`. Setting its gradient to zero gives one symmetric positive
//! definite **block-tridiagonal** system with 3×3 blocks (shared by the three axes: three
//! right-hand sides), solved by block Cholesky (block Thomas) after a symmetric diagonal
//! scaling. Its equations are exactly the continuity of x⁽⁴⁾, x⁽⁵⁾, x⁽⁶⁾ at the knots.
//!
//! ## Ends
//! `rest = true`: velocity, acceleration and jerk (derivatives 1-3) are zero at both ends;
//! the snap there is what the optimum gives (in general nonzero: with degree 7 there is no
//! freedom left to zero it). `rest = false`: the natural conditions of the free problem,
//! `x⁽⁴⁾ = x⁽⁵⁾ = x⁽⁶⁾ = 0` at the ends (needs ≥ 4 waypoints: through 2 or 3 points any cubic
//! has zero snap and the minimiser is not unique).
//!
//! Before the first and after the last time the trajectory is constant (the first / last
//! point, every derivative zero); `[t_0, t_n)` is the polynomial part (right-continuous at the
//! knots). With `rest = true` the whole path is therefore C³ at the two ends and C⁶ inside;
//! with `rest = false` only C⁰ at the ends. The flat map needs x⁽⁶⁾ (Ω̇_d): across the ends
//! the snap step makes `q̈_d`, hence `ẍ_Q`, the thrust direction `b3_d` (R_d) and the thrust
//! jump; the derivatives of order 5 and 6 step as well. Inside, everything is continuous.
//!
//! World frame, z up; positions in m, times in s, the k-th derivative in m/sᵏ.
use crate::error::{check_finite, check_positive, Error, Result};
use crate::trajectory::Trajectory;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Most waypoints a [`MinSnap`] accepts.
pub const MAX_POINTS: usize = 1_000_000;

/// Pieces each segment is cut into for the speed/acceleration bound of [`MinSnap::through`].
pub const BOUND_PIECES: usize = 16;

/// One polynomial segment: `x(t_i + h s) = Σ_j coef[axis][j] sʲ`, `s ∈ [0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Segment {
    start: f64,
    inv_h: f64,
    coef: [[f64; 8]; 3],
}

/// The minimum-snap trajectory through waypoints (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct MinSnap {
    times: Vec<f64>,
    points: Vec<Vector3<f64>>,
    segments: Vec<Segment>,
    rest: bool,
}

/// `j!/(j−k)!` (0 when k > j).
fn falling(j: usize, k: usize) -> f64 {
    if k > j {
        0.0
    } else {
        ((j - k + 1)..=j).map(|v| v as f64).product()
    }
}

/// The map from the Taylor data `[p, p', p''/2, p'''/6]` at s = 0 then at s = 1 to the
/// monomial coefficients of the degree-7 polynomial on `[0, 1]` (integers: exact in f64).
const TAYLOR_TO_MONOMIAL: [[f64; 8]; 8] = [
    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    [-35.0, -20.0, -10.0, -4.0, 35.0, -15.0, 5.0, -1.0],
    [84.0, 45.0, 20.0, 6.0, -84.0, 39.0, -14.0, 3.0],
    [-70.0, -36.0, -15.0, -4.0, 70.0, -34.0, 13.0, -3.0],
    [20.0, 10.0, 4.0, 1.0, -20.0, 10.0, -4.0, 1.0],
];

/// The snap Gram matrix of the Hermite basis on `[0, 1]`: `∫₀¹ p⁽⁴⁾(s)² ds = cᵀ G c` for the
/// Hermite data `c = [p, p', p'', p''']` at s = 0 then at s = 1 (integers: exact in f64;
/// `M⁻ᵀ Q M⁻¹` with `Q_ij = ∫ (sⁱ)⁽⁴⁾ (sʲ)⁽⁴⁾ ds`, checked by a test).
const SNAP_GRAM: [[f64; 8]; 8] = [
    [100800.0, 50400.0, 10080.0, 840.0, -100800.0, 50400.0, -10080.0, 840.0],
    [50400.0, 25920.0, 5400.0, 480.0, -50400.0, 24480.0, -4680.0, 360.0],
    [10080.0, 5400.0, 1200.0, 120.0, -10080.0, 4680.0, -840.0, 60.0],
    [840.0, 480.0, 120.0, 16.0, -840.0, 360.0, -60.0, 4.0],
    [-100800.0, -50400.0, -10080.0, -840.0, 100800.0, -50400.0, 10080.0, -840.0],
    [50400.0, 24480.0, 4680.0, 360.0, -50400.0, 25920.0, -5400.0, 480.0],
    [-10080.0, -4680.0, -840.0, -60.0, 10080.0, -5400.0, 1200.0, -120.0],
    [840.0, 360.0, 60.0, 4.0, -840.0, 480.0, -120.0, 16.0],
];

fn check_times(times: &[f64], n: usize) -> Result<()> {
    if times.len() != n {
        return Err(Error::invalid("times", format!("{} entries", times.len()), format!("one per point ({n})")));
    }
    check_finite("times", times)?;
    if let Some(i) = times.windows(2).position(|w| w[1] <= w[0]) {
        return Err(Error::invalid(
            format!("times[{}]", i + 1),
            times[i + 1],
            format!("strictly increasing (> times[{i}] = {})", times[i]),
        ));
    }
    Ok(())
}

fn check_points(points: &[Vector3<f64>], rest: bool) -> Result<()> {
    let need = if rest { 2 } else { 4 };
    if points.len() < need || points.len() > MAX_POINTS {
        let why = if rest { "at least 2 points" } else { "at least 4 points with rest=False (fewer: the minimiser is not unique)" };
        return Err(Error::invalid("points", format!("{} points", points.len()), format!("{why}, at most {MAX_POINTS}")));
    }
    for (i, p) in points.iter().enumerate() {
        check_finite(&format!("points[{i}]"), p.as_slice())?;
    }
    Ok(())
}

/// The block-tridiagonal system: `diag[j] u_j + upper[j] u_{j+1} + upper[j-1]ᵀ u_{j-1} = rhs[j]`
/// (3×3 blocks; the columns of `rhs` and `u` are the three axes).
struct Blocks {
    diag: Vec<Matrix3<f64>>,
    upper: Vec<Matrix3<f64>>,
    rhs: Vec<Matrix3<f64>>,
}

impl Blocks {
    /// Block Cholesky (block Thomas) on the symmetrically scaled system; `None` if a pivot
    /// block is not positive definite.
    fn solve(mut self) -> Option<Vec<Matrix3<f64>>> {
        let n = self.diag.len();
        // Jacobi scaling D^{-1/2} H D^{-1/2}: the unknowns have units m/s, m/s², m/s³.
        let scale: Vec<Vector3<f64>> = self.diag.iter().map(|d| Vector3::from_fn(|i, _| 1.0 / d[(i, i)].sqrt())).collect();
        for j in 0..n {
            let s = Matrix3::from_diagonal(&scale[j]);
            self.diag[j] = s * self.diag[j] * s;
            self.rhs[j] = s * self.rhs[j];
            if j + 1 < n {
                self.upper[j] = s * self.upper[j] * Matrix3::from_diagonal(&scale[j + 1]);
            }
        }
        // Forward: Schur complements S_j = A_j − B_{j−1}ᵀ S_{j−1}⁻¹ B_{j−1}.
        let mut chol = Vec::with_capacity(n);
        for j in 0..n {
            if j > 0 {
                let c: &nalgebra::Cholesky<f64, nalgebra::Const<3>> = &chol[j - 1];
                let b = self.upper[j - 1];
                self.diag[j] -= b.transpose() * c.solve(&b);
                let y = self.rhs[j - 1];
                self.rhs[j] -= b.transpose() * c.solve(&y);
            }
            chol.push(self.diag[j].cholesky()?);
        }
        // Back substitution.
        let mut u = vec![Matrix3::zeros(); n];
        for j in (0..n).rev() {
            let mut r = self.rhs[j];
            if j + 1 < n {
                r -= self.upper[j] * u[j + 1];
            }
            u[j] = chol[j].solve(&r);
        }
        Some(u.iter().zip(&scale).map(|(x, s)| Matrix3::from_diagonal(s) * x).collect())
    }
}

impl MinSnap {
    /// The minimum-snap trajectory through `points` (world, m) at `times` (s, finite,
    /// strictly increasing, one per point); `rest`: zero velocity, acceleration and jerk at
    /// both ends (else the natural ends; see the module documentation).
    pub fn new(points: Vec<Vector3<f64>>, times: Vec<f64>, rest: bool) -> Result<Self> {
        check_points(&points, rest)?;
        check_times(&times, points.len())?;
        let n = points.len() - 1;
        let g = SMatrix::<f64, 8, 8>::from_fn(|a, b| SNAP_GRAM[a][b]);
        let minv = SMatrix::<f64, 8, 8>::from_fn(|a, b| TAYLOR_TO_MONOMIAL[a][b]);
        // Knot derivatives d[j] (rows: orders 1-3, columns: axes).
        let first = if rest { 1 } else { 0 };
        let unknown = if rest { n - 1 } else { n + 1 };
        let mut blocks = Blocks {
            diag: crate::alloc::try_filled("points (solver blocks)", unknown, Matrix3::zeros())?,
            upper: crate::alloc::try_filled("points (solver blocks)", unknown.saturating_sub(1), Matrix3::zeros())?,
            rhs: crate::alloc::try_filled("points (solver blocks)", unknown, Matrix3::zeros())?,
        };
        let h: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        for (i, &hi) in h.iter().enumerate() {
            // K = h⁻⁷ S G S, Hermite data order [x_i, d_i(3), x_{i+1}, d_{i+1}(3)].
            let sc = |a: usize| hi.powi((a % 4) as i32);
            let k = SMatrix::<f64, 8, 8>::from_fn(|a, b| g[(a, b)] * sc(a) * sc(b) / hi.powi(7));
            let sub = |r0: usize, c0: usize| Matrix3::from_fn(|a, b| k[(r0 + a, c0 + b)]);
            // Value couplings move to the right-hand side: −(K_dv x) per axis.
            let val = |r0: usize| Matrix3::from_fn(|a, ax| -(k[(r0 + a, 0)] * points[i][ax] + k[(r0 + a, 4)] * points[i + 1][ax]));
            let (left, right) = (i as isize - first as isize, i as isize + 1 - first as isize);
            let known = |j: isize| j >= 0 && (j as usize) < unknown;
            if known(left) {
                let l = left as usize;
                blocks.diag[l] += sub(1, 1);
                blocks.rhs[l] += val(1);
                if known(right) {
                    blocks.upper[l] += sub(1, 5);
                }
            }
            if known(right) {
                let r = right as usize;
                blocks.diag[r] += sub(5, 5);
                blocks.rhs[r] += val(5);
            }
        }
        let u = if unknown > 0 {
            blocks.solve().ok_or_else(|| {
                Error::invalid(
                    "times",
                    crate::error::fmt_vec(&times),
                    "segment durations the solver can handle (the snap system is not positive definite)",
                )
            })?
        } else {
            Vec::new()
        };
        let knot = |j: usize| -> Matrix3<f64> {
            match j.checked_sub(first) {
                Some(idx) if idx < unknown => u[idx],
                _ => Matrix3::zeros(),
            }
        };
        let mut segments = crate::alloc::try_with_capacity("points (segments)", n)?;
        for (i, &hi) in h.iter().enumerate() {
            let (d0, d1) = (knot(i), knot(i + 1));
            let coef = core::array::from_fn(|ax| {
                let mut c = SVector::<f64, 8>::zeros();
                c[0] = points[i][ax];
                c[4] = points[i + 1][ax];
                // Taylor data hᵏ x⁽ᵏ⁾ / k!.
                for k in 0..3 {
                    let s = hi.powi(k as i32 + 1) / falling(k + 1, k + 1);
                    c[1 + k] = d0[(k, ax)] * s;
                    c[5 + k] = d1[(k, ax)] * s;
                }
                let a = minv * c;
                core::array::from_fn(|j| a[j])
            });
            segments.push(Segment { start: times[i], inv_h: 1.0 / hi, coef });
        }
        let out = MinSnap { times, points, segments, rest };
        if out.segments.iter().any(|s| s.coef.iter().flatten().any(|c| !c.is_finite())) {
            return Err(Error::invalid("times", crate::error::fmt_vec(&out.times), "segment durations with a finite solution"));
        }
        Ok(out)
    }

    /// Time allocation from limits: the minimum-snap trajectory with `rest = true` through
    /// `points` (m), starting at t = 0, whose speed stays ≤ `max_speed` (m/s) and acceleration
    /// ≤ `max_acceleration` (m/s²).
    ///
    /// Rule: segment i gets the duration of a rest-to-rest trapezoidal (bang-coast-bang)
    /// profile over its length d_i, `d/v + v/a` if `d ≥ v²/a`, else `2 √(d/a)`; then all times
    /// are scaled by one factor λ so that the binding limit is met: λ = max(V/v, √(A/a)) with V,
    /// A upper bounds of the result's max speed and acceleration (the largest Bernstein
    /// coefficient of each segment's derivative, each segment cut into [`BOUND_PIECES`]
    /// pieces: the convex-hull property makes it ≥ the true max). The minimum-snap solution
    /// for times λt is x(t/λ), so speed scales by 1/λ and acceleration by 1/λ². Consecutive
    /// points must differ.
    pub fn through(points: Vec<Vector3<f64>>, max_speed: f64, max_acceleration: f64) -> Result<Self> {
        check_positive("max_speed", max_speed)?;
        check_positive("max_acceleration", max_acceleration)?;
        check_points(&points, true)?;
        let mut times = crate::alloc::try_with_capacity("points (times)", points.len())?;
        times.push(0.0);
        for (i, w) in points.windows(2).enumerate() {
            let d = (w[1] - w[0]).norm();
            if d <= 0.0 {
                return Err(Error::invalid(
                    format!("points[{}]", i + 1),
                    crate::error::fmt_vec(w[1].as_slice()),
                    "different from the point before it",
                ));
            }
            let (v, a) = (max_speed, max_acceleration);
            let dt = if d >= v * v / a { d / v + v / a } else { 2.0 * (d / a).sqrt() };
            times.push(times[i] + dt);
        }
        let mut traj = MinSnap::new(points.clone(), times.clone(), true)?;
        // At most a few passes: the first one is exact up to rounding.
        for _ in 0..4 {
            let lambda = (traj.bound(1) / max_speed).max((traj.bound(2) / max_acceleration).sqrt());
            if lambda <= 1.0 && lambda > 1.0 - 1e-9 {
                return Ok(traj);
            }
            let lambda = lambda * (1.0 + 1e-12);
            let scaled: Vec<f64> = traj.times.iter().map(|t| t * lambda).collect();
            check_finite("times", &scaled)?;
            traj = MinSnap::new(points.clone(), scaled, true)?;
        }
        Ok(traj)
    }

    /// An upper bound of `max_t |x⁽ᵏ⁾(t)|` (m/sᵏ, k ≤ 7) over the polynomial part: the
    /// largest norm of the Bernstein coefficients of x⁽ᵏ⁾ on each of [`BOUND_PIECES`]
    /// pieces of each segment (the curve lies in their convex hull).
    pub fn bound(&self, k: usize) -> f64 {
        let mut worst: f64 = 0.0;
        let deg = 7 - k.min(7);
        for seg in &self.segments {
            let hk = seg.inv_h.powi(k as i32);
            for piece in 0..BOUND_PIECES {
                let (u0, du) = (piece as f64 / BOUND_PIECES as f64, 1.0 / BOUND_PIECES as f64);
                // Taylor coefficients of x⁽ᵏ⁾(u0 + du σ) in σ, per axis.
                let mut taylor = [[0.0; 8]; 3];
                for (ax, t) in taylor.iter_mut().enumerate() {
                    for (m, tm) in t.iter_mut().enumerate().take(deg + 1) {
                        let dm = poly_derivative(&seg.coef[ax], k + m, u0);
                        *tm = dm * hk * du.powi(m as i32) / falling(m, m);
                    }
                }
                // Bernstein coefficients b_i = Σ_{m ≤ i} C(i, m)/C(deg, m) t_m.
                for i in 0..=deg {
                    let b = Vector3::from_fn(|ax, _| (0..=i).map(|m| binom(i, m) / binom(deg, m) * taylor[ax][m]).sum::<f64>());
                    worst = worst.max(b.norm());
                }
            }
        }
        worst
    }

    /// The waypoint times (s).
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The waypoints (world, m).
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    /// Whether the ends are at rest (zero derivatives 1-3).
    pub fn rest(&self) -> bool {
        self.rest
    }

    /// `t_n − t_0` (s): how long the trajectory moves.
    pub fn duration(&self) -> f64 {
        self.times[self.times.len() - 1] - self.times[0]
    }
}

fn binom(n: usize, k: usize) -> f64 {
    falling(n, k) / falling(k, k)
}

/// `p⁽ᵏ⁾(s)` of `p(s) = Σ_j c_j sʲ` (Horner; 0 for k > 7).
fn poly_derivative(c: &[f64; 8], k: usize, s: f64) -> f64 {
    (k..8).rev().fold(0.0, |acc, j| acc * s + c[j] * falling(j, k))
}

impl Trajectory for MinSnap {
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        let mut d = [Vector3::zeros(); 7];
        let n = self.times.len() - 1;
        if t.is_nan() {
            return [Vector3::repeat(f64::NAN); 7];
        }
        if t < self.times[0] {
            d[0] = self.points[0];
            return d;
        }
        if t >= self.times[n] {
            d[0] = self.points[n];
            return d;
        }
        let i = self.times.partition_point(|&x| x <= t).saturating_sub(1).min(n - 1);
        let seg = &self.segments[i];
        let s = (t - seg.start) * seg.inv_h;
        let mut scale = 1.0;
        for (k, dk) in d.iter_mut().enumerate() {
            *dk = Vector3::from_fn(|ax, _| poly_derivative(&seg.coef[ax], k, s)) * scale;
            scale *= seg.inv_h;
        }
        d
    }
}

#[cfg(test)]
mod tests {
    //! Continuity to order 6 at the knots (the solver's equations), interpolation, the rest
    //! conditions, the constant extension, time allocation and the errors.
    use super::*;
    use crate::test_support::rounding_bound;

    fn sample() -> (Vec<Vector3<f64>>, Vec<f64>) {
        let pts = vec![
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.4, 1.3),
            Vector3::new(1.8, 1.5, 1.1),
            Vector3::new(2.2, 2.6, 1.6),
            Vector3::new(3.0, 3.0, 1.0),
        ];
        (pts, vec![0.0, 1.7, 3.9, 5.2, 8.0])
    }

    /// Left and right limits of every derivative at every interior knot: per order k the
    /// jump, and two rounding scales: the size of the terms summed when evaluating x⁽ᵏ⁾ from
    /// the monomials (Σ |c_j| j!/(j−k)! / hᵏ), and for k = 4..6 the size of the terms of the
    /// solver's equation whose residual the jump is (Σ_b |K_ab| |c_b| over both segments, the
    /// row of x⁽⁷⁻ᵏ⁾ at the knot: the gradient of the snap energy in x⁽ᵐ⁾(t_j) is twice the
    /// jump of x⁽⁷⁻ᵐ⁾, and the solved equations are half that gradient).
    fn knot_jumps(m: &MinSnap) -> Vec<[(f64, f64, f64); 7]> {
        let g = SMatrix::<f64, 8, 8>::from_fn(|a, b| SNAP_GRAM[a][b]);
        let hermite = |seg: &Segment, ax: usize| -> [f64; 8] {
            core::array::from_fn(|b| poly_derivative(&seg.coef[ax], b % 4, (b / 4) as f64) * seg.inv_h.powi((b % 4) as i32))
        };
        let row_size = |seg: &Segment, ax: usize, row: usize| -> f64 {
            let h = 1.0 / seg.inv_h;
            let c = hermite(seg, ax);
            (0..8).map(|b| (g[(row, b)] * h.powi((row % 4 + b % 4) as i32) / h.powi(7) * c[b]).abs()).sum()
        };
        // Σ_j j!/(j−k)! Σ_b |M⁻¹_jb| |c̃_b| / hᵏ: the terms of x⁽ᵏ⁾ through the Taylor data c̃.
        let eval_size = |seg: &Segment, ax: usize, k: usize| -> f64 {
            let h = 1.0 / seg.inv_h;
            let c = hermite(seg, ax);
            let ct: [f64; 8] = core::array::from_fn(|b| c[b] * h.powi((b % 4) as i32) / falling(b % 4, b % 4));
            let coef_size = |j: usize| (0..8).map(|b| (TAYLOR_TO_MONOMIAL[j][b] * ct[b]).abs()).sum::<f64>();
            (k..8).map(|j| falling(j, k) * coef_size(j)).sum::<f64>() * seg.inv_h.powi(k as i32)
        };
        (1..m.segments.len())
            .map(|i| {
                let (l, r) = (&m.segments[i - 1], &m.segments[i]);
                core::array::from_fn(|k| {
                    let (mut jump, mut size, mut res): (f64, f64, f64) = (0.0, 0.0, 0.0);
                    for ax in 0..3 {
                        let left = poly_derivative(&l.coef[ax], k, 1.0) * l.inv_h.powi(k as i32);
                        let right = poly_derivative(&r.coef[ax], k, 0.0) * r.inv_h.powi(k as i32);
                        jump = jump.max((left - right).abs());
                        size = size.max(eval_size(l, ax, k)).max(eval_size(r, ax, k));
                        if k >= 4 {
                            let m = 7 - k;
                            res = res.max(row_size(l, ax, 4 + m) + row_size(r, ax, m));
                        }
                    }
                    (jump, size, res)
                })
            })
            .collect()
    }

    #[test]
    fn the_constant_matrices_are_the_hermite_map_and_the_snap_gram() {
        // TAYLOR_TO_MONOMIAL inverts the map from monomials to Taylor data (binomials): exact.
        let taylor =
            SMatrix::<f64, 8, 8>::from_fn(|r, j| if r < 4 { binom(j, r) * if j == r { 1.0 } else { 0.0 } } else { binom(j, r - 4) });
        let inv = SMatrix::<f64, 8, 8>::from_fn(|a, b| TAYLOR_TO_MONOMIAL[a][b]);
        assert_eq!(taylor * inv, SMatrix::<f64, 8, 8>::identity());
        // G = M⁻ᵀ Q M⁻¹ with M⁻¹ = T⁻¹ diag(1/k!): 64-term sums of products of ≤ 10⁵-sized terms.
        let minv = inv * SMatrix::<f64, 8, 8>::from_fn(|a, b| if a == b { 1.0 / falling(a % 4, a % 4) } else { 0.0 });
        let q = SMatrix::<f64, 8, 8>::from_fn(|i, j| if i < 4 || j < 4 { 0.0 } else { falling(i, 4) * falling(j, 4) / (i + j - 7) as f64 });
        let g = minv.transpose() * q * minv;
        for a in 0..8 {
            for b in 0..8 {
                assert!((g[(a, b)] - SNAP_GRAM[a][b]).abs() <= rounding_bound(128.0, 1e7, 2.0), "G[{a}][{b}] = {}", g[(a, b)]);
            }
        }
    }

    #[test]
    fn every_derivative_to_order_6_is_continuous_at_the_knots() {
        let (pts, times) = sample();
        let uneven = vec![0.0, 0.2, 3.9, 4.0, 9.0];
        for (times, rest) in [(&times, true), (&times, false), (&uneven, true), (&uneven, false)] {
            let m = MinSnap::new(pts.clone(), times.clone(), rest).unwrap();
            for (knot, jumps) in knot_jumps(&m).iter().enumerate() {
                for (k, &(jump, size, res)) in jumps.iter().enumerate() {
                    // Evaluation: Taylor data (2 ops), M⁻¹ (8-term sums), Horner (8): 18 ops on
                    // `size`, both sides. Orders 4-6 also carry the residual of the solve:
                    // K (4 ops) and its 8-term rows, the Jacobi scaling (2) and the block
                    // elimination (3×3 Cholesky solves and Schur updates with ≤ 2 neighbours: 27).
                    let mut tol = rounding_bound(18.0, size, 2.0);
                    if k >= 4 {
                        tol += rounding_bound(41.0, res, 2.0);
                    }
                    assert!(jump <= tol, "rest={rest} knot {knot} order {k}: jump {jump:e} > {tol:e}");
                }
            }
            // The 7th derivative does jump (else the spline would be one polynomial).
            for w in m.segments.windows(2) {
                let x7 = |seg: &Segment| Vector3::from_fn(|ax, _| seg.coef[ax][7] * 5040.0 * seg.inv_h.powi(7));
                assert!((x7(&w[0]) - x7(&w[1])).norm() > 1e-3 * x7(&w[0]).norm(), "{} {}", x7(&w[0]), x7(&w[1]));
            }
        }
    }

    #[test]
    fn interpolates_rests_and_extends_as_constants() {
        let (pts, times) = sample();
        let m = MinSnap::new(pts.clone(), times.clone(), true).unwrap();
        for (p, &t) in pts.iter().zip(&times) {
            let d = m.derivatives(t);
            // At the knots the value is c_0 (s = 0) = the point exactly, or past the end the constant.
            assert!((d[0] - p).norm() <= rounding_bound(1.0, p.norm(), 1.0), "{t}: {} vs {p}", d[0]);
        }
        for t in [times[0], times[4]] {
            // Left limit at the end and value at the start: derivatives 1-3 zero to rounding.
            let d = if t == times[0] { m.derivatives(t) } else { m.derivatives(t - 1e-12) };
            for k in 1..4 {
                assert!(d[k].norm() < 1e-9, "order {k} at {t}: {}", d[k]);
            }
            assert!(d[4].norm() > 1e-3, "the snap at the ends is free (nonzero here)");
        }
        for t in [-5.0, times[4], 100.0] {
            let d = m.derivatives(t);
            let want = if t < 0.0 { pts[0] } else { pts[4] };
            assert_eq!(d[0], want);
            assert!(d[1..].iter().all(|v| *v == Vector3::zeros()));
        }
        assert_eq!(m.period(), None);
        assert_eq!(m.duration(), 8.0);
    }

    #[test]
    fn natural_ends_have_zero_snap_crackle_pop() {
        let (pts, times) = sample();
        let m = MinSnap::new(pts, times, false).unwrap();
        let (d0, d1) = (m.derivatives(0.0), m.derivatives(8.0 - 1e-13));
        for k in 4..7 {
            assert!(d0[k].norm() < 1e-8 && d1[k].norm() < 1e-6, "order {k}: {} {}", d0[k], d1[k]);
        }
        assert!(d0[1].norm() > 1e-2);
    }

    #[test]
    fn two_points_rest_to_rest_is_the_degree_7_smoothstep() {
        // 0 → 1 in T: x = 35 s⁴ − 84 s⁵ + 70 s⁶ − 20 s⁷.
        let m = MinSnap::new(vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)], vec![1.0, 3.0], true).unwrap();
        let want = [0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0];
        for (c, w) in m.segments[0].coef[0].iter().zip(want) {
            assert!((c - w).abs() <= rounding_bound(16.0, 84.0, 2.0), "{c} vs {w}");
        }
    }

    #[test]
    fn time_allocation_meets_the_limits() {
        let (pts, _) = sample();
        for (v, a) in [(0.8, 0.5), (2.0, 0.3), (0.3, 4.0)] {
            let m = MinSnap::through(pts.clone(), v, a).unwrap();
            let (vb, ab) = (m.bound(1), m.bound(2));
            assert!(vb <= v && ab <= a, "bounds {vb} {ab} vs {v} {a}");
            assert!(vb > v * (1.0 - 1e-9) || ab > a * (1.0 - 1e-9), "the binding limit is met");
            // The bound is ≥ the sampled maximum.
            let (mut vs, mut as_): (f64, f64) = (0.0, 0.0);
            for i in 0..=4000 {
                let d = m.derivatives(m.duration() * i as f64 / 4000.0);
                vs = vs.max(d[1].norm());
                as_ = as_.max(d[2].norm());
            }
            assert!(vs <= vb && as_ <= ab && (vs > 0.9 * vb || as_ > 0.9 * ab), "{vs} {vb} {as_} {ab}");
        }
    }

    #[test]
    fn bad_input_names_the_field() {
        let (pts, times) = sample();
        let err = |r: Result<MinSnap>| r.unwrap_err().to_string();
        assert!(err(MinSnap::new(pts[..1].to_vec(), vec![0.0], true)).starts_with("points must be at least 2 points"));
        assert!(err(MinSnap::new(pts[..3].to_vec(), times[..3].to_vec(), false)).contains("at least 4 points with rest=False"));
        assert!(err(MinSnap::new(pts.clone(), times[..4].to_vec(), true)).starts_with("times must be one per point (5)"));
        let mut t = times.clone();
        t[2] = t[1];
        assert!(err(MinSnap::new(pts.clone(), t, true)).starts_with("times[2] must be strictly increasing"));
        let mut t = times.clone();
        t[3] = f64::NAN;
        assert!(err(MinSnap::new(pts.clone(), t, true)).starts_with("times[3] must be finite"));
        let mut p = pts.clone();
        p[1].y = f64::INFINITY;
        assert!(err(MinSnap::new(p, times, true)).starts_with("points[1][1] must be finite"));
        assert!(err(MinSnap::through(pts.clone(), 0.0, 1.0)).starts_with("max_speed must be finite and > 0"));
        assert!(err(MinSnap::through(pts.clone(), 1.0, f64::NAN)).starts_with("max_acceleration must be finite and > 0"));
        let mut p = pts;
        p[2] = p[1];
        assert!(err(MinSnap::through(p, 1.0, 1.0)).starts_with("points[2] must be different from the point before it"));
    }
}

//! Minimum-derivative load trajectories through waypoints: the path `x_L^d(t)` through the
//! given points at the given times minimising `∫ |x⁽ᵏ⁾|² dt`, per world axis, with `k =
//! order` ∈ 4..=7 (4: minimum snap, the default; 7: the smallest order whose rest ends are
//! C⁶, which the exact flat map needs).
//!
//! ## Formulation
//! The minimiser over functions with square-integrable k-th derivative is piecewise of
//! degree 2k−1 (Euler-Lagrange `x⁽²ᵏ⁾ = 0` between the knots) and continuous up to the
//! (2k−2)-th derivative at every interior waypoint (only `x⁽²ᵏ⁻¹⁾` jumps there). Each segment
//! `[t_i, t_{i+1}]`, `h_i = t_{i+1} − t_i`, is written in Hermite form: its value and first
//! k−1 derivatives at both ends fix its 2k coefficients. The energy is then a quadratic form
//! in the unknown knot derivatives `u_j = (x⁽¹⁾, …, x⁽ᵏ⁻¹⁾)(t_j)`: segment i contributes
//! `h_i^(1−2k) cᵀ S G S c`, `c` its Hermite data, `S = diag(hʳ)` (r the derivative order of
//! each entry) and `G` the 2k×2k Gram matrix of the k-th derivatives of the Hermite basis on
//! `[0, 1]` (computed exactly in integer arithmetic, then rounded once). Setting its gradient
//! to zero gives one symmetric positive definite **block-tridiagonal** system with
//! (k−1)×(k−1) blocks (shared by the three axes: three right-hand sides), solved by block
//! Cholesky (block Thomas) after a symmetric diagonal scaling. Its equations are exactly the
//! continuity of x⁽ᵏ⁾ … x⁽²ᵏ⁻²⁾ at the knots.
//!
//! ## Ends
//! `rest = true`: the derivatives 1..k−1 are zero at both ends; x⁽ᵏ⁾ there is what the
//! optimum gives (in general nonzero). `rest = false`: the natural conditions of the free
//! problem, `x⁽ᵏ⁾ = … = x⁽²ᵏ⁻²⁾ = 0` at the ends (needs ≥ k waypoints: through fewer points a
//! polynomial of degree k−1 has zero energy and the minimiser is not unique).
//!
//! Before the first and after the last time the trajectory is constant (the first / last
//! point, every derivative zero); `[t_0, t_n)` is the polynomial part (right-continuous at the
//! knots). With `rest = true` the whole path is therefore C^(k−1) at the two ends and
//! C^(2k−2) inside; with `rest = false` only C⁰ at the ends. The flat map needs x⁽⁶⁾ (Ω̇_d),
//! and its thrust direction `b3_d` (R_d) and thrust depend on x⁽⁴⁾ through `q̈_d`: with the
//! default k = 4 the snap steps at the two ends, so R_d and the thrust jump there and no
//! controller can track the reference exactly across them. `order = 7` ("minimum pop⁺",
//! degree 13) makes the rest ends C⁶: every derivative the flat map uses is continuous
//! everywhere. The rest ends are what [`Trajectory::rest_interval`] reports (`rest = true`
//! only; with `rest = false` the velocity jumps at the ends: not at rest outside, refused by
//! the exact variant).
//!
//! World frame, z up; positions in m, times in s, the k-th derivative in m/sᵏ.
use crate::error::{check_finite, check_positive, Error, Result};
use crate::trajectory::Trajectory;
use nalgebra::{SMatrix, SVector, Vector3};

/// Most waypoints a [`MinSnap`] accepts.
pub const MAX_POINTS: usize = 1_000_000;

/// Pieces each segment is cut into for the speed/acceleration bound of [`MinSnap::through`].
pub const BOUND_PIECES: usize = 16;

/// The orders `k` of the minimised derivative [`MinSnap`] accepts (4: snap, … 7).
pub const ORDERS: core::ops::RangeInclusive<usize> = 4..=7;

/// Most polynomial coefficients per segment (2 × the largest order).
const MAX_COEF: usize = 14;

/// One polynomial segment: `x(t_i + h s) = Σ_j coef[axis][j] sʲ`, `s ∈ [0, 1]` (the
/// entries past 2k are zero).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Segment {
    start: f64,
    inv_h: f64,
    coef: [[f64; MAX_COEF]; 3],
}

/// The minimum-derivative trajectory through waypoints (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct MinSnap {
    times: Vec<f64>,
    points: Vec<Vector3<f64>>,
    segments: Vec<Segment>,
    rest: bool,
    order: usize,
}

/// `j!/(j−k)!` (0 when k > j).
fn falling(j: usize, k: usize) -> f64 {
    if k > j {
        0.0
    } else {
        ((j - k + 1)..=j).map(|v| v as f64).product()
    }
}

fn falling_int(j: usize, k: usize) -> i128 {
    if k > j {
        0
    } else {
        ((j - k + 1)..=j).map(|v| v as i128).product()
    }
}

fn gcd(a: i128, b: i128) -> i128 {
    if b == 0 {
        a.abs()
    } else {
        gcd(b, a % b)
    }
}

/// The map from the Taylor data `[p(0), p'(0), p''(0)/2, …, p⁽ᵏ⁻¹⁾(0)/(k−1)!]` then the same
/// at s = 1 to the monomial coefficients of the degree-(2k−1) polynomial on `[0, 1]`, as
/// integers (it is integral: the two-point Taylor basis has binomial coefficients).
/// `T = [[I, 0], [C1, C2]]` (rows at s = 1: `binom(j, r)`), `T⁻¹ = [[I, 0], [−C2⁻¹C1, C2⁻¹]]`;
/// `C2⁻¹` by Gauss-Jordan elimination in exact rational (i128) arithmetic.
fn taylor_to_monomial(k: usize) -> Vec<Vec<i128>> {
    let n = 2 * k;
    let binom = |j: usize, r: usize| falling_int(j, r) / falling_int(r, r);
    // [C2 | I] as fractions num/den, reduced row by row.
    let mut a: Vec<Vec<(i128, i128)>> =
        (0..k).map(|r| (0..2 * k).map(|c| (if c < k { binom(k + c, r) } else { i128::from(c - k == r) }, 1)).collect()).collect();
    let sub = |x: (i128, i128), f: (i128, i128), y: (i128, i128)| {
        let (num, den) = (x.0 * f.1 * y.1 - f.0 * y.0 * x.1, x.1 * f.1 * y.1);
        let g = gcd(num, den).max(1);
        (num / g * den.signum(), den.abs() / g)
    };
    for col in 0..k {
        let piv = (col..k).find(|&r| a[r][col].0 != 0).expect("C2 is invertible");
        a.swap(col, piv);
        let p = a[col][col];
        for c in 0..2 * k {
            let x = a[col][c];
            let (num, den) = (x.0 * p.1, x.1 * p.0);
            let g = gcd(num, den).max(1);
            a[col][c] = (num / g * den.signum(), den.abs() / g);
        }
        for r in 0..k {
            if r != col && a[r][col].0 != 0 {
                let f = a[r][col];
                for c in 0..2 * k {
                    a[r][c] = sub(a[r][c], f, a[col][c]);
                }
            }
        }
    }
    let c2inv: Vec<Vec<i128>> = (0..k)
        .map(|r| {
            (0..k)
                .map(|c| {
                    let (num, den) = a[r][k + c];
                    assert_eq!(den, 1, "the two-point Taylor basis is integral");
                    num
                })
                .collect()
        })
        .collect();
    let mut t = vec![vec![0i128; n]; n];
    for (i, row) in t.iter_mut().enumerate().take(k) {
        row[i] = 1;
    }
    for m in 0..k {
        for c in 0..k {
            t[k + m][k + c] = c2inv[m][c];
            // −(C2⁻¹ C1)[m][c], C1[r][c] = binom(c, r) (the low monomials at s = 1).
            t[k + m][c] = -(0..k).map(|r| c2inv[m][r] * binom(c, r)).sum::<i128>();
        }
    }
    t
}

/// `G`: `∫₀¹ (p⁽ᵏ⁾)² ds = cᵀ G c` for the Hermite data `c = [p, p', …, p⁽ᵏ⁻¹⁾]` at s = 0
/// then at s = 1, exactly as integers over a common denominator, then one rounding per entry:
/// `G = D T⁻ᵀ Q T⁻¹ D`, `Q_ij = (i)_k (j)_k / (i + j − 2k + 1)`, `D = diag(1/r!)`.
fn gram(k: usize) -> Vec<Vec<f64>> {
    let n = 2 * k;
    let t = taylor_to_monomial(k);
    let lcm = (1..2 * k as i128).fold(1i128, |l, v| l / gcd(l, v) * v);
    let q = |i: usize, j: usize| falling_int(i, k) * falling_int(j, k) * (lcm / (i + j + 1 - 2 * k) as i128);
    let fact = |a: usize| falling_int(a % k, a % k);
    (0..n)
        .map(|a| {
            (0..n)
                .map(|b| {
                    let num: i128 = (k..n).flat_map(|i| (k..n).map(move |j| (i, j))).map(|(i, j)| t[i][a] * t[j][b] * q(i, j)).sum();
                    let den = lcm * fact(a) * fact(b);
                    let g = gcd(num, den).max(1);
                    (num / g) as f64 / (den / g) as f64
                })
                .collect()
        })
        .collect()
}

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

fn check_order(order: usize) -> Result<()> {
    if !ORDERS.contains(&order) {
        return Err(Error::invalid("order", order, "4, 5, 6 or 7 (the order of the minimised derivative: 4 snap, 7 for C⁶ rest ends)"));
    }
    Ok(())
}

fn check_points(points: &[Vector3<f64>], rest: bool, order: usize) -> Result<()> {
    let need = if rest { 2 } else { order };
    if points.len() < need || points.len() > MAX_POINTS {
        let why = if rest {
            "at least 2 points".to_string()
        } else {
            format!("at least {order} points with rest=False and order={order} (fewer: the minimiser is not unique)")
        };
        return Err(Error::invalid("points", format!("{} points", points.len()), format!("{why}, at most {MAX_POINTS}")));
    }
    for (i, p) in points.iter().enumerate() {
        check_finite(&format!("points[{i}]"), p.as_slice())?;
    }
    Ok(())
}

/// The block-tridiagonal system: `diag[j] u_j + upper[j] u_{j+1} + upper[j-1]ᵀ u_{j-1} = rhs[j]`
/// (B×B blocks, B = k − 1; the columns of `rhs` and `u` are the three axes).
struct Blocks<const B: usize> {
    diag: Vec<SMatrix<f64, B, B>>,
    upper: Vec<SMatrix<f64, B, B>>,
    rhs: Vec<SMatrix<f64, B, 3>>,
}

impl<const B: usize> Blocks<B> {
    /// Block Cholesky (block Thomas) on the symmetrically scaled system; `None` if a pivot
    /// block is not positive definite.
    fn solve(mut self) -> Option<Vec<SMatrix<f64, B, 3>>> {
        let n = self.diag.len();
        // Jacobi scaling D^{-1/2} H D^{-1/2}: the unknowns have units m/s, m/s², …
        let scale: Vec<SVector<f64, B>> = self.diag.iter().map(|d| SVector::from_fn(|i, _| 1.0 / d[(i, i)].sqrt())).collect();
        for j in 0..n {
            let s = SMatrix::<f64, B, B>::from_diagonal(&scale[j]);
            self.diag[j] = s * self.diag[j] * s;
            self.rhs[j] = s * self.rhs[j];
            if j + 1 < n {
                self.upper[j] = s * self.upper[j] * SMatrix::<f64, B, B>::from_diagonal(&scale[j + 1]);
            }
        }
        // Forward: Schur complements S_j = A_j − B_{j−1}ᵀ S_{j−1}⁻¹ B_{j−1}.
        let mut chol: Vec<nalgebra::Cholesky<f64, nalgebra::Const<B>>> = Vec::with_capacity(n);
        for j in 0..n {
            if j > 0 {
                let c = &chol[j - 1];
                let b = self.upper[j - 1];
                self.diag[j] -= b.transpose() * c.solve(&b);
                let y = self.rhs[j - 1];
                self.rhs[j] -= b.transpose() * c.solve(&y);
            }
            chol.push(self.diag[j].cholesky()?);
        }
        // Back substitution.
        let mut u = vec![SMatrix::<f64, B, 3>::zeros(); n];
        for j in (0..n).rev() {
            let mut r = self.rhs[j];
            if j + 1 < n {
                r -= self.upper[j] * u[j + 1];
            }
            u[j] = chol[j].solve(&r);
        }
        Some(u.iter().zip(&scale).map(|(x, s)| SMatrix::<f64, B, B>::from_diagonal(s) * x).collect())
    }
}

/// The segments' coefficients for order k = B + 1 (N = 2k coefficients).
fn build<const B: usize, const N: usize>(points: &[Vector3<f64>], times: &[f64], rest: bool) -> Result<Vec<Segment>> {
    let k = B + 1;
    let n = points.len() - 1;
    let (gv, tv) = (gram(k), taylor_to_monomial(k));
    let g = SMatrix::<f64, N, N>::from_fn(|a, b| gv[a][b]);
    let minv = SMatrix::<f64, N, N>::from_fn(|a, b| tv[a][b] as f64);
    let first = if rest { 1 } else { 0 };
    let unknown = if rest { n - 1 } else { n + 1 };
    let mut blocks = Blocks::<B> {
        diag: crate::alloc::try_filled("points (solver blocks)", unknown, SMatrix::zeros())?,
        upper: crate::alloc::try_filled("points (solver blocks)", unknown.saturating_sub(1), SMatrix::zeros())?,
        rhs: crate::alloc::try_filled("points (solver blocks)", unknown, SMatrix::zeros())?,
    };
    let h: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    for (i, &hi) in h.iter().enumerate() {
        // K = h^(1−2k) S G S, Hermite data order [x_i, d_i(k−1), x_{i+1}, d_{i+1}(k−1)].
        let sc = |a: usize| hi.powi((a % k) as i32);
        let kk = SMatrix::<f64, N, N>::from_fn(|a, b| g[(a, b)] * sc(a) * sc(b) / hi.powi(2 * k as i32 - 1));
        let sub = |r0: usize, c0: usize| SMatrix::<f64, B, B>::from_fn(|a, b| kk[(r0 + a, c0 + b)]);
        // Value couplings move to the right-hand side: −(K_dv x) per axis.
        let val =
            |r0: usize| SMatrix::<f64, B, 3>::from_fn(|a, ax| -(kk[(r0 + a, 0)] * points[i][ax] + kk[(r0 + a, k)] * points[i + 1][ax]));
        let (left, right) = (i as isize - first as isize, i as isize + 1 - first as isize);
        let known = |j: isize| j >= 0 && (j as usize) < unknown;
        if known(left) {
            let l = left as usize;
            blocks.diag[l] += sub(1, 1);
            blocks.rhs[l] += val(1);
            if known(right) {
                blocks.upper[l] += sub(1, k + 1);
            }
        }
        if known(right) {
            let r = right as usize;
            blocks.diag[r] += sub(k + 1, k + 1);
            blocks.rhs[r] += val(k + 1);
        }
    }
    let u = if unknown > 0 {
        blocks.solve().ok_or_else(|| {
            Error::invalid(
                "times",
                crate::error::fmt_vec(times),
                "segment durations the solver can handle (the energy system is not positive definite)",
            )
        })?
    } else {
        Vec::new()
    };
    let knot = |j: usize| -> SMatrix<f64, B, 3> {
        match j.checked_sub(first) {
            Some(idx) if idx < unknown => u[idx],
            _ => SMatrix::zeros(),
        }
    };
    let mut segments = crate::alloc::try_with_capacity("points (segments)", n)?;
    for (i, &hi) in h.iter().enumerate() {
        let (d0, d1) = (knot(i), knot(i + 1));
        let coef = core::array::from_fn(|ax| {
            let mut c = SVector::<f64, N>::zeros();
            c[0] = points[i][ax];
            c[k] = points[i + 1][ax];
            // Taylor data hʳ x⁽ʳ⁾ / r!.
            for r in 0..B {
                let s = hi.powi(r as i32 + 1) / falling(r + 1, r + 1);
                c[1 + r] = d0[(r, ax)] * s;
                c[k + 1 + r] = d1[(r, ax)] * s;
            }
            let a = minv * c;
            core::array::from_fn(|j| if j < N { a[j] } else { 0.0 })
        });
        segments.push(Segment { start: times[i], inv_h: 1.0 / hi, coef });
    }
    Ok(segments)
}

impl MinSnap {
    /// The minimum-snap trajectory (`order = 4`) through `points` (world, m) at `times` (s,
    /// finite, strictly increasing, one per point); `rest`: zero velocity, acceleration and
    /// jerk at both ends (else the natural ends; see the module documentation).
    pub fn new(points: Vec<Vector3<f64>>, times: Vec<f64>, rest: bool) -> Result<Self> {
        Self::with_order(points, times, rest, 4)
    }

    /// The trajectory through `points` (world, m) at `times` (s) minimising `∫ |x⁽ᵏ⁾|² dt`,
    /// `k = order` ∈ [`ORDERS`]; `rest`: derivatives 1..k−1 zero at both ends (`order = 7`:
    /// C⁶ rest ends, see the module documentation).
    pub fn with_order(points: Vec<Vector3<f64>>, times: Vec<f64>, rest: bool, order: usize) -> Result<Self> {
        check_order(order)?;
        check_points(&points, rest, order)?;
        check_times(&times, points.len())?;
        let segments = build_order(&points, &times, rest, order)?;
        let out = MinSnap { times, points, segments, rest, order };
        if !finite(&out.segments) {
            // The solution is linear in the points: if the scaled points solve finitely, their
            // size overflowed, else the durations did.
            let scale = out.points.iter().map(|p| p.amax()).fold(0.0, f64::max);
            let unit: Vec<Vector3<f64>> = out.points.iter().map(|p| p / scale).collect();
            if scale > 1.0 && finite(&build_order(&unit, &out.times, rest, order)?) {
                let what = "waypoints small enough that the solution stays finite (scale them)";
                return Err(Error::invalid("points", format!("values up to {}", crate::error::fmt_real(scale)), what));
            }
            return Err(Error::invalid("times", crate::error::fmt_vec(&out.times), "segment durations with a finite solution"));
        }
        Ok(out)
    }

    /// Time allocation from limits: the minimum-snap trajectory with `rest = true` through
    /// `points` (m), starting at t = 0, whose speed stays ≤ `max_speed` (m/s) and acceleration
    /// ≤ `max_acceleration` (m/s²); [`MinSnap::through_order`] with order 4.
    pub fn through(points: Vec<Vector3<f64>>, max_speed: f64, max_acceleration: f64) -> Result<Self> {
        Self::through_order(points, max_speed, max_acceleration, 4)
    }

    /// Time allocation from limits for the order-`order` trajectory with `rest = true`.
    ///
    /// Rule: segment i gets the duration of a rest-to-rest trapezoidal (bang-coast-bang)
    /// profile over its length d_i, `d/v + v/a` if `d ≥ v²/a`, else `2 √(d/a)`; then all times
    /// are scaled by one factor λ so that the binding limit is met: λ = max(V/v, √(A/a)) with V,
    /// A upper bounds of the result's max speed and acceleration (the largest Bernstein
    /// coefficient of each segment's derivative, each segment cut into [`BOUND_PIECES`]
    /// pieces: the convex-hull property makes it ≥ the true max). The minimiser for times λt
    /// is x(t/λ), so speed scales by 1/λ and acceleration by 1/λ². Consecutive points must
    /// differ.
    pub fn through_order(points: Vec<Vector3<f64>>, max_speed: f64, max_acceleration: f64, order: usize) -> Result<Self> {
        check_positive("max_speed", max_speed)?;
        check_positive("max_acceleration", max_acceleration)?;
        check_order(order)?;
        check_points(&points, true, order)?;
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
        let mut traj = MinSnap::with_order(points.clone(), times.clone(), true, order)?;
        // At most a few passes: the first one is exact up to rounding.
        for _ in 0..4 {
            let lambda = (traj.bound(1) / max_speed).max((traj.bound(2) / max_acceleration).sqrt());
            if lambda <= 1.0 && lambda > 1.0 - 1e-9 {
                return Ok(traj);
            }
            let lambda = lambda * (1.0 + 1e-12);
            let scaled: Vec<f64> = traj.times.iter().map(|t| t * lambda).collect();
            check_finite("times", &scaled)?;
            traj = MinSnap::with_order(points.clone(), scaled, true, order)?;
        }
        Ok(traj)
    }

    /// An upper bound of `max_t |x⁽ᵏ⁾(t)|` (m/sᵏ, k ≤ 2·order − 1) over the polynomial part:
    /// the largest norm of the Bernstein coefficients of x⁽ᵏ⁾ on each of [`BOUND_PIECES`]
    /// pieces of each segment (the curve lies in their convex hull).
    pub fn bound(&self, k: usize) -> f64 {
        let mut worst: f64 = 0.0;
        let top = 2 * self.order - 1;
        let deg = top - k.min(top);
        for seg in &self.segments {
            let hk = seg.inv_h.powi(k as i32);
            for piece in 0..BOUND_PIECES {
                let (u0, du) = (piece as f64 / BOUND_PIECES as f64, 1.0 / BOUND_PIECES as f64);
                // Taylor coefficients of x⁽ᵏ⁾(u0 + du σ) in σ, per axis.
                let mut taylor = [[0.0; MAX_COEF]; 3];
                for (ax, t) in taylor.iter_mut().enumerate() {
                    for (m, tm) in t.iter_mut().enumerate().take(deg + 1) {
                        let dm = poly_derivative(&seg.coef[ax], 2 * self.order, k + m, u0);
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

    /// Whether the ends are at rest (zero derivatives 1..order−1).
    pub fn rest(&self) -> bool {
        self.rest
    }

    /// The order k of the minimised derivative (4: snap).
    pub fn order(&self) -> usize {
        self.order
    }

    /// `t_n − t_0` (s): how long the trajectory moves.
    pub fn duration(&self) -> f64 {
        self.times[self.times.len() - 1] - self.times[0]
    }
}

fn binom(n: usize, k: usize) -> f64 {
    falling(n, k) / falling(k, k)
}

/// `p⁽ᵏ⁾(s)` of `p(s) = Σ_{j < ncoef} c_j sʲ` (Horner; 0 for k ≥ ncoef).
fn poly_derivative(c: &[f64; MAX_COEF], ncoef: usize, k: usize, s: f64) -> f64 {
    (k..ncoef).rev().fold(0.0, |acc, j| acc * s + c[j] * falling(j, k))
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
        let ncoef = 2 * self.order;
        for (k, dk) in d.iter_mut().enumerate() {
            *dk = Vector3::from_fn(|ax, _| poly_derivative(&seg.coef[ax], ncoef, k, s)) * scale;
            scale *= seg.inv_h;
        }
        d
    }

    /// `Some((t_0, t_n))` with `rest = true` (constant outside, every derivative zero);
    /// `None` with `rest = false` (the velocity jumps to zero at the ends).
    fn rest_interval(&self) -> Option<(f64, f64)> {
        self.rest.then(|| (self.times[0], self.times[self.times.len() - 1]))
    }

    fn exact_refusal(&self) -> Option<String> {
        (!self.rest).then(|| {
            "MinSnap(rest=False): its velocity jumps to zero at times[0] and times[-1], so it is neither periodic nor at rest \
             outside a finite interval; use rest=True (order=7 for C⁶ rest ends)"
                .to_string()
        })
    }
}

/// The segments of the order-`order` trajectory (see [`MinSnap::with_order`]).
fn build_order(points: &[Vector3<f64>], times: &[f64], rest: bool, order: usize) -> Result<Vec<Segment>> {
    match order {
        4 => build::<3, 8>(points, times, rest),
        5 => build::<4, 10>(points, times, rest),
        6 => build::<5, 12>(points, times, rest),
        _ => build::<6, 14>(points, times, rest),
    }
}

/// Whether every coefficient is finite.
fn finite(segments: &[Segment]) -> bool {
    segments.iter().all(|s| s.coef.iter().flatten().all(|c| c.is_finite()))
}

#[cfg(test)]
mod tests {
    //! Continuity to order 6 at the knots (the solver's equations), interpolation, the rest
    //! conditions, the constant extension, time allocation and the errors.
    use super::*;
    use crate::test_support::rounding_bound;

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
            core::array::from_fn(|b| poly_derivative(&seg.coef[ax], 8, b % 4, (b / 4) as f64) * seg.inv_h.powi((b % 4) as i32))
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
                        let left = poly_derivative(&l.coef[ax], 8, k, 1.0) * l.inv_h.powi(k as i32);
                        let right = poly_derivative(&r.coef[ax], 8, k, 0.0) * r.inv_h.powi(k as i32);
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
    fn the_exact_matrices_reproduce_the_order_4_constants_and_invert_the_taylor_map() {
        // Order 4: bit for bit the tables checked above (integers, one exact rounding each).
        let (g, t) = (gram(4), taylor_to_monomial(4));
        for a in 0..8 {
            for b in 0..8 {
                assert_eq!(g[a][b], SNAP_GRAM[a][b], "G[{a}][{b}]");
                assert_eq!(t[a][b] as f64, TAYLOR_TO_MONOMIAL[a][b], "T[{a}][{b}]");
            }
        }
        for k in 5..=7 {
            let n = 2 * k;
            let t = taylor_to_monomial(k);
            // T⁻¹ · T = I in integers (T: rows at s = 0 the identity, at s = 1 binomials).
            let tm = |r: usize, j: usize| -> i128 {
                if r < k {
                    i128::from(r == j)
                } else {
                    falling_int(j, r - k) / falling_int(r - k, r - k)
                }
            };
            for a in 0..n {
                for b in 0..n {
                    assert_eq!((0..n).map(|j| t[a][j] * tm(j, b)).sum::<i128>(), i128::from(a == b), "k={k} ({a},{b})");
                }
            }
            // G against the f64 product M⁻ᵀ Q M⁻¹ (N²-term sums of terms ≤ max |.|).
            let g = gram(k);
            let minv = |j: usize, b: usize| t[j][b] as f64 / falling(b % k, b % k);
            let q = |i: usize, j: usize| if i < k || j < k { 0.0 } else { falling(i, k) * falling(j, k) / (i + j + 1 - 2 * k) as f64 };
            for a in 0..n {
                for b in 0..n {
                    let terms = (0..n).flat_map(|i| (0..n).map(move |j| (i, j))).map(|(i, j)| minv(i, a) * q(i, j) * minv(j, b));
                    let (sum, size) = terms.fold((0.0, 0.0), |(s, m): (f64, f64), v| (s + v, m + v.abs()));
                    assert!(
                        (sum - g[a][b]).abs() <= rounding_bound((n * n + 4) as f64, size, 2.0),
                        "k={k} G[{a}][{b}] {sum} vs {}",
                        g[a][b]
                    );
                }
            }
        }
    }

    /// Max over axes of the jump of x⁽ʳ⁾ at a knot (left limit from segment `l` at s = 1,
    /// right from `r` at s = 0) and its evaluation scale (both sides): the terms of x⁽ʳ⁾
    /// through the Taylor data c̃ = T c, Σ_j j!/(j−r)! Σ_b |T⁻¹_jb| |c̃_b| / hʳ.
    fn jump_at(m: &MinSnap, l: Option<&Segment>, r: Option<&Segment>, order: usize) -> (f64, f64) {
        let (k, nc) = (m.order, 2 * m.order);
        let tinv = taylor_to_monomial(k);
        let side = |seg: Option<&Segment>, s: f64, ax: usize| -> (f64, f64) {
            seg.map_or((0.0, 0.0), |seg| {
                let v = poly_derivative(&seg.coef[ax], nc, order, s) * seg.inv_h.powi(order as i32);
                let c = &seg.coef[ax];
                let ct: Vec<f64> = (0..nc).map(|b| if b < k { c[b] } else { (0..nc).map(|j| binom(j, b - k) * c[j]).sum() }).collect();
                let coef_size = |j: usize| (0..nc).map(|b| (tinv[j][b] as f64 * ct[b]).abs()).sum::<f64>();
                let size = (order..nc).map(|j| coef_size(j) * falling(j, order)).sum::<f64>() * seg.inv_h.powi(order as i32);
                (v, size)
            })
        };
        (0..3).fold((0.0, 0.0), |(jump, size): (f64, f64), ax| {
            let ((a, sa), (b, sb)) = (side(l, 1.0, ax), side(r, 0.0, ax));
            (jump.max((a - b).abs()), size.max(sa + sb))
        })
    }

    #[test]
    fn order_k_is_c_2k_minus_2_at_the_knots_and_c_k_minus_1_at_the_rest_ends() {
        let (pts, times) = sample();
        let uneven = vec![0.0, 0.2, 3.9, 4.0, 9.0];
        for k in ORDERS {
            for (times, rest) in [(&times, true), (&times, false), (&uneven, true)] {
                if !rest && k > pts.len() {
                    continue; // fewer points than the order: refused (bad_input_names_the_field)
                }
                let m = MinSnap::with_order(pts.clone(), times.clone(), rest, k).unwrap();
                let segs = &m.segments;
                let tmax = *times.last().unwrap();
                for i in 1..segs.len() {
                    // Orders 0..=2k−2 continuous: to the rounding of the evaluation (2k-term
                    // Horner and the 2k-term T⁻¹ product: 4k ops) on the scale of the terms
                    // through T⁻¹, which also bounds the solve's residual (the equations solved
                    // are these jumps, each row a sum of such terms).
                    for r in 0..=(2 * k - 2) {
                        let (jump, size) = jump_at(&m, Some(&segs[i - 1]), Some(&segs[i]), r);
                        let tol = rounding_bound(4.0 * k as f64, size, 2.0);
                        assert!(jump <= tol, "k={k} rest={rest} knot {i} order {r}: {jump:e} > {tol:e}");
                    }
                    // Order 2k−1 jumps.
                    let top = |seg: &Segment| {
                        Vector3::from_fn(|ax, _| seg.coef[ax][2 * k - 1] * falling(2 * k - 1, 2 * k - 1) * seg.inv_h.powi(2 * k as i32 - 1))
                    };
                    let (a, b) = (top(&segs[i - 1]), top(&segs[i]));
                    assert!((a - b).norm() > 1e-3 * a.norm().max(b.norm()), "k={k} knot {i}: x^(2k-1) jumps ({a}, {b})");
                }
                if rest {
                    let (first, last) = (segs.first(), segs.last());
                    for r in 1..=(2 * k - 1) {
                        // At both ends against the constant extension (zero derivatives).
                        for (l, rr) in [(None, first), (last, None)] {
                            let (jump, size) = jump_at(&m, l, rr, r);
                            if r < k {
                                let tol = rounding_bound(4.0 * k as f64, size, 2.0);
                                assert!(jump <= tol, "k={k} end order {r}: {jump:e} > {tol:e}");
                            } else if r == k {
                                // Metres over seconds: 1e-3 m/sᵏ is far below the path's scale.
                                assert!(jump > 1e-3, "k={k}: the k-th derivative at the ends is free ({jump:e}, {size:e})");
                            }
                        }
                    }
                    // Through the trait: derivatives to min(k−1, 6) are zero just inside.
                    let d = m.derivatives(tmax - 1e-9);
                    for (r, dr) in d.iter().enumerate().skip(1).take((k - 1).min(6)) {
                        let scale = m.bound(r);
                        assert!(dr.norm() <= scale * 1e-6, "k={k} order {r} at the end: {dr}");
                    }
                    assert_eq!(m.rest_interval(), Some((times[0], tmax)));
                    assert!(m.exact_refusal().is_none());
                } else {
                    assert_eq!(m.rest_interval(), None);
                    assert!(m.exact_refusal().unwrap().contains("rest=False"));
                }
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
        assert!(err(MinSnap::new(pts[..3].to_vec(), times[..3].to_vec(), false)).contains("at least 4 points with rest=False and order=4"));
        assert!(err(MinSnap::new(pts.clone(), times[..4].to_vec(), true)).starts_with("times must be one per point (5)"));
        let mut t = times.clone();
        t[2] = t[1];
        assert!(err(MinSnap::new(pts.clone(), t, true)).starts_with("times[2] must be strictly increasing"));
        let mut t = times.clone();
        t[3] = f64::NAN;
        assert!(err(MinSnap::new(pts.clone(), t, true)).starts_with("times[3] must be finite"));
        let mut p = pts.clone();
        p[1].y = f64::INFINITY;
        assert!(err(MinSnap::new(p, times.clone(), true)).starts_with("points[1][1] must be finite"));
        assert!(err(MinSnap::with_order(pts.clone(), times.clone(), true, 3)).starts_with("order must be 4, 5, 6 or 7"));
        assert!(err(MinSnap::with_order(pts[..4].to_vec(), times[..4].to_vec(), false, 5))
            .contains("at least 5 points with rest=False and order=5"));
        assert!(err(MinSnap::through_order(pts.clone(), 1.0, 1.0, 8)).starts_with("order must be 4, 5, 6 or 7"));
        assert!(err(MinSnap::through(pts.clone(), 0.0, 1.0)).starts_with("max_speed must be finite and > 0"));
        assert!(err(MinSnap::through(pts.clone(), 1.0, f64::NAN)).starts_with("max_acceleration must be finite and > 0"));
        let mut p = pts;
        p[2] = p[1];
        assert!(err(MinSnap::through(p, 1.0, 1.0)).starts_with("points[2] must be different from the point before it"));
    }
}

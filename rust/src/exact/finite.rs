//! The exact flat map for references at rest outside a finite interval (control.md §7 (1),
//! finite horizon: stable inversion).
//!
//! A reference that is constant before `t0` and after `t1` ([`Trajectory::rest_interval`])
//! has the hover equilibrium at both ends: there `G = (m_Q + m_L) g e3`, and `b3 × F = 0`
//! holds with `b3 = e3`, `R_d` level with the heading. Linearised about it, with small tilt
//! angles θ (`R_d ≈ I + hat(θ)`, the heading construction keeps θ3 = 0 to first order),
//!
//! ```text
//! b3 × F ≈ −G0 θ⊥ − m_Q r_z θ̈⊥ = 0,   G0 = (m_Q + m_L) g
//! ⇒ θ̈⊥ = λ² θ⊥,  λ = sqrt(G0 / (m_Q (−r_z)))       (r_z < 0: a saddle)
//! ```
//!
//! in both tilt directions (λ = 15.18 s⁻¹ for the paper's r1 and r2). The bounded solution
//! therefore grows like `e^{λ(t − t0)}` before the reference moves and decays like
//! `e^{−λ(t − t1)}` after it stops: it is non-causal. It is found on the truncated interval
//! `[t0 − M, t1 + M]` with the equilibrium (`z = 0` below) as the boundary condition at both
//! ends. Imposing the equilibrium at `t0 − M` instead of the true value (of size ≤ |θ(t0)| e^{−λM}
//! ≤ e^{−λM}, tilts being below 1 rad) perturbs the solution by that much at the ends and by
//! e^{−2λM} inside `[t0, t1]`; the margin `M = margin_decays / λ` with `margin_decays = 40`
//! (e^{−40} = 4e-18, below the rounding of R_d) makes the truncation invisible:
//! M = 2.63 s for the paper's offsets. For `r_z > 0` the rest is a centre (free oscillation,
//! no decaying solution) and the finite problem is refused; with `r = 0` the §1 map is already
//! exact and M = 0.
//!
//! Discretisation: the interval is cut at `t0` and `t1` (where the reference is only finitely
//! smooth) and into pieces of at most `max_piece` seconds; on each piece a Chebyshev–Lobatto
//! grid of `nodes` points. Unknowns: two tangent coordinates z of b3 at every node, around the
//! cable direction −q_d (continuous where the reference joins its rest, see `cable_chart`),
//! starting from the §1 map's b3 (as the periodic solve, [`super::ExactFlatMap`], does);
//! `d²/dt²(R_d r)` by the piece's
//! Chebyshev second-derivative matrix. Equations: the collocation residual
//! `[(b3 × F)·e_a, (b3 × F)·e_b] / mean‖G‖` at the interior nodes of every piece, `z = 0` at
//! both ends, and `ż` continuous at the piece boundaries (`(ż_left − ż_right)/λ`, the nodes
//! there are shared, so z is continuous). Newton with the analytic dense Jacobian converges
//! quadratically from the §1 map. R_d between the nodes is the barycentric interpolant of
//! its nodal values, Ṙ_d and R̈_d those of the nodal derivatives (exact derivatives of the
//! interpolant), re-orthonormalised as in the periodic case.
//!
//! Frames and units as in [`super`]: world positions and forces, R_d body to world, Ω_d and
//! Ω̇_d body; SI units, t in s.
use super::{check_sample, load_side, reference_from, Frame, Sample, FLOOR_FACTOR};
use crate::error::{Error, Result};
use crate::flatness::FlatReference;
use crate::math::hat;
use crate::params::Params;
use crate::trajectory::Trajectory;
use core::f64::consts::PI;
use nalgebra::{DMatrix, DVector, Matrix2x3, Matrix3, Vector3};

/// Largest deviation from rest (position from the end point, m; derivatives of order 1-4,
/// m/sᵏ; heading) accepted at the nodes outside `[t0, t1]`: a reference that says it is at
/// rest there must be constant (to rounding of its own evaluation).
pub const REST_TOL: f64 = 1e-12;

/// Options of [`FiniteExactFlatMap::solve`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FiniteOptions {
    /// Chebyshev–Lobatto points per piece, ends included (8..=129). Default 65.
    pub nodes: usize,
    /// Longest piece, s (> 0). Default 1 s.
    pub max_piece: f64,
    /// The margin before `t0` and after `t1` in decay lengths 1/λ of the saddle at rest
    /// (≥ 1; see the module documentation). Default 40.
    pub margin_decays: f64,
    /// Newton stops once the largest dimensionless residual is below this, or below 4× its
    /// rounding floor ([`FiniteSolveInfo::tol`]) once a step gains less than a factor 10.
    /// Default 1e-13.
    pub tol: f64,
    /// Newton iterations allowed. Default 20.
    pub max_iter: usize,
}

impl Default for FiniteOptions {
    fn default() -> Self {
        FiniteOptions { nodes: 65, max_piece: 1.0, margin_decays: 40.0, tol: 1e-13, max_iter: 20 }
    }
}

/// How the solve of [`FiniteExactFlatMap::solve`] went.
#[derive(Clone, Debug, PartialEq)]
pub struct FiniteSolveInfo {
    /// Newton steps taken (0 when the §1 map is already exact, e.g. r = 0 or a hover).
    pub iterations: usize,
    /// The largest dimensionless residual before each step and after the last.
    pub residual_history: Vec<f64>,
    /// The tolerance used, `max(opts.tol, 4 × rounding floor)`; the floor is
    /// `ε (1 + m_Q ‖r‖ max_j Σ_k |D2_jk| / mean‖G‖)`.
    pub tol: f64,
    /// The saddle's rate at rest λ = sqrt((m_Q + m_L) g / (m_Q (−r_z))), 1/s (infinite for r = 0).
    pub rate: f64,
    /// The margin M = margin_decays / λ, s.
    pub margin: f64,
    /// The computational interval `[t0 − M, t1 + M]`, s.
    pub interval: (f64, f64),
    /// Whether Newton was restarted from the cable direction after failing from the §1 map.
    pub restarted: bool,
    /// Number of Chebyshev pieces.
    pub pieces: usize,
    /// Number of distinct nodes (unknowns / 2).
    pub nodes: usize,
    /// Largest Chebyshev coefficient of R_d's entries in the top eighth of the degrees,
    /// over all pieces: rounding level when the grid resolves R_d.
    pub spectral_tail: f64,
    /// Smallest thrust `f_d = b3 · F` at the nodes, N.
    pub min_thrust: f64,
    /// Largest thrust at the nodes, N.
    pub max_thrust: f64,
}

/// The dynamically exact flat reference of a load trajectory at rest outside `[t0, t1]`:
/// R_d(t), Ω_d, Ω̇_d, f_d with `f_d R_d e3 = G − m_Q d²/dt²(R_d r)` at every t (to the
/// collocation's accuracy), and the level hover trim before `t0 − M` and after `t1 + M`.
///
/// Built once by [`FiniteExactFlatMap::solve`] (allocates); [`FiniteExactFlatMap::eval_with_derivatives`]
/// does not allocate.
#[derive(Clone, Debug)]
pub struct FiniteExactFlatMap {
    params: Params,
    rest: (f64, f64),
    /// Piece boundaries, s, increasing (`pieces + 1` entries; empty if there are no pieces).
    bounds: Vec<f64>,
    /// Chebyshev–Lobatto points on [−1, 1], increasing, and their barycentric weights.
    x: Vec<f64>,
    w: Vec<f64>,
    /// `[R_d, Ṙ_d, R̈_d]` at the nodes, piece by piece (`nodes` entries per piece).
    rots: Vec<[Matrix3<f64>; 3]>,
    /// The level trim attitude at the start and at the end (R_d outside the interval).
    rest_rot: [Matrix3<f64>; 2],
}

/// Chebyshev–Lobatto points `x_j = −cos(jπ/n)` (increasing, computed as `sin(π(2j − n)/(2n))`,
/// symmetric and exact at ±1 and 0), barycentric weights `(−1)^j δ_j` (δ = 1/2 at the ends),
/// and the first- and second-derivative matrices on [−1, 1] (rows summing to zero).
fn chebyshev(points: usize) -> (Vec<f64>, Vec<f64>, DMatrix<f64>, DMatrix<f64>) {
    let n = points - 1;
    let x: Vec<f64> = (0..=n).map(|j| (PI * (2.0 * j as f64 - n as f64) / (2.0 * n as f64)).sin()).collect();
    let w: Vec<f64> = (0..=n).map(|j| if j % 2 == 0 { 1.0 } else { -1.0 } * if j == 0 || j == n { 0.5 } else { 1.0 }).collect();
    let mut d1 = DMatrix::from_fn(points, points, |i, j| if i == j { 0.0 } else { (w[j] / w[i]) / (x[i] - x[j]) });
    for i in 0..points {
        d1[(i, i)] = -d1.row(i).sum();
    }
    let mut d2 = &d1 * &d1;
    for i in 0..points {
        d2[(i, i)] = 0.0;
        d2[(i, i)] = -d2.row(i).sum();
    }
    (x, w, d1, d2)
}

/// A square band matrix with `kl` sub- and `ku` super-diagonals, stored row by row with room
/// for the fill-in of partial pivoting (columns `i − kl ..= i + ku + kl` of row i), and its
/// LU solve (Gaussian elimination with row pivoting inside the band, as LAPACK's gbsv):
/// O(n kl (kl + ku)) time instead of a dense O(n³).
struct Band {
    n: usize,
    kl: usize,
    ku: usize,
    width: usize,
    a: Vec<f64>,
}

impl Band {
    fn zeros(n: usize, kl: usize, ku: usize) -> Self {
        let width = 2 * kl + ku + 1;
        Band { n, kl, ku, width, a: vec![0.0; n * width] }
    }

    /// Index of entry (i, j), `j − i` in `−kl ..= ku + kl`.
    #[inline]
    fn at(&self, i: usize, j: usize) -> usize {
        debug_assert!(j + self.kl >= i && j <= i + self.ku + self.kl);
        i * self.width + (j + self.kl - i)
    }

    /// Adds `v` to entry (i, j) (inside the band: `i − kl ≤ j ≤ i + ku`).
    fn add(&mut self, i: usize, j: usize, v: f64) {
        assert!(j + self.kl >= i && j <= i + self.ku, "({i}, {j}) outside the band ({}, {})", self.kl, self.ku);
        let k = self.at(i, j);
        self.a[k] += v;
    }

    /// Solves `A x = b` (consumes the matrix); `None` for a zero or non-finite pivot.
    fn solve(mut self, b: &DVector<f64>) -> Option<DVector<f64>> {
        let (n, kl) = (self.n, self.kl);
        let span = self.ku + kl;
        let mut x = b.clone();
        for k in 0..n {
            let last = (k + kl).min(n - 1);
            let p = (k..=last).max_by(|&i, &j| self.a[self.at(i, k)].abs().total_cmp(&self.a[self.at(j, k)].abs()))?;
            let right = (k + span).min(n - 1);
            if p != k {
                for j in k..=right {
                    let (u, v) = (self.at(k, j), self.at(p, j));
                    self.a.swap(u, v);
                }
                x.swap_rows(k, p);
            }
            let pivot = self.a[self.at(k, k)];
            if !(pivot != 0.0 && pivot.is_finite()) {
                return None;
            }
            for i in k + 1..=last {
                let l = self.a[self.at(i, k)] / pivot;
                if l != 0.0 {
                    for j in k + 1..=right {
                        let v = self.a[self.at(k, j)];
                        let u = self.at(i, j);
                        self.a[u] -= l * v;
                    }
                    x[i] -= l * x[k];
                }
            }
        }
        for k in (0..n).rev() {
            let right = (k + span).min(n - 1);
            let s = (k + 1..=right).fold(x[k], |s, j| s - self.a[self.at(k, j)] * x[j]);
            x[k] = s / self.a[self.at(k, k)];
        }
        x.iter().all(|v| v.is_finite()).then_some(x)
    }
}

/// One piece `[a, b]` of the grid: its nodes' global indices start at `first`.
struct Piece {
    a: f64,
    b: f64,
    first: usize,
}

impl Piece {
    fn half(&self) -> f64 {
        0.5 * (self.b - self.a)
    }
}

/// The discretised boundary-value problem.
struct Problem {
    samples: Vec<Sample>,
    pieces: Vec<Piece>,
    /// Derivative matrices on [−1, 1].
    d1: DMatrix<f64>,
    d2: DMatrix<f64>,
    /// Nodes per piece.
    m: usize,
    m_q: f64,
    r: Vector3<f64>,
    scale: f64,
    /// The time scale of the interface rows, s (1/λ, or 1 s for r = 0).
    tau: f64,
}

impl Problem {
    fn unknowns(&self) -> usize {
        2 * self.samples.len()
    }

    fn frames(&self, z: &DVector<f64>) -> Vec<Frame> {
        self.samples.iter().enumerate().map(|(j, s)| s.frame([z[2 * j], z[2 * j + 1]], &self.r)).collect()
    }

    /// `F` at every node of every piece (`m` per piece, in piece order), world, N:
    /// `G_j − m_Q Σ_k D2_jk (w_k − w_j)` with the piece's matrix.
    fn forces(&self, frames: &[Frame]) -> Vec<Vector3<f64>> {
        let w: Vec<Vector3<f64>> = frames.iter().map(|f| f.rot * self.r).collect();
        let mut out = Vec::with_capacity(self.pieces.len() * self.m);
        for pc in &self.pieces {
            let s2 = 1.0 / (pc.half() * pc.half());
            for j in 0..self.m {
                let gj = pc.first + j;
                let acc = (0..self.m).fold(Vector3::zeros(), |acc, k| acc + (w[pc.first + k] - w[gj]) * self.d2[(j, k)]);
                out.push(self.samples[gj].g - acc * (s2 * self.m_q));
            }
        }
        out
    }

    /// `ż` at local node j of piece `pc` (1/s).
    fn z_dot(&self, z: &DVector<f64>, pc: &Piece, j: usize) -> [f64; 2] {
        let s1 = 1.0 / pc.half();
        let mut out = [0.0; 2];
        for k in 0..self.m {
            for (i, o) in out.iter_mut().enumerate() {
                *o += self.d1[(j, k)] * z[2 * (pc.first + k) + i] * s1;
            }
        }
        out
    }

    /// The stacked residual (2 rows per node): `z` at both ends, `τ (ż_left − ż_right)` at
    /// the piece boundaries, the collocation residual at the interior nodes.
    fn residual(&self, z: &DVector<f64>, frames: &[Frame], forces: &[Vector3<f64>]) -> DVector<f64> {
        let mut res = DVector::zeros(self.unknowns());
        let last = self.samples.len() - 1;
        for i in 0..2 {
            res[i] = z[i];
            res[2 * last + i] = z[2 * last + i];
        }
        for (p, pc) in self.pieces.iter().enumerate() {
            for j in 1..self.m - 1 {
                let gj = pc.first + j;
                let (s, f) = (&self.samples[gj], &forces[p * self.m + j]);
                let c = frames[gj].b3.cross(f) / self.scale;
                res[2 * gj] = c.dot(&s.e_a);
                res[2 * gj + 1] = c.dot(&s.e_b);
            }
            if p > 0 {
                let (l, r) = (self.z_dot(z, &self.pieces[p - 1], self.m - 1), self.z_dot(z, pc, 0));
                for i in 0..2 {
                    res[2 * pc.first + i] = self.tau * (l[i] - r[i]);
                }
            }
        }
        res
    }

    /// The analytic Jacobian of [`Problem::residual`] in z.
    /// Unknowns are ordered node by node, and a row couples only the nodes of its piece (of
    /// the two pieces at a boundary): a band with `2m − 1` sub- and super-diagonals.
    fn jacobian(&self, frames: &[Frame], forces: &[Vector3<f64>]) -> Band {
        let nu = self.unknowns();
        let bw = 2 * self.m - 1;
        let mut jac = Band::zeros(nu, bw, bw);
        let last = self.samples.len() - 1;
        for i in 0..2 {
            jac.add(i, i, 1.0);
            jac.add(2 * last + i, 2 * last + i, 1.0);
        }
        for (p, pc) in self.pieces.iter().enumerate() {
            let s2 = 1.0 / (pc.half() * pc.half());
            for j in 1..self.m - 1 {
                let gj = pc.first + j;
                let s = &self.samples[gj];
                let e_t = Matrix2x3::from_rows(&[s.e_a.transpose(), s.e_b.transpose()]);
                let proj = e_t * hat(&frames[gj].b3) * (-self.m_q * s2 / self.scale);
                for k in 0..self.m {
                    let gk = pc.first + k;
                    let c = self.d2[(j, k)];
                    for i in 0..2 {
                        let col = proj * frames[gk].d_w[i] * c;
                        jac.add(2 * gj, 2 * gk + i, col.x);
                        jac.add(2 * gj + 1, 2 * gk + i, col.y);
                    }
                }
                for i in 0..2 {
                    let col = e_t * frames[gj].d_b3[i].cross(&forces[p * self.m + j]) / self.scale;
                    jac.add(2 * gj, 2 * gj + i, col.x);
                    jac.add(2 * gj + 1, 2 * gj + i, col.y);
                }
            }
            if p > 0 {
                let left = &self.pieces[p - 1];
                let row = 2 * pc.first;
                for k in 0..self.m {
                    let (cl, cr) = (self.tau * self.d1[(self.m - 1, k)] / left.half(), self.tau * self.d1[(0, k)] / pc.half());
                    for i in 0..2 {
                        jac.add(row + i, 2 * (left.first + k) + i, cl);
                        jac.add(row + i, 2 * (pc.first + k) + i, -cr);
                    }
                }
            }
        }
        jac
    }

    /// `ε (1 + m_Q ‖r‖ max_j Σ_k |D2_jk| / scale)` with the shortest piece's scaling.
    fn rounding_floor(&self) -> f64 {
        let rows = (0..self.m).map(|j| self.d2.row(j).iter().map(|x| x.abs()).sum::<f64>()).fold(0.0, f64::max);
        let h = self.pieces.iter().map(Piece::half).fold(f64::INFINITY, f64::min);
        f64::EPSILON * (1.0 + self.m_q * self.r.norm() * rows / (h * h) / self.scale)
    }
}

/// The node data at `t` in the chart around the cable direction,
/// `b3 = normalize(−q_d + z1 e_a + z2 e_b)`, `e_a = −q_d × b1d/‖·‖`, `e_b = −q_d × e_a`, and
/// the coordinates z of the §1
/// map's b3 in it (Newton's start). The periodic solve charts around the §1 map itself, but
/// that depends on x_L⁽⁴⁾ (through q̈_d), which may jump where a reference joins its rest
/// (a minimum-snap path is C³ there); −q_d only needs x_L up to order 2 (C¹ in t for a C³
/// reference), so z is continuous and C¹ wherever b3 is, and the continuity rows hold.
fn cable_chart(p: &Params, traj: &dyn Trajectory, t: f64) -> Result<(Sample, [f64; 2])> {
    let s = Sample::at(p, traj, t)?;
    let d = traj.derivatives(t);
    let (q, _) = load_side(p, &[d[0], d[1], d[2], d[3], d[4]]);
    let base = -q[0];
    let e_a = base.cross(&s.b1d);
    if !(e_a.norm() > 1e-6 && s.b3_0.dot(&base) > 0.0) {
        return Err(Error::invalid(
            "trajectory",
            format!("cable direction q_d = {:?}, b1d = {:?}, b3 = {:?} at t = {t} s", q[0], s.b1d, s.b3_0),
            "a reference with −q_d not parallel to the heading b1d and within 90° of the §1 map's b3",
        ));
    }
    let e_a = e_a.normalize();
    let e_b = base.cross(&e_a);
    let c = s.b3_0.dot(&base);
    let z = [s.b3_0.dot(&e_a) / c, s.b3_0.dot(&e_b) / c];
    Ok((Sample { g: s.g, b3_0: base, e_a, e_b, b1d: s.b1d }, z))
}

/// Newton's method on `problem` from `z` until the residual is below `tol` (see
/// [`FiniteOptions::tol`]); with `r = 0` the start (the §1 map) is already the solution.
/// Returns the frames, forces and residual history at the solution.
fn newton(
    problem: &Problem,
    mut z: DVector<f64>,
    tol: f64,
    opts: &FiniteOptions,
    exact_start: bool,
) -> Result<(Vec<Frame>, Vec<Vector3<f64>>, Vec<f64>)> {
    let mut history = Vec::new();
    loop {
        let frames = problem.frames(&z);
        let forces = problem.forces(&frames);
        let res = problem.residual(&z, &frames, &forces);
        let norm = max_abs(&res);
        history.push(norm);
        let iterations = history.len() - 1;
        // Below opts.tol: done. Below the rounding-floor tolerance: done once a step no
        // longer gains a factor 10 (the floor is a worst-case bound; the residual usually
        // stalls lower, and each extra step there still improves Ω̇_d).
        let stalled = iterations > 0 && norm > 0.1 * history[iterations - 1];
        if exact_start || norm < opts.tol || (norm < tol && (stalled || iterations >= opts.max_iter)) {
            return Ok((frames, forces, history));
        }
        if iterations >= opts.max_iter || !norm.is_finite() {
            return Err(Error::invalid(
                "trajectory",
                format!(
                    "Newton residual {norm:.2e} after {iterations} iterations of the finite-horizon exact map (history {})",
                    history.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(", ")
                ),
                format!(
                    "a reference on which the exact flat map converges to tol = {tol:.1e} within max_iter = {} \
                     (try more nodes, shorter pieces, a looser tol or a slower reference)",
                    opts.max_iter
                ),
            ));
        }
        let jac = problem.jacobian(&frames, &forces);
        let step = jac.solve(&res).ok_or_else(|| {
            Error::invalid(
                "trajectory",
                format!("a singular Newton Jacobian at iteration {iterations} of the finite-horizon exact map"),
                "a reference whose exact flat map is locally unique",
            )
        })?;
        z -= step;
    }
}

/// The saddle's rate at rest, 1/s: `sqrt((m_Q + m_L) g / (m_Q (−r_z)))`; infinite for r = 0.
/// Errors for `r ≠ 0` with `r_z ≥ 0` (no saddle: the finite problem has no decaying solution).
pub fn rest_rate(p: &Params) -> Result<f64> {
    if p.offset == Vector3::zeros() {
        return Ok(f64::INFINITY);
    }
    if p.offset.z >= 0.0 {
        return Err(Error::invalid(
            "offset",
            crate::error::fmt_vec(p.offset.as_slice()),
            "r_z < 0 (the suspension point below the CoM) for the exact variant on a finite reference: \
             with r_z >= 0 the zero dynamics at rest are not a saddle and the rest-to-rest problem has no decaying solution",
        ));
    }
    Ok((p.total_mass() * p.gravity / (p.quad_mass * -p.offset.z)).sqrt())
}

/// Refuses motion outside the rest interval at a node: position away from the end point `x_end`,
/// derivatives of order 1-4 or a heading different from `b1_end` (tolerance [`REST_TOL`]).
fn check_rest(t: f64, d: &[Vector3<f64>; 7], b1d: &Vector3<f64>, x_end: &Vector3<f64>, b1_end: &Vector3<f64>) -> Result<()> {
    let moving = (1..5).map(|k| d[k].amax()).fold(0.0, f64::max);
    let off = (d[0] - x_end).amax() / (1.0 + x_end.amax());
    if moving > REST_TOL || off > REST_TOL || (b1d - b1_end).amax() > REST_TOL {
        return Err(Error::invalid(
            "trajectory.rest_interval()",
            format!("a reference that moves at t = {t} s outside it (largest derivative of order 1-4 {moving:e}, position change {off:e})"),
            format!("a reference constant (to {REST_TOL:e}) before t0 and after t1"),
        ));
    }
    Ok(())
}

fn max_abs(v: &DVector<f64>) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// `[t0, t1]` from [`Trajectory::rest_interval`], checked.
fn rest_interval_of(traj: &dyn Trajectory) -> Result<(f64, f64)> {
    let (t0, t1) = traj.rest_interval().ok_or_else(|| {
        Error::invalid(
            "trajectory",
            "a reference without a rest interval",
            "a reference at rest outside a finite interval (a `rest_interval` (t0, t1))",
        )
    })?;
    if !(t0.is_finite() && t1.is_finite() && t0 <= t1) {
        return Err(Error::invalid("trajectory.rest_interval()", format!("({t0}, {t1})"), "finite (t0, t1) with t0 <= t1 (s)"));
    }
    Ok((t0, t1))
}

/// The most collocation pieces one finite solve takes (the band LU holds about 0.4 MB per
/// 1 s piece with the default 65 nodes): a longer rest interval is refused, not allocated.
pub const MAX_PIECES: usize = 1000;

/// Splits `[a, b]` into `ceil((b − a)/h)` equal pieces (none if `b == a`), appending the
/// boundaries after `a` to `bounds`.
fn split(bounds: &mut Vec<f64>, a: f64, b: f64, h: f64) {
    if b > a {
        let k = ((b - a) / h).ceil().max(1.0) as usize;
        for i in 1..k {
            bounds.push(a + (b - a) * i as f64 / k as f64);
        }
        bounds.push(b);
    }
}

impl FiniteExactFlatMap {
    /// Solves the exact flat map of control.md §7 (1) for the reference `traj`, at rest
    /// outside `traj.rest_interval() = Some((t0, t1))`, with parameters `p` (see the module
    /// documentation for the boundary-value problem, its margin and discretisation).
    /// Cost: a dense LU of 2·nodes unknowns per Newton step (about 900 for an 8 s manoeuvre
    /// with the defaults).
    ///
    /// Errors: [`Error::Invalid`] for bad options, a reference without a rest interval or
    /// moving outside it, an offset with `r_z ≥ 0` (r ≠ 0), non-finite trajectory values, b3
    /// parallel to the heading, a singular Jacobian, Newton not converging within
    /// `opts.max_iter` iterations, or a non-positive thrust on the solution.
    pub fn solve(p: &Params, traj: &dyn Trajectory, opts: &FiniteOptions) -> Result<(FiniteExactFlatMap, FiniteSolveInfo)> {
        if !(8..=129).contains(&opts.nodes) {
            return Err(Error::invalid("nodes", opts.nodes, "in 8..=129"));
        }
        if !(opts.max_piece.is_finite() && opts.max_piece > 0.0) {
            return Err(Error::invalid("max_piece", opts.max_piece, "finite and > 0 (s)"));
        }
        if !(opts.margin_decays.is_finite() && opts.margin_decays >= 1.0) {
            return Err(Error::invalid("margin_decays", opts.margin_decays, "finite and >= 1"));
        }
        if !(opts.tol.is_finite() && opts.tol > 0.0) {
            return Err(Error::invalid("tol", opts.tol, "finite and > 0"));
        }
        let (t0, t1) = rest_interval_of(traj)?;
        let rate = rest_rate(p)?;
        let margin = if rate.is_finite() { opts.margin_decays / rate } else { 0.0 };
        let (ta, tb) = (t0 - margin, t1 + margin);
        let pieces_of = |a: f64, b: f64| if b > a { ((b - a) / opts.max_piece).ceil().max(1.0) } else { 0.0 };
        let count = pieces_of(ta, t0) + pieces_of(t0, t1) + pieces_of(t1, tb);
        if count.is_nan() || count > MAX_PIECES as f64 {
            return Err(Error::invalid(
                "the reference's rest interval (t0, t1)",
                format!("({t0}, {t1}) s, {count} pieces of at most max_piece = {} s", opts.max_piece),
                format!("at most {MAX_PIECES} pieces (about {MAX_PIECES} s of motion with the defaults: ~0.4 MB and ~6 ms per second)"),
            ));
        }

        let mut bounds = vec![ta];
        split(&mut bounds, ta, t0, opts.max_piece);
        split(&mut bounds, t0, t1, opts.max_piece);
        split(&mut bounds, t1, tb, opts.max_piece);
        let m = opts.nodes;
        let (x, w, d1, d2) = chebyshev(m);
        let pieces: Vec<Piece> = bounds.windows(2).enumerate().map(|(i, ab)| Piece { a: ab[0], b: ab[1], first: i * (m - 1) }).collect();

        // Node times (shared at the piece boundaries) and their samples.
        let mut times = vec![ta];
        for pc in &pieces {
            let (mid, half) = (0.5 * (pc.a + pc.b), pc.half());
            times.extend(x[1..m - 1].iter().map(|xj| mid + half * xj));
            times.push(pc.b);
        }
        let (start, end) = (traj.derivatives(t0), traj.derivatives(t1));
        let (b1_start, b1_end) = (traj.yaw_direction(t0), traj.yaw_direction(t1));
        check_sample(t0, &start, &b1_start)?;
        check_sample(t1, &end, &b1_end)?;
        let mut samples = Vec::with_capacity(times.len());
        let mut start_z = Vec::with_capacity(2 * times.len());
        for &t in &times {
            if t < t0 {
                check_rest(t, &traj.derivatives(t), &traj.yaw_direction(t), &start[0], &b1_start)?;
            } else if t > t1 {
                check_rest(t, &traj.derivatives(t), &traj.yaw_direction(t), &end[0], &b1_end)?;
            }
            let (sample, z) = cable_chart(p, traj, t)?;
            samples.push(sample);
            start_z.extend(z);
        }
        let rest_rot = [Sample::at(p, traj, t0)?, Sample::at(p, traj, t1)?].map(|s| s.frame([0.0, 0.0], &p.offset).rot);
        if pieces.is_empty() {
            // t0 = t1 and r = 0: a hover, exact as it is.
            let g = samples[0].g;
            let map = FiniteExactFlatMap { params: *p, rest: (t0, t1), bounds: Vec::new(), x, w, rots: Vec::new(), rest_rot };
            let thrust = rest_rot[0].column(2).dot(&g);
            let info = FiniteSolveInfo {
                iterations: 0,
                residual_history: vec![0.0],
                tol: opts.tol,
                rate,
                margin,
                interval: (ta, tb),
                restarted: false,
                pieces: 0,
                nodes: 1,
                spectral_tail: 0.0,
                min_thrust: thrust,
                max_thrust: thrust,
            };
            return Ok((map, info));
        }
        let scale = samples.iter().map(|s| s.g.norm()).sum::<f64>() / samples.len() as f64;
        let tau = if rate.is_finite() { 1.0 / rate } else { 1.0 };
        let problem = Problem { samples, pieces, d1, d2, m, m_q: p.quad_mass, r: p.offset, scale, tau };

        let tol = opts.tol.max(FLOOR_FACTOR * problem.rounding_floor());
        // From the §1 map; if Newton fails from there (a reference joining its rest with a
        // jump in x_L⁽⁴⁾ makes that start discontinuous), once more from the cable direction
        // (z = 0, continuous); the first error if both fail.
        let exact_start = !rate.is_finite();
        let (frames, forces, history, restarted) = match newton(&problem, DVector::from_vec(start_z), tol, opts, exact_start) {
            Ok((f, g, h)) => (f, g, h, false),
            Err(first) => match newton(&problem, DVector::zeros(problem.unknowns()), tol, opts, false) {
                Ok((f, g, h)) => (f, g, h, true),
                Err(_) => return Err(first),
            },
        };

        let thrust: Vec<f64> = (0..forces.len())
            .map(|i| {
                let pc = &problem.pieces[i / m];
                frames[pc.first + i % m].b3.dot(&forces[i])
            })
            .collect();
        let min_thrust = thrust.iter().copied().fold(f64::INFINITY, f64::min);
        let max_thrust = thrust.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if min_thrust.is_nan() || min_thrust <= 0.0 {
            return Err(Error::invalid(
                "trajectory",
                format!("a minimum thrust f_d = {min_thrust:e} N on the exact reference"),
                "a reference with positive thrust everywhere",
            ));
        }

        // R_d, Ṙ_d, R̈_d at every node of every piece.
        let mut rots = Vec::with_capacity(problem.pieces.len() * m);
        let mut spectral_tail: f64 = 0.0;
        for pc in &problem.pieces {
            let r: Vec<Matrix3<f64>> = (0..m).map(|k| frames[pc.first + k].rot).collect();
            let (s1, s2) = (1.0 / pc.half(), 1.0 / (pc.half() * pc.half()));
            for j in 0..m {
                let r1 = (0..m).fold(Matrix3::zeros(), |acc, k| acc + (r[k] - r[j]) * problem.d1[(j, k)]) * s1;
                let r2 = (0..m).fold(Matrix3::zeros(), |acc, k| acc + (r[k] - r[j]) * problem.d2[(j, k)]) * s2;
                rots.push([r[j], r1, r2]);
            }
            spectral_tail = spectral_tail.max(chebyshev_tail(&r));
        }
        let map = FiniteExactFlatMap { params: *p, rest: (t0, t1), bounds, x, w, rots, rest_rot };
        let info = FiniteSolveInfo {
            iterations: history.len() - 1,
            residual_history: history,
            tol,
            rate,
            margin,
            interval: (ta, tb),
            restarted,
            pieces: problem.pieces.len(),
            nodes: problem.samples.len(),
            spectral_tail,
            min_thrust,
            max_thrust,
        };
        Ok((map, info))
    }

    /// `(t0, t1)`: the reference is at rest outside this interval, s.
    pub fn rest_interval(&self) -> (f64, f64) {
        self.rest
    }

    /// The computational interval `[t0 − M, t1 + M]`, s (outside it R_d is the level trim).
    pub fn interval(&self) -> (f64, f64) {
        match (self.bounds.first(), self.bounds.last()) {
            (Some(&a), Some(&b)) => (a, b),
            _ => self.rest,
        }
    }

    /// `[R_d, Ṙ_d, R̈_d](t)` (not re-orthonormalised): the barycentric interpolants on the
    /// piece containing t; the level trim outside the interval. Allocation-free.
    pub fn rot_derivatives(&self, t: f64) -> [Matrix3<f64>; 3] {
        let zero = Matrix3::zeros();
        let (a, b) = self.interval();
        if self.bounds.is_empty() || t < a || t.is_nan() {
            return [self.rest_rot[0], zero, zero];
        }
        if t > b {
            return [self.rest_rot[1], zero, zero];
        }
        let m = self.x.len();
        // The piece p with bounds[p] <= t <= bounds[p + 1].
        let p = self.bounds.partition_point(|&s| s <= t).clamp(1, self.bounds.len() - 1) - 1;
        let (lo, hi) = (self.bounds[p], self.bounds[p + 1]);
        let xt = (t - 0.5 * (lo + hi)) / (0.5 * (hi - lo));
        let vals = &self.rots[p * m..(p + 1) * m];
        let mut num = [zero; 3];
        let mut den = 0.0;
        for j in 0..m {
            let dx = xt - self.x[j];
            if dx == 0.0 {
                return vals[j];
            }
            let c = self.w[j] / dx;
            den += c;
            for (n, v) in num.iter_mut().zip(&vals[j]) {
                *n += v * c;
            }
        }
        num.map(|n| n / den)
    }

    /// The exact flat reference at time `t` (s), with the load side from the caller's
    /// `derivs = [x_L^d, …, x_L^d⁽⁶⁾](t)` (world, m/sᵏ, as [`Trajectory::derivatives`] of
    /// the trajectory solved for); the fields as [`super::ExactFlatMap::eval_with_derivatives`].
    /// Allocation-free.
    pub fn eval_with_derivatives(&self, t: f64, derivs: &[Vector3<f64>; 7]) -> FlatReference {
        reference_from(&self.params, &[derivs[0], derivs[1], derivs[2], derivs[3], derivs[4]], &self.rot_derivatives(t))
    }

    /// The thrust vector `F = G − m_Q R̈_d r` at t (world, N) for the load derivatives `derivs`.
    pub fn thrust_vector(&self, t: f64, derivs: &[Vector3<f64>; 7]) -> Vector3<f64> {
        let (_, g) = load_side(&self.params, &[derivs[0], derivs[1], derivs[2], derivs[3], derivs[4]]);
        g - self.rot_derivatives(t)[2] * self.params.offset * self.params.quad_mass
    }
}

/// The largest Chebyshev coefficient of the entries of `r` (values at the Lobatto points,
/// increasing) with degree in the top eighth: `c_k = (2/n) Σ''_j f_j cos(kjπ/n)` (the sign
/// from the increasing order does not change the magnitude).
fn chebyshev_tail(r: &[Matrix3<f64>]) -> f64 {
    let n = r.len() - 1;
    let mut tail: f64 = 0.0;
    for k in (n - n / 8)..=n {
        let mut c = Matrix3::zeros();
        for (j, rj) in r.iter().enumerate() {
            let wj = if j == 0 || j == n { 0.5 } else { 1.0 };
            c += rj * (wj * (PI * (k * j) as f64 / n as f64).cos());
        }
        let ck = if k == n { 1.0 / n as f64 } else { 2.0 / n as f64 };
        tail = tail.max((c * ck).amax());
    }
    tail
}

#[cfg(test)]
mod tests;

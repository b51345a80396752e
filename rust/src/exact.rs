//! The exact flat map for periodic load references (control.md §7 (1)).
//!
//! The map of [`crate::flatness`] (control.md §1) replaces the offset terms of eq. 15-18 by
//! the low-angular-acceleration form `(R_d r)⁽ⁿ⁾ ≈ R_d hat(Ω_d)ⁿ r` (Lemma 1, eq. 17). Here
//! that approximation is dropped. With `a_L = ẍ_L^d`, `q_d` as in §1,
//! `x_S = x_L^d − L q_d` and
//!
//! ```text
//! G = m_Q (ẍ_S + g e3) + m_L (a_L + g e3)        (exact, from jets)
//! F = G − m_Q d²/dt² (R_d r)                      (eq. 15-16 without eq. 17)
//! ```
//!
//! the attitude `R_d = [b1 b2 b3]` (b1 from b3 and the heading b1d as in §1) must satisfy
//! `b3 × F = 0` at every t, and then `f_d = b3 · F`. This is a second-order ODE in R_d
//! whose zero dynamics are a saddle, so it is solved as a periodic boundary-value problem:
//! N samples `τ_j = jP/N`, two tangent coordinates per sample,
//! `b3_j = normalize(b3⁰_j + z1 e_a + z2 e_b)` around the §1 map's `b3⁰`, the second
//! derivative of `R_d r` spectral (trigonometric interpolation), and Newton's method with
//! the analytic dense 2N×2N Jacobian ([`ExactFlatMap::solve`]). At any t the map is then
//! evaluated from the Fourier series of the nine entries of R_d ([`ExactFlatMap::eval`]).
//!
//! Frames: positions, forces and `q` in the world frame; `rot_d` maps body to world;
//! `omega_d`, `omega_d_dot` in the body frame. SI units; t in s.
use crate::error::{Error, Result};
use crate::flatness::{flat_reference, FlatReference};
use crate::jet::Jet3;
use crate::math::{hat, reorthonormalize, vee};
use crate::params::Params;
use crate::trajectory::Trajectory;
use core::f64::consts::TAU;
use nalgebra::{DMatrix, DVector, Matrix2x3, Matrix3, Vector3};

/// The Fourier series of R_d ends at the last mode with an entry above this (R_d's entries
/// are ≤ 1): beyond it the coefficients are rounding (≈1e-16 per entry), which R̈_d would
/// amplify by ω_k². On the 0.3 Hz circle at N = 128 the series keeps 54 of 65 modes for
/// r1 and 34 for r2; at 0.05 Hz about 9.
const ROT_MODE_CUTOFF: f64 = 1e-15;

/// Fourier modes of the load trajectory below this fraction of its largest coefficient
/// are dropped from the series [`ExactFlatMap::eval`] uses: they are DFT rounding, which
/// the fourth derivative would amplify by ω_k⁴ (up to 2e8 at N = 128, P = 3.3 s).
const LOAD_MODE_CUTOFF: f64 = 1e-12;

/// The Newton tolerance is never below this multiple of the residual's rounding floor
/// (see [`SolveInfo::tol`]).
const FLOOR_FACTOR: f64 = 4.0;

/// Options of [`ExactFlatMap::solve`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExactOptions {
    /// Samples per period N (8..=1024): `τ_j = jP/N`. Default 128.
    pub samples: usize,
    /// Newton stops once `max_j |residual_j| < tol`, the residual being
    /// `[(b3 × F)·e_a, (b3 × F)·e_b]_j / mean_j ‖G_j‖` (dimensionless), or below 4× its
    /// rounding floor if that is larger ([`SolveInfo::tol`]). Default 1e-13.
    pub tol: f64,
    /// Newton iterations allowed before [`ExactFlatMap::solve`] fails. Default 20.
    pub max_iter: usize,
    /// Also compute the 2-norm condition number of the Jacobian at the solution (one SVD
    /// of the 2N×2N matrix, ~10 ms at N = 128). Default false.
    pub condition_estimate: bool,
}

impl Default for ExactOptions {
    fn default() -> Self {
        ExactOptions { samples: 128, tol: 1e-13, max_iter: 20, condition_estimate: false }
    }
}

/// How the Newton solve of [`ExactFlatMap::solve`] went.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveInfo {
    /// Newton steps taken (0 when the §1 map already solves it, e.g. r = 0 or a hover).
    pub iterations: usize,
    /// `max_j |residual_j|` before each step and after the last (`iterations + 1` entries),
    /// dimensionless (see [`ExactOptions::tol`]).
    pub residual_history: Vec<f64>,
    /// `σ_max/σ_min` of the Jacobian at the solution, if asked for
    /// ([`ExactOptions::condition_estimate`]).
    pub condition_estimate: Option<f64>,
    /// The tolerance used: `max(opts.tol, 4 × rounding floor)`. The floor,
    /// `ε (1 + m_Q ‖r‖ Σ|D2| / mean‖G‖)`, is where rounding in the spectral second derivative
    /// stops Newton (≈ 1.9e-14 at N = 128, 3e-13 at N = 512 on the paper circle, r1, 0.3 Hz;
    /// the residual measured there stalls at 1.6e-14 and 2e-13).
    pub tol: f64,
    /// Fourier modes of R_d kept (k = 0..modes, at most N/2 + 1; see `ROT_MODE_CUTOFF`).
    pub modes: usize,
    /// Largest entry of R_d's Fourier coefficients with k ≥ 7N/16 (the top eighth of the
    /// modes): the resolution check.
    /// Rounding level (≤ 1e-15) when N resolves R_d; larger means more samples are needed.
    pub spectral_tail: f64,
    /// Smallest thrust `f_d = b3 · F` over the samples, N.
    pub min_thrust: f64,
    /// Largest thrust over the samples, N.
    pub max_thrust: f64,
}

/// The dynamically exact flat reference of a periodic load trajectory (control.md §7 (1)):
/// R_d(t), Ω_d, Ω̇_d and f_d such that `f_d R_d e3 = G − m_Q d²/dt²(R_d r)` at every t, to
/// rounding (‖b3 × F‖/‖F‖ ≤ 5e-13 between the samples on the paper circle, r1 and r2,
/// 0.05-0.3 Hz).
///
/// Built once by [`ExactFlatMap::solve`] (allocates); [`ExactFlatMap::eval`] and
/// [`ExactFlatMap::eval_with_derivatives`] do not allocate.
#[derive(Clone, Debug)]
pub struct ExactFlatMap {
    params: Params,
    period: f64,
    samples: usize,
    /// R_d(t) = Σ_k rot_cos[k] cos(ω_k t) − rot_sin[k] sin(ω_k t), ω_k = 2πk/P,
    /// k = 0..=K ≤ N/2 (one-sided, weights folded in; the Nyquist mode, for even N, as a
    /// cosine; modes past [`ROT_MODE_CUTOFF`] dropped).
    rot_cos: Vec<Matrix3<f64>>,
    rot_sin: Vec<Matrix3<f64>>,
    /// The same for x_L^d (world, m), only the modes above [`LOAD_MODE_CUTOFF`]:
    /// (ω_k, cos coefficient, sin coefficient).
    load: Vec<(f64, Vector3<f64>, Vector3<f64>)>,
    /// R_d at the samples τ_j, as solved.
    rot_samples: Vec<Matrix3<f64>>,
}

/// The load side of §1 from `[x_L, ẋ_L, …, x_L⁽⁴⁾]`: `[q_d, q̇_d, q̈_d]` (world) and
/// `G = m_Q(ẍ_S + g e3) + m_L(ẍ_L + g e3)` (world, N), `x_S = x_L − L q_d`.
fn load_side(p: &Params, d: &[Vector3<f64>; 5]) -> ([Vector3<f64>; 3], Vector3<f64>) {
    let ge3 = Vector3::new(0.0, 0.0, p.gravity);
    let a = Jet3::<3>::from_derivatives(&[d[2] + ge3, d[3], d[4]]);
    let q = (-a.normalize()).derivatives();
    let a_s = d[2] - q[2] * p.cable_length;
    let g = (a_s + ge3) * p.quad_mass + (d[2] + ge3) * p.load_mass;
    (q, g)
}

/// Per-sample data of the boundary-value problem that do not depend on the unknowns.
struct Sample {
    /// G at τ_j, world, N.
    g: Vector3<f64>,
    /// b3 of the §1 map (the Newton start), world, unit.
    b3_0: Vector3<f64>,
    /// Tangent basis at b3⁰: `e_a = b3⁰ × b1d/‖·‖`, `e_b = b3⁰ × e_a`.
    e_a: Vector3<f64>,
    e_b: Vector3<f64>,
    /// Heading b1d at τ_j, world, unit.
    b1d: Vector3<f64>,
}

/// R_d at one sample for given tangent coordinates, with the derivatives of b3 and of
/// `R_d r` with respect to (z1, z2).
struct Frame {
    rot: Matrix3<f64>,
    b3: Vector3<f64>,
    d_b3: [Vector3<f64>; 2],
    d_w: [Vector3<f64>; 2],
}

impl Sample {
    /// The data at time `t` (s): G from the jets, the §1 map's b3 and the tangent basis.
    fn at(p: &Params, traj: &dyn Trajectory, t: f64) -> Result<Sample> {
        let d = traj.derivatives(t);
        let b1d = traj.yaw_direction(t);
        // The §1 map starts the solve: where it is refused (non-finite derivatives or heading,
        // free fall, b1d parallel to the thrust, ...) its refusal names the cause.
        let start = flat_reference(p, &d, &b1d, false);
        if !start.is_finite() {
            return Err(crate::control::refusal::refused_reference(p, traj, t, &start));
        }
        let (_, g) = load_side(p, &[d[0], d[1], d[2], d[3], d[4]]);
        let b3_0 = start.rot_d.column(2).into_owned();
        let e_a = b3_0.cross(&b1d);
        if !(e_a.norm() > 1e-6 && g.norm() > 0.0) {
            return Err(Error::invalid(
                "trajectory",
                format!(
                    "b3 = {}, b1d = {} (‖b3 × b1d‖ = {:e}) at t = {t} s",
                    crate::error::fmt_vec(b3_0.as_slice()),
                    crate::error::fmt_vec(b1d.as_slice()),
                    e_a.norm()
                ),
                "a reference whose thrust direction b3 (the §1 map's) is not parallel to the heading b1d (‖b3 × b1d‖ > 1e-6)",
            ));
        }
        let e_a = e_a.normalize();
        Ok(Sample { g, b3_0, e_a, e_b: b3_0.cross(&e_a), b1d })
    }

    /// `b3 = normalize(b3⁰ + z1 e_a + z2 e_b)`, `b1 = (b1d − (b3·b1d) b3)/‖·‖`
    /// (= −b3 × (b3 × b1d)/‖b3 × b1d‖, §1), `b2 = b3 × b1`, and their z-derivatives.
    fn frame(&self, z: [f64; 2], r: &Vector3<f64>) -> Frame {
        let e = [self.e_a, self.e_b];
        let u = self.b3_0 + e[0] * z[0] + e[1] * z[1];
        let nu = u.norm();
        let b3 = u / nu;
        let d_b3 = e.map(|ei| (ei - b3 * b3.dot(&ei)) / nu);
        let c = b3.dot(&self.b1d);
        let v = self.b1d - b3 * c;
        let nv = v.norm();
        let b1 = v / nv;
        let b2 = b3.cross(&b1);
        let d_w = d_b3.map(|db3| {
            let dv = -b3 * db3.dot(&self.b1d) - db3 * c;
            let db1 = (dv - b1 * b1.dot(&dv)) / nv;
            let db2 = db3.cross(&b1) + b3.cross(&db1);
            db1 * r.x + db2 * r.y + db3 * r.z
        });
        Frame { rot: Matrix3::from_columns(&[b1, b2, b3]), b3, d_b3, d_w }
    }
}

/// The discretised boundary-value problem of control.md §7 (1).
struct Problem {
    samples: Vec<Sample>,
    /// First row of the circulant spectral second-derivative matrix:
    /// `(D2 w)_j = Σ_k d2[(j − k) mod N] w_k`, 1/s².
    d2: Vec<f64>,
    m_q: f64,
    r: Vector3<f64>,
    /// `mean_j ‖G_j‖`, N: the residual's scale.
    scale: f64,
}

/// `cos(2π m/N)` and `sin(2π m/N)`, m = 0..N.
fn twiddles(n: usize) -> (Vec<f64>, Vec<f64>) {
    (0..n).map(|m| (TAU * m as f64 / n as f64).sin_cos()).map(|(s, c)| (c, s)).unzip()
}

/// One-sided Fourier weights: 1 for k = 0 and the Nyquist mode (even N), else 2.
fn weight(k: usize, n: usize) -> f64 {
    if k == 0 || 2 * k == n {
        1.0
    } else {
        2.0
    }
}

impl Problem {
    fn new(p: &Params, traj: &dyn Trajectory, n: usize, period: f64) -> Result<Self> {
        let samples = (0..n).map(|j| Sample::at(p, traj, period * j as f64 / n as f64)).collect::<Result<Vec<_>>>()?;
        // d2[m] = (1/N) Σ_{k=1..N/2} w_k (−ω_k²) cos(2πkm/N): the second derivative of the
        // trigonometric interpolant at the samples (Nyquist mode as a cosine).
        let (cos, _) = twiddles(n);
        let w0 = TAU / period;
        let mut d2: Vec<f64> = (0..n)
            .map(|m| (1..=n / 2).map(|k| -weight(k, n) * (w0 * k as f64).powi(2) * cos[(k * m) % n]).sum::<f64>() / n as f64)
            .collect();
        // Rows sum to zero exactly, so a constant R_d r has no spurious acceleration
        // (otherwise ~1e-12 at N = 128: a hover would tilt by that much).
        d2[0] = -d2[1..].iter().sum::<f64>();
        let scale = samples.iter().map(|s| s.g.norm()).sum::<f64>() / n as f64;
        Ok(Problem { samples, d2, m_q: p.quad_mass, r: p.offset, scale })
    }

    /// The rounding floor of the residual: `ε (1 + m_Q ‖r‖ Σ_m |d2[m]| / scale)`, ε the
    /// machine epsilon. The spectral second derivative amplifies the rounding of R_d r by
    /// up to Σ|d2| ~ ω_{N/2}²/2, so the floor grows like N²/P² (1.9e-14 at N = 128 on the
    /// 0.3 Hz circle with r1, where the residual stalls at 1.6e-14; 3e-13 at N = 512).
    fn rounding_floor(&self) -> f64 {
        let amplification = self.d2.iter().map(|x| x.abs()).sum::<f64>();
        f64::EPSILON * (1.0 + self.m_q * self.r.norm() * amplification / self.scale)
    }

    fn n(&self) -> usize {
        self.samples.len()
    }

    fn frames(&self, z: &DVector<f64>) -> Vec<Frame> {
        self.samples.iter().enumerate().map(|(j, s)| s.frame([z[2 * j], z[2 * j + 1]], &self.r)).collect()
    }

    /// `F_j = G_j − m_Q (D2 (R r))_j`, world, N.
    fn forces(&self, frames: &[Frame]) -> Vec<Vector3<f64>> {
        let n = self.n();
        let w: Vec<Vector3<f64>> = frames.iter().map(|f| f.rot * self.r).collect();
        (0..n)
            .map(|j| {
                // Σ_k d2[j − k] (w_k − w_j): the rows sum to zero, and differencing first
                // rounds relative to the variation of R_d r rather than to its size.
                let acc = (0..n).fold(Vector3::zeros(), |acc, k| acc + (w[k] - w[j]) * self.d2[(j + n - k) % n]);
                self.samples[j].g - acc * self.m_q
            })
            .collect()
    }

    /// `[(b3 × F)·e_a, (b3 × F)·e_b]_j / scale`, stacked.
    fn residual(&self, frames: &[Frame], forces: &[Vector3<f64>]) -> DVector<f64> {
        DVector::from_fn(2 * self.n(), |i, _| {
            let (s, f) = (&self.samples[i / 2], &frames[i / 2]);
            let e = if i % 2 == 0 { s.e_a } else { s.e_b };
            f.b3.cross(&forces[i / 2]).dot(&e) / self.scale
        })
    }

    /// The analytic Jacobian of [`Problem::residual`] in z:
    /// `∂(b3_j × F_j)/∂z_k = δ_jk ∂b3_j/∂z × F_j − m_Q d2[j − k] b3_j × ∂(R_k r)/∂z`.
    fn jacobian(&self, frames: &[Frame], forces: &[Vector3<f64>]) -> DMatrix<f64> {
        let n = self.n();
        let mut jac = DMatrix::zeros(2 * n, 2 * n);
        for j in 0..n {
            let s = &self.samples[j];
            let e_t = Matrix2x3::from_rows(&[s.e_a.transpose(), s.e_b.transpose()]);
            let proj = e_t * hat(&frames[j].b3) * (-self.m_q / self.scale);
            for k in 0..n {
                let c = self.d2[(j + n - k) % n];
                for i in 0..2 {
                    let col = proj * frames[k].d_w[i] * c;
                    jac[(2 * j, 2 * k + i)] = col.x;
                    jac[(2 * j + 1, 2 * k + i)] = col.y;
                }
            }
            for i in 0..2 {
                let col = e_t * frames[j].d_b3[i].cross(&forces[j]) / self.scale;
                jac[(2 * j, 2 * j + i)] += col.x;
                jac[(2 * j + 1, 2 * j + i)] += col.y;
            }
        }
        jac
    }
}

/// Refuses non-finite trajectory values and headings at a sample.
fn check_sample(t: f64, d: &[Vector3<f64>; 7], b1d: &Vector3<f64>) -> Result<()> {
    if d.iter().chain(core::iter::once(b1d)).all(|v| v.iter().all(|x| x.is_finite())) {
        Ok(())
    } else {
        Err(Error::invalid("trajectory", format!("non-finite derivatives or heading at t = {t} s"), "finite"))
    }
}

fn max_abs(v: &DVector<f64>) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

impl ExactFlatMap {
    /// Solves the exact flat map of control.md §7 (1) for the periodic reference `traj`
    /// with parameters `p` (offset `p.offset`, body, m).
    ///
    /// The period P (s) is `traj.period()`; the heading b1d at each sample is
    /// `traj.yaw_direction(τ_j)` (a time-varying heading is therefore differentiated
    /// exactly, through the series, where §1 treats it as constant). Unknowns: two tangent coordinates per sample around the
    /// §1 map's b3 ([`flat_reference`]); `d²/dt²(R_d r)` by the spectral second derivative
    /// at the samples; residual `[(b3 × F)·e_a, (b3 × F)·e_b]_j / mean‖G‖`; Newton with the
    /// analytic dense 2N×2N Jacobian and an LU solve until the residual's max-norm is below
    /// `opts.tol`. Then the nine entries of R_d at the samples are transformed to a Fourier
    /// series. Cost O(N²) memory and O(N³) time per iteration (N = 128: a few ms).
    ///
    /// Errors: [`Error::Invalid`] for bad options, a reference without a period (this solve
    /// handles periodic references only; [`finite::FiniteExactFlatMap`] those at rest outside
    /// a finite interval), non-finite trajectory values, b3
    /// parallel to the heading, a singular Jacobian, Newton not converging within
    /// `opts.max_iter` iterations, or a negative thrust on the solution.
    pub fn solve(p: &Params, traj: &dyn Trajectory, opts: &ExactOptions) -> Result<(ExactFlatMap, SolveInfo)> {
        let n = opts.samples;
        if !(8..=1024).contains(&n) {
            return Err(Error::invalid("samples", n, "in 8..=1024"));
        }
        if !(opts.tol.is_finite() && opts.tol > 0.0) {
            return Err(Error::invalid("tol", opts.tol, "finite and > 0"));
        }
        let period = traj.period().ok_or_else(|| {
            Error::invalid(
                "trajectory",
                "a reference with period() = None",
                "a periodic reference (Circle, Hover, or period() = Some(P)); \
                 ExactFlatMap solves periodic references only (one at rest outside [t0, t1]: \
                 exact::finite::FiniteExactFlatMap)",
            )
        })?;
        if !(period.is_finite() && period > 0.0) {
            return Err(Error::invalid("trajectory.period()", period, "finite and > 0 s"));
        }
        crate::trajectory::check_period(traj, period)?;
        let problem = Problem::new(p, traj, n, period)?;

        let floor = problem.rounding_floor();
        let tol = opts.tol.max(FLOOR_FACTOR * floor);
        let mut z = DVector::zeros(2 * n);
        let mut history = Vec::new();
        let (frames, forces) = loop {
            let frames = problem.frames(&z);
            let forces = problem.forces(&frames);
            let res = problem.residual(&frames, &forces);
            let norm = max_abs(&res);
            history.push(norm);
            if norm < tol {
                break (frames, forces);
            }
            let iterations = history.len() - 1;
            if iterations >= opts.max_iter || !norm.is_finite() {
                return Err(Error::invalid(
                    "trajectory",
                    format!(
                        "Newton residual {norm:.2e} after {iterations} iterations \
                         (history {})",
                        history.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(", ")
                    ),
                    format!(
                        "a reference on which the exact flat map converges to tol = {:.1e} \
                         within max_iter = {} (try more samples, a looser tol or a slower reference)",
                        tol, opts.max_iter
                    ),
                ));
            }
            let jac = problem.jacobian(&frames, &forces);
            let step = jac.lu().solve(&res).ok_or_else(|| {
                Error::invalid(
                    "trajectory",
                    format!("a singular Newton Jacobian at iteration {iterations}"),
                    "a reference whose exact flat map is locally unique",
                )
            })?;
            z -= step;
        };

        let thrust: Vec<f64> = frames.iter().zip(&forces).map(|(f, force)| f.b3.dot(force)).collect();
        let min_thrust = thrust.iter().copied().fold(f64::INFINITY, f64::min);
        let max_thrust = thrust.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if min_thrust.is_nan() || min_thrust <= 0.0 {
            return Err(Error::invalid(
                "trajectory",
                format!("a minimum thrust f_d = {min_thrust:e} N on the exact reference"),
                "a reference with positive thrust everywhere",
            ));
        }
        let condition_estimate = opts.condition_estimate.then(|| {
            let sv = problem.jacobian(&frames, &forces).singular_values();
            sv.max() / sv.min()
        });

        let rot_samples: Vec<Matrix3<f64>> = frames.iter().map(|f| f.rot).collect();
        let (mut rot_cos, mut rot_sin) = fourier(&rot_samples);
        let size = |k: usize| rot_cos[k].amax().max(rot_sin[k].amax());
        let spectral_tail = (7 * n / 16..rot_cos.len()).map(size).fold(0.0, f64::max);
        let keep = (0..rot_cos.len()).rfind(|&k| size(k) > ROT_MODE_CUTOFF).unwrap_or(0) + 1;
        rot_cos.truncate(keep);
        rot_sin.truncate(keep);
        let x_l: Vec<Vector3<f64>> = (0..n).map(|j| traj.derivatives(period * j as f64 / n as f64)[0]).collect();
        let (x_cos, x_sin) = fourier(&x_l);
        let biggest = x_cos.iter().chain(&x_sin).fold(0.0f64, |m, v| m.max(v.norm()));
        let w0 = TAU / period;
        let load = (0..x_cos.len())
            .filter(|&k| x_cos[k].norm().max(x_sin[k].norm()) > LOAD_MODE_CUTOFF * biggest)
            .map(|k| (w0 * k as f64, x_cos[k], x_sin[k]))
            .collect();
        let map = ExactFlatMap { params: *p, period, samples: n, rot_cos, rot_sin, load, rot_samples };
        let info = SolveInfo {
            iterations: history.len() - 1,
            residual_history: history,
            condition_estimate,
            tol,
            modes: keep,
            spectral_tail,
            min_thrust,
            max_thrust,
        };
        Ok((map, info))
    }

    /// The period P of the reference, s.
    pub fn period(&self) -> f64 {
        self.period
    }

    /// The number of samples N per period.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// R_d at the samples `τ_j = jP/N` as solved (body to world).
    pub fn rot_samples(&self) -> &[Matrix3<f64>] {
        &self.rot_samples
    }

    /// `[R_d, Ṙ_d, R̈_d](t)` from the Fourier series `R⁽ᵈ⁾(t) = Re Σ C_k (iω_k)ᵈ e^{iω_k t}`,
    /// not re-orthonormalised; `e^{iω_k t}` by the recurrence `e^{iω_{k+1} t} = e^{iω_k t} e^{iω_1 t}`.
    fn rot_series(&self, t: f64) -> [Matrix3<f64>; 3] {
        let w0 = TAU / self.period;
        let (s1, c1) = (w0 * t.rem_euclid(self.period)).sin_cos();
        let (mut c, mut s) = (1.0, 0.0);
        let mut out = [Matrix3::zeros(); 3];
        for (k, (a, b)) in self.rot_cos.iter().zip(&self.rot_sin).enumerate() {
            let w = w0 * k as f64;
            let v = a * c - b * s;
            out[0] += v;
            out[1] -= (a * s + b * c) * w;
            out[2] -= v * (w * w);
            (c, s) = (c * c1 - s * s1, s * c1 + c * s1);
        }
        out
    }

    /// `[x_L^d, ẋ_L^d, …, x_L^d⁽⁴⁾](t)` from the stored Fourier series of the load
    /// trajectory, world, m/sᵏ.
    fn load_series(&self, t: f64) -> [Vector3<f64>; 5] {
        let tt = t.rem_euclid(self.period);
        let mut d = [Vector3::zeros(); 5];
        for (w, a, b) in &self.load {
            // dⁿ/dtⁿ (a cos θ − b sin θ) with (cos θ, sin θ) → ω(−sin θ, cos θ) per order.
            let (mut s, mut c) = (w * tt).sin_cos();
            let mut wn = 1.0;
            for dn in d.iter_mut() {
                *dn += (a * c - b * s) * wn;
                (c, s) = (-s, c);
                wn *= w;
            }
        }
        d
    }

    /// The exact flat reference at time `t` (s), the load side (`x_l`, `v_l`, `a_l`,
    /// `q_d` and its derivatives, G) from the Fourier series of x_L^d sampled at
    /// construction. That series is exact (to rounding) for trigonometric polynomials
    /// with harmonics below N/2 (Circle, Hover, commensurate Lissajous); for other
    /// periodic references prefer [`ExactFlatMap::eval_with_derivatives`].
    /// Allocation-free. See [`ExactFlatMap::eval_with_derivatives`] for the fields.
    pub fn eval(&self, t: f64) -> FlatReference {
        self.assemble(t, &self.load_series(t))
    }

    /// The exact flat reference at time `t` (s) with the load side from the caller's
    /// `derivs = [x_L^d, …, x_L^d⁽⁶⁾](t)` (world, m/sᵏ, as [`Trajectory::derivatives`] of
    /// the trajectory solved for; orders 0-4 are used), through jets as in §1.
    ///
    /// - `rot_d`: the Fourier series of R_d at t, re-orthonormalised (body to world);
    /// - `omega_d = vee(R_dᵀ Ṙ_d)` (body, rad/s);
    /// - `omega_d_dot = vee(skew(Ṙ_dᵀ Ṙ_d + R_dᵀ R̈_d)) = vee(R_dᵀ R̈_d)` (body, rad/s²;
    ///   `Ṙ_dᵀ Ṙ_d` is symmetric);
    /// - `thrust_d = b3 · F`, `F = G − m_Q R̈_d r` (N; eq. 15-16 without eq. 17);
    /// - `x_q = x_L^d − L q_d − R_d r` (eq. 1, world, m).
    ///
    /// Allocation-free.
    pub fn eval_with_derivatives(&self, t: f64, derivs: &[Vector3<f64>; 7]) -> FlatReference {
        self.assemble(t, &[derivs[0], derivs[1], derivs[2], derivs[3], derivs[4]])
    }

    fn assemble(&self, t: f64, d: &[Vector3<f64>; 5]) -> FlatReference {
        let [rot, rot1, rot2] = self.rot_series(t);
        reference_from(&self.params, d, &[rot, rot1, rot2])
    }

    /// The thrust vector `F = G − m_Q R̈_d r` at t (world, N), G from the load series and
    /// R̈_d from the Fourier series of R_d.
    #[cfg(test)]
    fn thrust_vector(&self, t: f64) -> Vector3<f64> {
        let (_, g) = load_side(&self.params, &self.load_series(t));
        g - self.rot_series(t)[2] * self.params.offset * self.params.quad_mass
    }
}

/// The flat reference from the load's derivatives `d = [x_L^d, …, x_L^d⁽⁴⁾]` (world) and
/// `[R_d, Ṙ_d, R̈_d]` (not yet orthonormal): the fields of
/// [`ExactFlatMap::eval_with_derivatives`]. Allocation-free.
fn reference_from(p: &Params, d: &[Vector3<f64>; 5], rots: &[Matrix3<f64>; 3]) -> FlatReference {
    let [rot, rot1, rot2] = rots;
    let (q, g) = load_side(p, d);
    let rot_d = reorthonormalize(rot);
    let rt = rot_d.transpose();
    let force = g - rot2 * p.offset * p.quad_mass;
    FlatReference {
        x_l: d[0],
        v_l: d[1],
        a_l: d[2],
        q_d: q[0],
        q_d_dot: q[1],
        q_d_ddot: q[2],
        x_q: d[0] - q[0] * p.cable_length - rot_d * p.offset,
        rot_d,
        omega_d: vee(&(rt * rot1)),
        omega_d_dot: vee(&(rt * rot2)),
        thrust_d: rot_d.column(2).dot(&force),
    }
}

/// One-sided real Fourier coefficients of N samples `x_j = x(jP/N)`:
/// `x(t) = Σ_{k=0..N/2} cos_k cos(ω_k t) − sin_k sin(ω_k t)`, with `cos_k + i sin_k =
/// w_k C_k`, `C_k = (1/N) Σ_j x_j e^{−2πi jk/N}` and `w_k` = 1 (k = 0, Nyquist) or 2.
/// O(N²), fine for N ≤ 1024 once per construction.
fn fourier<T>(x: &[T]) -> (Vec<T>, Vec<T>)
where
    T: Copy + core::ops::Mul<f64, Output = T> + core::ops::Add<Output = T>,
{
    let n = x.len();
    let (cos, sin) = twiddles(n);
    (0..=n / 2)
        .map(|k| {
            let w = weight(k, n) / n as f64;
            let (mut re, mut im) = (x[0] * 0.0, x[0] * 0.0);
            for (j, xj) in x.iter().enumerate() {
                let m = (j * k) % n;
                re = re + *xj * cos[m];
                im = im + *xj * (-sin[m]);
            }
            // The Nyquist mode of real samples is a pure cosine.
            let im = if 2 * k == n { im * 0.0 } else { im };
            (re * w, im * w)
        })
        .unzip()
}

pub mod finite;

#[cfg(test)]
mod tests;

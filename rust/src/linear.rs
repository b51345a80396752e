//! Exact linearisation on the manifold: Jacobians of the taut dynamics and of one RK4 +
//! projection step, the closed loop's sample Jacobian (state and controller memory), its
//! eigenvalues at hover and the Floquet multipliers of a periodic reference.
//!
//! Every derivative is exact: forward-mode automatic differentiation with dual numbers
//! (`num_dual::Dual64`) through the same generic code the simulator runs in `f64`
//! ([`taut_derivative`], [`step_taut`], [`GeometricController::steps_generic`]); no finite
//! differences, no second copy of the equations.
//!
//! ## Tangent coordinates (16)
//!
//! | index | name | meaning |
//! |---|---|---|
//! | 0-2 | `x_L.x` … | `δx_L`, m, world |
//! | 3-5 | `v_L.x` … | `δv_L`, m/s, world |
//! | 6-7 | `q.b1`, `q.b2` | `δq = a b1 + b b2 ∈ T_qS²` |
//! | 8-9 | `omega.b1`, `omega.b2` | `δω = c b1 + d b2 − (ω·δq) q` (keeps `ω·q = 0`), rad/s |
//! | 10-12 | `theta.x` … | `δθ`: `R exp(hat(δθ))`, body, rad |
//! | 13-15 | `Omega.x` … | `δΩ`, rad/s, body |
//!
//! The basis of `T_qS²` ([`sphere_basis`]): `e` the world axis with the smallest `|q_i|` (the
//! first of equals), `b1 = (e − (e·q) q)/|…|`, `b2 = q × b1`. Input coordinates (4): `δf`
//! (N), `δM` (N m, body). A tangent vector at `x` is [`tangent_vector`] `E(x) ζ` in the
//! 24-entry embedding; [`coordinates`] `P(x)` reads it back (`P E = I`).
//!
//! The continuous `A` is the derivative of the flow in this moving frame,
//! `A ζ = P(x) (DF(x) E(x) ζ − D(E ζ)(x) F(x))` (the Lie bracket of the frame with the vector
//! field `F`), so that one step's Jacobian is `Φ(dt) = I + dt A + O(dt²)`; at an equilibrium
//! it is the plain `P DF E`. A step's Jacobian maps the coordinates at the start state to
//! those at the end state.

use crate::cancel::{Cancel, NEVER, POLL_EVERY};
use crate::control::{held_point, GeometricController, Memory, W2};
use crate::dynamics::{step_taut, taut_derivative};
use crate::error::{check_finite, check_positive, fmt_real, Error, Result};
use crate::flatness::FlatReference;
use crate::math::{c, hat, re, vee, Real};
use crate::params::Params;
use crate::state::{TautState, MANIFOLD_TOL};
use nalgebra::{Complex, DMatrix, DVector, Matrix3, SMatrix, SVector, Scalar, Vector3};
use num_dual::Dual64;

/// Number of tangent coordinates of the taut state.
pub const TANGENT_DIM: usize = 16;

/// Number of input coordinates `(f, M)`.
pub const INPUT_DIM: usize = 4;

/// The names of the tangent coordinates, in order (see the module documentation).
pub const TANGENT_NAMES: [&str; TANGENT_DIM] = [
    "x_L.x", "x_L.y", "x_L.z", "v_L.x", "v_L.y", "v_L.z", "q.b1", "q.b2", "omega.b1", "omega.b2", "theta.x", "theta.y", "theta.z",
    "Omega.x", "Omega.y", "Omega.z",
];

/// The names of the input coordinates: thrust (N) and moment (N m, body).
pub const INPUT_NAMES: [&str; INPUT_DIM] = ["f", "M.x", "M.y", "M.z"];

/// Tangent coordinates of a taut state.
pub type Tangent = SVector<f64, TANGENT_DIM>;

/// The basis `[b1, b2]` of `T_qS²` (world, unit, `b2 = q × b1`): `e` the world axis with the
/// smallest `|q_i|` (the first of equals), `b1 = (e − (e·q) q)/|e − (e·q) q|`.
pub fn sphere_basis<T: Real>(q: &Vector3<T>) -> [Vector3<T>; 2] {
    let (a, b, d) = (re(q.x).abs(), re(q.y).abs(), re(q.z).abs());
    let i = if a <= b && a <= d {
        0
    } else if b <= d {
        1
    } else {
        2
    };
    let e = Vector3::<T>::ith(i, T::one());
    let b1 = e - q * q.dot(&e);
    let b1 = b1 / b1.norm();
    [b1, q.cross(&b1)]
}

/// The tangent vector `E(s) ζ` at `s` (in the 24-entry embedding, as a [`TautState`] of
/// velocities) of the coordinates `z`.
pub fn tangent_vector<T: Real>(s: &TautState<T>, z: &Tangent) -> TautState<T> {
    let v = |i: usize| Vector3::new(c::<T>(z[i]), c(z[i + 1]), c(z[i + 2]));
    let [b1, b2] = sphere_basis(&s.q);
    let xi = b1 * c::<T>(z[6]) + b2 * c::<T>(z[7]);
    let eta = b1 * c::<T>(z[8]) + b2 * c::<T>(z[9]) - s.q * s.omega.dot(&xi);
    TautState { x_l: v(0), v_l: v(3), q: xi, omega: eta, rot: s.rot * hat(&v(10)), big_omega: v(13) }
}

/// The coordinates `P(s) v` of the embedding vector `v` at `s` (exact for tangent vectors:
/// `coordinates(s, tangent_vector(s, z)) = z`).
pub fn coordinates(s: &TautState, v: &TautState) -> Tangent {
    let [b1, b2] = sphere_basis(&s.q);
    let th = vee(&(s.rot.transpose() * v.rot));
    let mut z = Tangent::zeros();
    z.fixed_rows_mut::<3>(0).copy_from(&v.x_l);
    z.fixed_rows_mut::<3>(3).copy_from(&v.v_l);
    z[6] = b1.dot(&v.q);
    z[7] = b2.dot(&v.q);
    z[8] = b1.dot(&v.omega);
    z[9] = b2.dot(&v.omega);
    z.fixed_rows_mut::<3>(10).copy_from(&th);
    z.fixed_rows_mut::<3>(13).copy_from(&v.big_omega);
    z
}

/// The coordinates at `x` of the nearby state `y` (the chart `y ↦ P(x)(y − x)`, with
/// `vee(R_xᵀ R_y)` for the attitude); zero at `y = x`, derivative [`coordinates`].
pub fn difference(x: &TautState, y: &TautState) -> Tangent {
    let d = TautState {
        x_l: y.x_l - x.x_l,
        v_l: y.v_l - x.v_l,
        q: y.q - x.q,
        omega: y.omega - x.omega,
        rot: y.rot,
        big_omega: y.big_omega - x.big_omega,
    };
    coordinates(x, &d)
}

/// The state at the coordinates `z` from `x`: `x_L + δx_L`, `v_L + δv_L`, `q` normalised
/// after `q + δq`, `ω + δω` made perpendicular to it, `R exp(hat(δθ))`, `Ω + δΩ`. Its
/// derivative at `z = 0` is [`tangent_vector`].
pub fn retract(x: &TautState, z: &Tangent) -> TautState {
    let e = tangent_vector(x, z);
    let q = (x.q + e.q).normalize();
    let omega = x.omega + e.omega;
    let th = Vector3::new(z[10], z[11], z[12]);
    TautState {
        x_l: x.x_l + e.x_l,
        v_l: x.v_l + e.v_l,
        q,
        omega: omega - q * q.dot(&omega),
        rot: x.rot * *nalgebra::Rotation3::new(th).matrix(),
        big_omega: x.big_omega + e.big_omega,
    }
}

fn zip3<A: Scalar + Copy, B: Scalar + Copy, C: Scalar>(a: &Vector3<A>, b: &Vector3<B>, f: impl Fn(A, B) -> C) -> Vector3<C> {
    Vector3::new(f(a.x, b.x), f(a.y, b.y), f(a.z, b.z))
}

/// The dual state with real part `s` and derivative part `d`.
fn seed(s: &TautState, d: &TautState) -> TautState<Dual64> {
    let f = Dual64::new;
    TautState {
        x_l: zip3(&s.x_l, &d.x_l, f),
        v_l: zip3(&s.v_l, &d.v_l, f),
        q: zip3(&s.q, &d.q, f),
        omega: zip3(&s.omega, &d.omega, f),
        rot: Matrix3::from_fn(|i, j| Dual64::new(s.rot[(i, j)], d.rot[(i, j)])),
        big_omega: zip3(&s.big_omega, &d.big_omega, f),
    }
}

/// The derivative part of a dual state.
fn eps(x: &TautState<Dual64>) -> TautState {
    let e = |v: &Vector3<Dual64>| v.map(|d| d.eps);
    TautState { x_l: e(&x.x_l), v_l: e(&x.v_l), q: e(&x.q), omega: e(&x.omega), rot: x.rot.map(|d| d.eps), big_omega: e(&x.big_omega) }
}

fn lift(s: &TautState) -> TautState<Dual64> {
    seed(
        s,
        &TautState {
            x_l: Vector3::zeros(),
            v_l: Vector3::zeros(),
            q: Vector3::zeros(),
            omega: Vector3::zeros(),
            rot: Matrix3::zeros(),
            big_omega: Vector3::zeros(),
        },
    )
}

fn dual_input(thrust: f64, moment: &Vector3<f64>, k: Option<usize>) -> (Dual64, Vector3<Dual64>) {
    let d = |i: usize| if k == Some(i) { 1.0 } else { 0.0 };
    (Dual64::new(thrust, d(0)), Vector3::new(Dual64::new(moment.x, d(1)), Dual64::new(moment.y, d(2)), Dual64::new(moment.z, d(3))))
}

fn check_point(s: &TautState, thrust: f64, moment: &Vector3<f64>) -> Result<()> {
    s.check_manifold(MANIFOLD_TOL)?;
    check_finite("thrust", &[thrust])?;
    check_finite("moment", moment.as_slice())
}

/// The continuous linearisation at `(s, f, M)`: `A` (16 × 16) and `B` (16 × 4) with
/// `ζ̇ = A ζ + B δu` in the tangent coordinates of the module documentation (1/s; `B` in
/// coordinate units per N and per N m). `thrust` N, `moment` N m body.
pub fn linearize(p: &Params, s: &TautState, thrust: f64, moment: &Vector3<f64>) -> Result<(SMatrix<f64, 16, 16>, SMatrix<f64, 16, 4>)> {
    check_point(s, thrust, moment)?;
    let (f0, m0) = dual_input(thrust, moment, None);
    let field = taut_derivative(p, s, thrust, moment).0;
    let mut a = SMatrix::<f64, 16, 16>::zeros();
    for j in 0..TANGENT_DIM {
        let e = Tangent::ith(j, 1.0);
        let df = eps(&taut_derivative(p, &seed(s, &tangent_vector(s, &e)), f0, &m0).0);
        let de = eps(&tangent_vector(&seed(s, &field), &e));
        a.set_column(j, &(coordinates(s, &df) - coordinates(s, &de)));
    }
    let mut b = SMatrix::<f64, 16, 4>::zeros();
    for k in 0..INPUT_DIM {
        let (f, m) = dual_input(thrust, moment, Some(k));
        b.set_column(k, &coordinates(s, &eps(&taut_derivative(p, &lift(s), f, &m).0)));
    }
    finite_result("the Jacobians (A, B) at this state and input", &[a.as_slice(), b.as_slice()])?;
    Ok((a, b))
}

/// Refuses a result with a non-finite entry: finite inputs so large that the dynamics
/// overflow (thrust 1e308, say) must not come back as NaN.
fn finite_result(what: &str, parts: &[&[f64]]) -> Result<()> {
    match parts.iter().flat_map(|x| x.iter()).find(|x| !x.is_finite()) {
        None => Ok(()),
        Some(x) => Err(Error::invalid(what, *x, "finite (the state, input or dt overflow the dynamics)")),
    }
}

/// One RK4 + projection step ([`step_taut`]) of `dt` (s) from `s` with `(f, M)` held, and
/// its exact Jacobians: `Φ` (16 × 16, coordinates at `s` → coordinates at the end state) and
/// `Γ` (16 × 4, input → coordinates at the end state). Returns `(end state, Φ, Γ)`.
pub fn step_jacobian(
    p: &Params,
    s: &TautState,
    thrust: f64,
    moment: &Vector3<f64>,
    dt: f64,
) -> Result<(TautState, SMatrix<f64, 16, 16>, SMatrix<f64, 16, 4>)> {
    check_point(s, thrust, moment)?;
    check_positive("dt", dt)?;
    let y = step_taut(p, s, thrust, moment, dt);
    let (f0, m0) = dual_input(thrust, moment, None);
    let mut phi = SMatrix::<f64, 16, 16>::zeros();
    for j in 0..TANGENT_DIM {
        let x = seed(s, &tangent_vector(s, &Tangent::ith(j, 1.0)));
        phi.set_column(j, &coordinates(&y, &eps(&step_taut(p, &x, f0, &m0, dt))));
    }
    let mut gamma = SMatrix::<f64, 16, 4>::zeros();
    for k in 0..INPUT_DIM {
        let (f, m) = dual_input(thrust, moment, Some(k));
        gamma.set_column(k, &coordinates(&y, &eps(&step_taut(p, &lift(s), f, &m, dt))));
    }
    finite_result("the step's Jacobians (Phi, Gamma) and end state", &[phi.as_slice(), gamma.as_slice(), &y.to_array()])?;
    Ok((y, phi, gamma))
}

/// Which parts of the controller's [`Memory`] its next output reads: Step 4's `W2c` (with
/// [`W2::Previous`]) and the previous input (with the hold compensation).
fn memory_parts(ctrl: &GeometricController) -> (bool, bool) {
    (ctrl.w2() == W2::Previous, ctrl.hold_compensation())
}

/// The names of the closed loop's coordinates for `ctrl`: [`TANGENT_NAMES`], then `W2c.x`,
/// `W2c.y`, `W2c.z` (rad/s², body) if the controller reads its previous `W2c`, then
/// `prev_f`, `prev_M.x`, `prev_M.y`, `prev_M.z` (N, N m body) if it reads its previous input.
pub fn loop_names(ctrl: &GeometricController) -> Vec<String> {
    let (w, u) = memory_parts(ctrl);
    let mut names: Vec<String> = TANGENT_NAMES.iter().map(|s| s.to_string()).collect();
    if w {
        names.extend(["W2c.x", "W2c.y", "W2c.z"].map(String::from));
    }
    if u {
        names.extend(["prev_f", "prev_M.x", "prev_M.y", "prev_M.z"].map(String::from));
    }
    names
}

/// The time at which the controller evaluates its law for the sample at `t` (s) and its
/// feed-forward there (`t + dt/2` with the hold compensation).
fn law_reference(ctrl: &GeometricController, t: f64, dt: f64) -> (f64, FlatReference) {
    let t_law = if ctrl.hold_compensation() { t + 0.5 * dt } else { t };
    (t, ctrl.reference(t_law))
}

/// One closed-loop sample in the scalar `T`, as the simulator makes it: the controller at
/// `t` (s, with its feed-forward `fr` from [`law_reference`]) on `s` with the memory `(w2c, input)` (held for `dt` s, with its hold
/// compensation if on), then one [`step_taut`] of the plant `p`. Returns the next state,
/// the next `W2c` and the applied input.
fn sample<T: Real>(
    p: &Params,
    ctrl: &GeometricController,
    (t, fr): (f64, &FlatReference),
    s: &TautState<T>,
    w2c: Option<Vector3<T>>,
    input: Option<(T, Vector3<T>)>,
    dt: f64,
) -> Result<(TautState<T>, Vector3<T>, (T, Vector3<T>))> {
    let (t_law, s_law) = if ctrl.hold_compensation() { held_point(ctrl.model(), t, s, dt, input) } else { (t, *s) };
    let out = ctrl.steps_generic(t_law, fr, &s_law, w2c)?;
    let y = step_taut(p, s, out.thrust, &out.moment, dt);
    Ok((y, out.w2c, (out.thrust, out.moment)))
}

/// The Jacobian of one closed-loop sample and where the sample goes.
#[derive(Debug, Clone)]
pub struct SampleJacobian {
    /// `∂(state', memory')/∂(state, memory)` in the coordinates [`loop_names`] (state
    /// coordinates at the start state in, at the end state out).
    pub matrix: DMatrix<f64>,
    /// The state after the sample.
    pub next_state: TautState,
    /// The controller's memory after the sample.
    pub next_memory: Memory,
}

/// The exact Jacobian of one closed-loop sample of `ctrl` on the plant `p` at time `t` (s),
/// state `s` and memory `mem`, the input held for `dt` (s) (see [`loop_names`] for the
/// coordinates). A memory part the controller reads but `mem` lacks (before the first
/// sample) is not read, and its columns are zero.
pub fn closed_loop_jacobian(
    p: &Params,
    ctrl: &GeometricController,
    t: f64,
    s: &TautState,
    mem: &Memory,
    dt: f64,
) -> Result<SampleJacobian> {
    s.check_manifold(MANIFOLD_TOL)?;
    check_positive("dt", dt)?;
    check_finite("t", &[t])?;
    let (uses_w, uses_u) = memory_parts(ctrl);
    let n = TANGENT_DIM + 3 * uses_w as usize + 4 * uses_u as usize;
    let (t, fr) = law_reference(ctrl, t, dt);
    let (y, w2c, input) = sample(p, ctrl, (t, &fr), s, mem.w2c, mem.input, dt)?;
    let mut jac = DMatrix::zeros(n, n);
    for j in 0..n {
        let mut x = lift(s);
        let mut w = mem.w2c.map(|v| v.map(Dual64::from));
        let mut u = mem.input.map(|(f, m)| (Dual64::from(f), m.map(Dual64::from)));
        if j < TANGENT_DIM {
            x = seed(s, &tangent_vector(s, &Tangent::ith(j, 1.0)));
        } else if uses_w && j < TANGENT_DIM + 3 {
            match w.as_mut() {
                Some(v) => v[j - TANGENT_DIM].eps = 1.0,
                None => continue,
            }
        } else {
            let k = j - TANGENT_DIM - 3 * uses_w as usize;
            match u.as_mut() {
                Some((f, _)) if k == 0 => f.eps = 1.0,
                Some((_, m)) => m[k - 1].eps = 1.0,
                None => continue,
            }
        }
        let (yd, wd, (fd, md)) = sample(p, ctrl, (t, &fr), &x, w, u, dt)?;
        let mut col = DVector::zeros(n);
        col.rows_mut(0, TANGENT_DIM).copy_from(&coordinates(&y, &eps(&yd)));
        let mut r = TANGENT_DIM;
        if uses_w {
            col.rows_mut(r, 3).copy_from(&wd.map(|d| d.eps));
            r += 3;
        }
        if uses_u {
            col[r] = fd.eps;
            col.rows_mut(r + 1, 3).copy_from(&md.map(|d| d.eps));
        }
        jac.set_column(j, &col);
    }
    finite_result("the closed-loop sample's Jacobian and next state", &[jac.as_slice(), &y.to_array()])?;
    Ok(SampleJacobian { matrix: jac, next_state: y, next_memory: Memory { w2c: Some(w2c), input: Some(input) } })
}

/// The stability of a closed-loop orbit: a fixed point of the sample map (hover) or a
/// periodic orbit of a periodic reference, its monodromy matrix and multipliers.
#[derive(Debug, Clone)]
pub struct Stability {
    /// The orbit's period `steps dt` (s); `dt` for a fixed point.
    pub period: f64,
    /// The sample time (s).
    pub dt: f64,
    /// Samples per period.
    pub steps: usize,
    /// The coordinates ([`loop_names`]).
    pub names: Vec<String>,
    /// The state on the orbit at `t = 0`.
    pub state: TautState,
    /// The controller's memory on the orbit at `t = 0`.
    pub memory: Memory,
    /// The monodromy matrix (the product of the period's sample Jacobians).
    pub monodromy: DMatrix<f64>,
    /// Its eigenvalues (the multipliers), by decreasing modulus.
    pub multipliers: Vec<Complex<f64>>,
    /// The slowest decay rate `−ln|μ_max| / period` (1/s; negative when unstable).
    pub slowest_rate: f64,
    /// The eigenvector of the largest multiplier in the coordinates [`Self::names`],
    /// scaled so that its largest entry is 1.
    pub mode: Vec<Complex<f64>>,
    /// The orbit's residual `|x(period) ⊖ x(0)|` (max entry, coordinates) after Newton.
    pub residual: f64,
}

/// The largest residual accepted for an orbit (max coordinate entry, SI units).
pub const ORBIT_TOL: f64 = 1e-9;

/// The eigenvalues of `ctrl`'s closed loop with the plant `p` at hover, sampled every `dt`
/// (s): the fixed point of the sample map (found by Newton's method from the reference,
/// so C_Z's offset equilibrium is found too) and the eigenvalues of its sample Jacobian.
/// The controller's reference must be constant (a hover).
pub fn closed_loop_eigenvalues(p: &Params, ctrl: &GeometricController, dt: f64) -> Result<Stability> {
    closed_loop_eigenvalues_cancellable(p, ctrl, dt, &NEVER)
}

/// [`closed_loop_eigenvalues`] that stops with [`Error::Interrupted`] once `cancel` is raised
/// (polled every [`POLL_EVERY`] samples).
pub fn closed_loop_eigenvalues_cancellable(p: &Params, ctrl: &GeometricController, dt: f64, cancel: &Cancel) -> Result<Stability> {
    check_positive("dt", dt)?;
    let d = ctrl.trajectory().derivatives(0.0);
    if d[1..].iter().any(|v| v.amax() != 0.0) {
        return Err(Error::invalid(
            "controller trajectory",
            "a moving reference",
            "a constant one (oq.Hover or a circle of frequency 0); use floquet for a periodic reference",
        ));
    }
    orbit(p, ctrl, dt, 1, cancel)
}

/// The most samples per period [`floquet`] takes (each costs a step Jacobian).
pub const MAX_ORBIT_SAMPLES: f64 = 1e7;

/// The Floquet multipliers of `ctrl`'s closed loop with the plant `p` along its periodic
/// orbit, sampled every `dt` (s): the trajectory's period must be a whole number of
/// samples (to 1e-9 relative), at most [`MAX_ORBIT_SAMPLES`]. The orbit starts at `t = 0` and is found by Newton's method
/// from the flat reference.
pub fn floquet(p: &Params, ctrl: &GeometricController, dt: f64) -> Result<Stability> {
    floquet_cancellable(p, ctrl, dt, &NEVER)
}

/// [`floquet`] that stops with [`Error::Interrupted`] once `cancel` is raised (polled every
/// [`POLL_EVERY`] samples).
pub fn floquet_cancellable(p: &Params, ctrl: &GeometricController, dt: f64, cancel: &Cancel) -> Result<Stability> {
    check_positive("dt", dt)?;
    let period = ctrl
        .trajectory()
        .period()
        .ok_or_else(|| Error::invalid("controller trajectory", "not periodic", "a periodic trajectory (e.g. oq.Circle)"))?;
    crate::trajectory::check_period(ctrl.trajectory(), period)?;
    let n = (period / dt).round();
    if n > MAX_ORBIT_SAMPLES {
        let least = period / MAX_ORBIT_SAMPLES;
        return Err(Error::invalid(
            "dt",
            dt,
            format!(
                "at least period/{MAX_ORBIT_SAMPLES:e} = {} s: floquet samples one period (period {} s) and refuses more than \
                 {MAX_ORBIT_SAMPLES:e} samples; choose a larger dt (e.g. oq.linear.period_dt(period, dt))",
                fmt_real(least),
                fmt_real(period)
            ),
        ));
    }
    if !(n >= 1.0 && (n * dt - period).abs() <= 1e-9 * period) {
        return Err(Error::invalid(
            "dt",
            dt,
            format!("a whole fraction of the period ({period} s: period/dt a whole number; e.g. dt = {})", period / n.max(1.0)),
        ));
    }
    orbit(p, ctrl, dt, n as usize, cancel)
}

/// The error of a closed loop that left the finite states while its orbit was sought
/// (sample `k`, time `t` in the period; `why`: what the sample refused then), not blamed on
/// the quantity that overflowed first (the wrench, the state).
fn lost(k: usize, t: f64, why: Option<Error>) -> Error {
    let why = why.map(|e| format!(": {e}")).unwrap_or_default();
    Error::invalid(
        "the closed loop",
        format!("a loop that diverged while its orbit was sought (sample {k}, t = {} s in the period{why})", fmt_real(t)),
        "stable or nearly stable for floquet (a periodic orbit to converge to; a dt the loop tolerates)",
    )
}

/// The closed-loop state `(x, memory)` as `f64` values, and the period map.
struct Loop<'a> {
    p: &'a Params,
    ctrl: &'a GeometricController,
    dt: f64,
    steps: usize,
    cancel: &'a Cancel,
}

impl Loop<'_> {
    /// Runs `count` samples from `t = 0` (time grid `k dt`, wrapping every period).
    fn run(&self, x: &TautState, mem: &Memory, count: usize) -> Result<(TautState, Memory)> {
        let (mut x, mut mem) = (*x, *mem);
        for k in 0..count {
            let t = (k % self.steps) as f64 * self.dt;
            if k % POLL_EVERY == 0 {
                self.cancel.check(t, k)?;
            }
            let (t, fr) = law_reference(self.ctrl, t, self.dt);
            let (y, w, u) = sample(self.p, self.ctrl, (t, &fr), &x, mem.w2c, mem.input, self.dt).map_err(|e| lost(k, t, Some(e)))?;
            if !y.is_finite() {
                return Err(lost(k, t, None));
            }
            (x, mem) = (y, Memory { w2c: Some(w), input: Some(u) });
        }
        Ok((x, mem))
    }

    fn monodromy(&self, x: &TautState, mem: &Memory) -> Result<DMatrix<f64>> {
        let (mut x, mut mem) = (*x, *mem);
        let mut m: Option<DMatrix<f64>> = None;
        for k in 0..self.steps {
            if k % (POLL_EVERY / 64) == 0 {
                self.cancel.check(k as f64 * self.dt, k)?; // a Jacobian costs ~64 samples
            }
            let j = closed_loop_jacobian(self.p, self.ctrl, k as f64 * self.dt, &x, &mem, self.dt)
                .map_err(|e| lost(k, k as f64 * self.dt, Some(e)))?;
            m = Some(match m {
                None => j.matrix,
                Some(m) => &j.matrix * m,
            });
            (x, mem) = (j.next_state, j.next_memory);
        }
        Ok(m.unwrap_or_else(|| DMatrix::identity(0, 0)))
    }

    /// `(x', mem') ⊖ (x, mem)` in the loop's coordinates at `x`.
    fn residual(&self, x: &TautState, mem: &Memory, y: &TautState, mem_y: &Memory) -> DVector<f64> {
        let (w, u) = memory_parts(self.ctrl);
        let mut r: Vec<f64> = difference(x, y).iter().copied().collect();
        if w {
            r.extend((mem_y.w2c.unwrap_or_default() - mem.w2c.unwrap_or_default()).iter());
        }
        if u {
            let (f0, m0) = mem.input.unwrap_or_default();
            let (f1, m1) = mem_y.input.unwrap_or_default();
            r.push(f1 - f0);
            r.extend((m1 - m0).iter());
        }
        DVector::from_vec(r)
    }

    fn update(&self, x: &TautState, mem: &Memory, d: &DVector<f64>) -> (TautState, Memory) {
        let (w, u) = memory_parts(self.ctrl);
        let z = Tangent::from_iterator(d.iter().copied().take(TANGENT_DIM));
        let mut mem = *mem;
        let mut r = TANGENT_DIM;
        if w {
            mem.w2c = Some(mem.w2c.unwrap_or_default() + d.fixed_rows::<3>(r));
            r += 3;
        }
        if u {
            let (f, m) = mem.input.unwrap_or_default();
            mem.input = Some((f + d[r], m + d.fixed_rows::<3>(r + 1)));
        }
        (retract(x, &z), mem)
    }
}

/// Newton iterations allowed for the orbit.
const NEWTON_MAX: usize = 40;

fn orbit(p: &Params, ctrl: &GeometricController, dt: f64, steps: usize, cancel: &Cancel) -> Result<Stability> {
    let lp = Loop { p, ctrl, dt, steps, cancel };
    // The controllers' own refusal (the same message as `compute` and `reference`: why a
    // reference can be non-finite, the flat map's convergence included).
    let fr = ctrl.reference_checked(0.0)?;
    let x0 = TautState { x_l: fr.x_l, v_l: fr.v_l, q: fr.q_d, omega: fr.q_d.cross(&fr.q_d_dot), rot: fr.rot_d, big_omega: fr.omega_d };
    let x0 = x0.project_far()?;
    // Settle onto the orbit for at least 3 s (whole periods), then Newton (chord) steps with
    // the monodromy of the settled point, then the monodromy at the converged orbit.
    let periods = (3.0 / (steps as f64 * dt)).ceil().max(1.0) as usize;
    let (mut x, mut mem) = lp.run(&x0, &Memory::default(), periods * steps)?;
    let mut mono = lp.monodromy(&x, &mem)?;
    let n = mono.nrows();
    let mut residual = f64::INFINITY;
    for it in 0..NEWTON_MAX {
        let (y, mem_y) = lp.run(&x, &mem, steps)?;
        let r = lp.residual(&x, &mem, &y, &mem_y);
        residual = r.amax();
        if residual <= 1e-13 * (1.0 + x.x_l.amax()) {
            break;
        }
        if it % 4 == 3 {
            mono = lp.monodromy(&x, &mem)?; // refresh the chord now and then
        }
        let lu = (&mono - DMatrix::identity(n, n)).lu();
        let d = lu.solve(&(-r)).ok_or_else(|| Error::invalid("closed loop", "a multiplier equal to 1", "an isolated orbit"))?;
        (x, mem) = lp.update(&x, &mem, &d);
    }
    if residual.is_nan() || residual > ORBIT_TOL {
        return Err(Error::invalid(
            "closed-loop orbit",
            format!("Newton residual {residual:e}"),
            format!("<= {ORBIT_TOL:e} (is the loop stable?)"),
        ));
    }
    let mono = lp.monodromy(&x, &mem)?;
    let mut mult: Vec<Complex<f64>> = mono.complex_eigenvalues().iter().copied().collect();
    mult.sort_by(|a, b| b.norm().total_cmp(&a.norm()));
    let period = steps as f64 * dt;
    let top = mult[0];
    Ok(Stability {
        period,
        dt,
        steps,
        names: loop_names(ctrl),
        state: x,
        memory: mem,
        mode: eigenvector(&mono, top),
        monodromy: mono,
        slowest_rate: -top.norm().ln() / period,
        multipliers: mult,
        residual,
    })
}

/// The eigenvector of `m` for its eigenvalue `mu` by inverse iteration (complex), scaled
/// so that its largest entry is 1.
fn eigenvector(m: &DMatrix<f64>, mu: Complex<f64>) -> Vec<Complex<f64>> {
    let n = m.nrows();
    let shift = mu * Complex::new(1.0 + 1e-10, 1e-10);
    let a = m.map(|x| Complex::new(x, 0.0)) - DMatrix::<Complex<f64>>::identity(n, n) * shift;
    let lu = a.lu();
    let mut v = DVector::from_element(n, Complex::new(1.0, 0.3));
    for _ in 0..4 {
        if let Some(w) = lu.solve(&v) {
            let s = w.iter().map(|z| z.norm()).fold(0.0, f64::max);
            if s > 0.0 && s.is_finite() {
                v = w / Complex::new(s, 0.0);
            }
        }
    }
    let big = v.iter().copied().max_by(|a, b| a.norm().total_cmp(&b.norm())).unwrap_or(Complex::new(1.0, 0.0));
    v.iter().map(|z| z / big).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coordinates_invert_the_tangent_vectors() {
        let mut s = TautState::paper_initial();
        s.omega = Vector3::new(0.0, 0.3, -0.2);
        for j in 0..TANGENT_DIM {
            let e = Tangent::ith(j, 1.0);
            let back = coordinates(&s, &tangent_vector(&s, &e));
            // Unit basis vectors: dot products of unit vectors (3 ops) and R^T R hat(e) (6).
            assert!((back - e).amax() < 1e-14, "{j}: {back}");
        }
    }

    #[test]
    fn the_closed_loop_jacobian_matches_central_differences_in_state_and_memory() {
        use crate::control::{Controller, Gains};
        use crate::trajectory::{Circle, Trajectory};
        use std::sync::Arc;
        let p = Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.2));
        let exact = GeometricController::exact(p, traj.clone(), Gains::exact()).unwrap();
        for ctrl in [GeometricController::paper(p, traj, Gains::default()).unwrap(), exact] {
            // A transient state and memory: 300 samples of the paper run.
            let (dt, mut c) = (1e-3, ctrl.clone());
            let mut x = TautState::paper_initial();
            for k in 0..300 {
                let (f, m) = c.compute(k as f64 * dt, &x, Some(dt)).unwrap();
                x = step_taut(&p, &x, f, &m, dt);
            }
            let (t, mem) = (0.3, c.memory());
            let jac = closed_loop_jacobian(&p, &ctrl, t, &x, &mem, dt).unwrap();
            let (uses_w, uses_u) = memory_parts(&ctrl);
            let n = jac.matrix.nrows();
            let h = 1e-6;
            // The sample at the coordinates z of (state, memory) around (x, mem), in coordinates.
            let at = |z: &DVector<f64>| {
                let lp = Loop { p: &p, ctrl: &ctrl, dt, steps: 1, cancel: &NEVER };
                let (xs, ms) = lp.update(&x, &mem, z);
                let (tt, fr) = law_reference(&ctrl, t, dt);
                let (y, w, u) = sample(&p, &ctrl, (tt, &fr), &xs, ms.w2c, ms.input, dt).unwrap();
                lp.residual(&jac.next_state, &jac.next_memory, &y, &Memory { w2c: Some(w), input: Some(u) })
            };
            let mut fd = DMatrix::zeros(n, n);
            for j in 0..n {
                let e = DVector::from_fn(n, |i, _| if i == j { h } else { 0.0 });
                fd.set_column(j, &((at(&e) - at(&(-&e))) / (2.0 * h)));
            }
            let scale = jac.matrix.amax();
            // Central differences: truncation h² |third derivative| and rounding eps |x| / h.
            assert!((&jac.matrix - &fd).amax() < 1e-6 * scale, "{} {}", (&jac.matrix - &fd).amax(), scale);
            assert_eq!(n, 16 + 3 * uses_w as usize + 4 * uses_u as usize);
        }
    }

    #[test]
    fn the_load_swings_at_the_pendulum_frequency_under_a_held_free_quadrotor() {
        // r = 0, attitude held (rows and columns of δθ, δΩ dropped): the swing of the load
        // under the free quadrotor, ω² = g (m_Q + m_L) / (m_Q L), twice (two planes).
        let p = Params::paper().with_offset(Vector3::zeros()).unwrap();
        let s = TautState::hover(Vector3::zeros(), 0.4);
        let (f, m) = p.hover_input();
        let (a, _) = linearize(&p, &s, f, &m).unwrap();
        let sub = a.fixed_view::<10, 10>(0, 0).into_owned();
        let w2 = p.gravity * (p.quad_mass + p.load_mass) / (p.quad_mass * p.cable_length);
        let ev = sub.complex_eigenvalues();
        let swing = ev.iter().filter(|z| (z.im.abs() - w2.sqrt()).abs() < 1e-9 * w2.sqrt()).count();
        assert_eq!(swing, 4, "eigenvalues {ev}");
    }
}

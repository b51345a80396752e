//! Controllers of Section IV: the offset controller C_O (Steps 1-5, eq. 23-31), the
//! zero-offset controller C_Z it is compared with, their gains, and the attitude-only goals.
//!
//! Every controller maps `(t, state)` to the input `(f, M)`: thrust f (N, along b3) and
//! moment M (N m, body), held by the simulator over one step (zero-order hold).

pub mod attitude;
pub mod errors;
pub mod geometric;
pub mod refusal;
pub mod steps;
pub mod table;

pub use attitude::{AttitudeReference, LoadAttitudeController, LoadAttitudeReference, QuadAttitudeController};
pub use errors::TrackingErrors;
pub use geometric::{GeometricController, Variant, W2};
pub use table::Ahead;

pub use crate::cancel::Cancel;
use crate::dynamics::taut_derivative;
use crate::error::{check_finite, check_positive, Error, Result};
use crate::params::Params;
use crate::state::TautState;
use nalgebra::{Matrix3, Vector3};

/// The largest gain [`Gains::validate`] accepts (also for `kR/eps²` and `kOmega/eps`):
/// beyond it the feedback overflows long before it means anything.
pub const MAX_GAIN: f64 = 1e12;

/// The gains of C_O and C_Z. All are acceleration-level (they multiply inertia terms).
///
/// `kx`, `kv` are the diagonals of the load position/velocity gains (1/s², 1/s), `kq`, `kw`
/// the load-attitude gains (1/s², 1/s), `k_r`, `k_omega` and `eps` the attitude gains
/// `k_R/ε²` (1/s²) and `k_Ω/ε` (1/s) of eq. 23.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Load position gain diagonal `k_x`, 1/s².
    pub kx: Vector3<f64>,
    /// Load velocity gain diagonal `k_v`, 1/s.
    pub kv: Vector3<f64>,
    /// Load-attitude gain `k_q`, 1/s².
    pub kq: f64,
    /// Load-attitude rate gain `k_ω`, 1/s.
    pub kw: f64,
    /// Attitude gain `k_R` (scaled by 1/ε²).
    pub k_r: f64,
    /// Angular-velocity gain `k_Ω` (scaled by 1/ε).
    pub k_omega: f64,
    /// Time-scale separation `ε` of the attitude loop.
    pub eps: f64,
}

impl Default for Gains {
    /// control.md §5: `k_x = (2, 2, 4)`, `k_v = (2.5, 2.5, 4)`, `k_q = 16`, `k_ω = 6`,
    /// `k_R = 4`, `k_Ω = 4`, `ε = 0.1` (attitude loop critically damped at 20 rad/s).
    fn default() -> Self {
        Gains { kx: Vector3::new(2.0, 2.0, 4.0), kv: Vector3::new(2.5, 2.5, 4.0), kq: 16.0, kw: 6.0, k_r: 4.0, k_omega: 4.0, eps: 0.1 }
    }
}

/// The gains in the scalar `T` of the generic control steps (see [`crate::math::Real`]),
/// built by [`Gains::cast`]; same names and units as [`Gains`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainsOf<T> {
    /// `k_x` diagonal, 1/s².
    pub kx: Vector3<T>,
    /// `k_v` diagonal, 1/s.
    pub kv: Vector3<T>,
    /// `k_q`, 1/s².
    pub kq: T,
    /// `k_ω`, 1/s.
    pub kw: T,
    /// `k_R` (scaled by 1/ε²).
    pub k_r: T,
    /// `k_Ω` (scaled by 1/ε).
    pub k_omega: T,
    /// `ε`.
    pub eps: T,
    /// The applied attitude gain `k_R/ε²` (1/s²), computed once in `f64` ([`Gains::applied`]).
    pub k_r_applied: T,
    /// The applied rate gain `k_Ω/ε` (1/s), computed once in `f64` ([`Gains::applied`]).
    pub k_omega_applied: T,
}

impl Gains {
    /// The gains in the scalar `T` (the identity for `f64`).
    #[inline(always)]
    pub fn cast<T: crate::math::Real>(&self) -> GainsOf<T> {
        self.cast_applied(self.applied())
    }

    /// The gains the attitude loop applies, `(k_R/ε², k_Ω/ε)` (1/s², 1/s).
    #[inline]
    pub fn applied(&self) -> (f64, f64) {
        (self.k_r / (self.eps * self.eps), self.k_omega / self.eps)
    }

    /// [`Self::cast`] with [`Self::applied`] given (a controller computes it once, not per
    /// sample: two divisions fewer per law evaluation).
    #[inline(always)]
    pub(crate) fn cast_applied<T: crate::math::Real>(&self, (k_r_applied, k_omega_applied): (f64, f64)) -> GainsOf<T> {
        use crate::math::{c, lift3};
        GainsOf {
            kx: lift3(&self.kx),
            kv: lift3(&self.kv),
            kq: c(self.kq),
            kw: c(self.kw),
            k_r: c(self.k_r),
            k_omega: c(self.k_omega),
            eps: c(self.eps),
            k_r_applied: c(k_r_applied),
            k_omega_applied: c(k_omega_applied),
        }
    }

    /// Gains C1 of control.md §7 (4), for the exact variant: the defaults with
    /// `k_q = 25`, `k_ω = 8`, `ε = 0.07`.
    pub fn exact() -> Self {
        Gains { kq: 25.0, kw: 8.0, eps: 0.07, ..Gains::default() }
    }

    /// Checks that every gain is finite, > 0 and at most [`MAX_GAIN`], and that the
    /// applied attitude gains `kR/eps²` and `kOmega/eps` are at most [`MAX_GAIN`] too.
    pub fn validate(&self) -> Result<Self> {
        for (name, v) in [("kx", &self.kx), ("kv", &self.kv)] {
            check_finite(name, v.as_slice())?;
            if v.iter().any(|x| *x <= 0.0) {
                return Err(Error::invalid(name, crate::error::fmt_vec(v.as_slice()), "three gains > 0"));
            }
        }
        for (name, x) in [("kq", self.kq), ("kw", self.kw), ("kR", self.k_r), ("kOmega", self.k_omega), ("eps", self.eps)] {
            check_positive(name, x)?;
        }
        for (name, x) in [
            ("kx", self.kx.max()),
            ("kv", self.kv.max()),
            ("kq", self.kq),
            ("kw", self.kw),
            ("kR", self.k_r),
            ("kOmega", self.k_omega),
            ("eps", self.eps),
        ] {
            if x > MAX_GAIN {
                return Err(Error::invalid(name, x, format!("<= {MAX_GAIN:e}")));
            }
        }
        // The gains the attitude loop actually applies.
        let (k_r_applied, k_omega_applied) = self.applied();
        for (name, x) in [("kR/eps^2", k_r_applied), ("kOmega/eps", k_omega_applied)] {
            if x.is_nan() || x > MAX_GAIN {
                return Err(Error::invalid(name, x, format!("<= {MAX_GAIN:e} (raise eps or lower the gain)")));
            }
        }
        Ok(*self)
    }
}

/// Refuses a non-finite controller output (a state, reference or gain that overflows),
/// so that no controller ever hands back NaN or inf.
pub(crate) fn check_input<T: crate::math::Real>(thrust: T, moment: &Vector3<T>) -> Result<()> {
    use crate::math::re;
    // `x * 0` is 0 for finite x and NaN for ±inf or NaN, so the sum is 0 exactly when all
    // four are finite (no short-circuit branches; the error message is unchanged).
    let zero_if_finite = re(thrust) * 0.0 + re(moment.x) * 0.0 + re(moment.y) * 0.0 + re(moment.z) * 0.0;
    if zero_if_finite == 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            "controller output",
            format!("f = {}, M = {}", re(thrust), crate::error::fmt_vec(moment.map(re).as_slice())),
            "finite (check the state, the reference and the gains)",
        ))
    }
}

/// What a controller carries from one control sample to the next: nothing else in it
/// changes its output. [`Controller::reset`] restores the initial memory (the spec's
/// first-step rule), and every simulation starts from it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Memory {
    /// Step 4's `W2c` of the previous sample (rad/s², body), which Step 1 uses with
    /// `w2 = "previous"` (control.md §3); `None` before the first sample.
    pub w2c: Option<Vector3<f64>>,
    /// The input `(f, M)` returned at the previous sample (N, N m body), from which the
    /// hold compensation predicts the state at mid-hold (control.md §7 (3)).
    pub input: Option<(f64, Vector3<f64>)>,
}

/// One evaluation of a control law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// Thrust, N (along b3).
    pub thrust: f64,
    /// Moment, N m, body.
    pub moment: Vector3<f64>,
    /// Step 4's `W2c`, if the law has one (the next sample's memory).
    pub w2c: Option<Vector3<f64>>,
    /// The tracking errors of this evaluation.
    pub errors: TrackingErrors,
    /// What the law computed on the way (for the simulator's diagnostics).
    pub internals: Internals,
}

/// What a law computed on the way to its input (control.md §3, Steps 1-4), which the
/// simulator records when asked ([`crate::sim::SimOptions::diagnostics`]). `None` (and
/// `false`) for what a law does not compute; computing these costs nothing extra, since
/// every law needs them for its input.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Internals {
    /// Whether the law has a load-position loop (C_O, C_Z): only then are `e_x`, `e_v` of
    /// [`LawOutput::errors`] defined.
    pub position_loop: bool,
    /// The commanded cable direction `q_c` (unit, world): `−N/‖N‖` of Step 2, or `q_d(t)`
    /// for the load-attitude goal. `e_q`, `e_q̇` are measured against it.
    pub q_c: Option<Vector3<f64>>,
    /// The commanded attitude `R_c` (body to world) of Step 4, or `R_d(t)` for the
    /// quadrotor-attitude goal. `e_R`, `e_Ω` are measured against it.
    pub rot_c: Option<Matrix3<f64>>,
    /// The commanded angular acceleration `W2c` (rad/s², body) of Step 4 (eq. 23 with
    /// `R_c`); for the quadrotor-attitude goal the `W2` of eq. 23 with `R_d`.
    pub w2c: Option<Vector3<f64>>,
    /// `u∥` of Step 2 (eq. 25), 1/s², world: the cable-parallel part of `v/(m_Q L)`.
    pub u_par: Option<Vector3<f64>>,
    /// `u⊥` of Step 3 (eq. 26, with the `Ω̇` term for the exact variant), 1/s², world.
    pub u_perp: Option<Vector3<f64>>,
}

/// A feedback law `(t, state) -> (f, M)` with an explicit [`Memory`].
///
/// Implementors give the law itself ([`Controller::law`], which changes nothing) and where
/// the memory lives; the provided methods are the same for every controller:
/// [`Controller::compute`] evaluates the law and advances the memory,
/// [`Controller::evaluate`] evaluates it without advancing it, [`Controller::reset`]
/// restores the initial memory.
pub trait Controller: Send {
    /// The law at time `t` (s) on the taut state `s`, given the memory `mem`. Pure: the
    /// controller is not changed.
    fn law(&self, t: f64, s: &TautState, mem: &Memory) -> Result<LawOutput>;

    /// The current memory.
    fn memory(&self) -> Memory;

    /// Replaces the memory and the errors reported by [`Controller::errors`].
    fn set_memory(&mut self, mem: Memory, errors: TrackingErrors);

    /// The tracking errors of the last evaluation ([`Controller::compute`] or
    /// [`Controller::evaluate`]).
    fn errors(&self) -> TrackingErrors {
        TrackingErrors::default()
    }

    /// The controller's model of the plant, used by the hold compensation's prediction;
    /// `None` for a controller without one (then there is no hold compensation).
    fn model(&self) -> Option<&Params> {
        None
    }

    /// Whether the zero-order-hold compensation of control.md §7 (3) is on.
    fn hold_compensation(&self) -> bool {
        false
    }

    /// The desired load position at `t` (m, world), if the controller tracks one.
    fn desired_load_position(&self, _t: f64) -> Option<Vector3<f64>> {
        None
    }

    /// Told by the simulator the time grid it will evaluate the controller on:
    /// `t0 + k dt`, `k = 0..=steps` (and the mid-points when the hold compensation is on).
    /// Controllers may precompute their feed-forward there; it must not change any result.
    /// A raised `cancel` flag stops the precomputation early (what was computed may be kept:
    /// it must not change any result either).
    fn prepare(&mut self, _t0: f64, _dt: f64, _steps: usize, _cancel: &Cancel) {}

    /// [`Controller::prepare`] for a run about to start on the calling thread, which does not
    /// wait for the precomputation: a controller may start a helper that precomputes ahead
    /// of the run while the run computes what the helper has not reached (with the same
    /// results, whoever computes them). The returned [`Ahead`] stops and waits for the
    /// helper when dropped (at the end of the run). No helper is started on a thread of a
    /// pool (each worker of `simulate_many` runs whole systems) or when the pool has one
    /// thread. The default calls [`Controller::prepare`].
    fn prepare_ahead(&mut self, t0: f64, dt: f64, steps: usize, cancel: &Cancel) -> Ahead {
        self.prepare(t0, dt, steps, cancel);
        Ahead::default()
    }

    /// The law as the simulator applies it, from the memory `mem`: with `hold = Some(dt)`
    /// (the input will be held for `dt` seconds) and the hold compensation on, the law is
    /// evaluated at `t + dt/2` on the model's prediction of the state there, made with the
    /// previous input (control.md §7 (3); on the state itself at the first sample). With
    /// `hold = None`, or the compensation off, it is the law at `(t, s)`.
    #[inline]
    fn law_held(&self, t: f64, s: &TautState, hold: Option<f64>, mem: &Memory) -> Result<LawOutput> {
        match hold_point(hold, self.hold_compensation(), self.model(), t, s, mem.input)? {
            Some((t_mid, predicted)) => self.law(t_mid, &predicted, mem),
            None => self.law(t, s, mem),
        }
    }

    /// The input to hold from time `t` (s) at the taut state `s`: thrust (N) and moment
    /// (N m, body). Advances the memory (this is the call a control loop makes once per
    /// sample). `hold` as in [`Controller::law_held`].
    fn compute(&mut self, t: f64, s: &TautState, hold: Option<f64>) -> Result<(f64, Vector3<f64>)> {
        self.compute_output(t, s, hold).map(|out| (out.thrust, out.moment))
    }

    /// [`Controller::compute`] with everything the law computed ([`LawOutput`]): the same
    /// input, bit for bit, and the same memory update.
    #[inline]
    fn compute_output(&mut self, t: f64, s: &TautState, hold: Option<f64>) -> Result<LawOutput> {
        let out = self.law_held(t, s, hold, &self.memory())?;
        self.set_memory(Memory { w2c: out.w2c, input: Some((out.thrust, out.moment)) }, out.errors);
        Ok(out)
    }

    /// What [`Controller::compute`] would return now, without advancing the memory (for
    /// logging and analysis); only [`Controller::errors`] is updated.
    fn evaluate(&mut self, t: f64, s: &TautState, hold: Option<f64>) -> Result<(f64, Vector3<f64>)> {
        self.evaluate_output(t, s, hold).map(|out| (out.thrust, out.moment))
    }

    /// [`Controller::evaluate`] with everything the law computed ([`LawOutput`]).
    fn evaluate_output(&mut self, t: f64, s: &TautState, hold: Option<f64>) -> Result<LawOutput> {
        let mem = self.memory();
        let out = self.law_held(t, s, hold, &mem)?;
        self.set_memory(mem, out.errors);
        Ok(out)
    }

    /// Restores the initial memory (no previous W2c, no previous input) and clears the errors.
    fn reset(&mut self) {
        self.set_memory(Memory::default(), TrackingErrors::default());
    }
}

/// Where the hold compensation evaluates the law (control.md §7 (3)): at `t + dt/2` (s) on
/// the model's prediction of the state there, one Euler step of `dt/2` with the previous
/// input `(f, M)` (N, N m body), projected; on the state itself when there is no previous
/// input. Generic over the scalar like [`taut_derivative`].
#[inline]
pub fn held_point<T: crate::math::Real>(
    model: &Params,
    t: f64,
    s: &TautState<T>,
    dt: f64,
    input: Option<(T, Vector3<T>)>,
) -> (f64, TautState<T>) {
    let predicted = match input {
        Some((f, m)) => s.axpy(0.5 * dt, &taut_derivative(model, s, f, &m).0).project(),
        None => *s,
    };
    (t + 0.5 * dt, predicted)
}

/// Where the law runs for an input held over `hold` (s): the [`held_point`] of `model` when
/// the hold is compensated (`hold` given, `compensate`, a model), else `None` (at `t` on `s`
/// itself); a bad `hold` is refused as by [`check_hold`]. One rule for
/// [`Controller::law_held`] and the controllers that override [`Controller::compute`].
#[inline]
pub(crate) fn hold_point(
    hold: Option<f64>,
    compensate: bool,
    model: Option<&Params>,
    t: f64,
    s: &TautState,
    input: Option<(f64, Vector3<f64>)>,
) -> Result<Option<(f64, TautState)>> {
    match (hold, compensate, model) {
        (Some(dt), true, Some(model)) => {
            check_hold(dt)?;
            Ok(Some(held_point(model, t, s, dt, input)))
        }
        _ => Ok(None),
    }
}

/// Refuses a hold length that is not finite and > 0.
pub(crate) fn check_hold(dt: f64) -> Result<()> {
    check_positive("dt", dt).map(|_| ())
}

/// Any controller of this crate, for callers that choose one at run time (the Python
/// layer, scenario files). Every method dispatches to the controller inside.
#[derive(Clone)]
pub enum AnyController {
    /// C_O or C_Z.
    Geometric(GeometricController),
    /// Load-attitude tracking.
    LoadAttitude(LoadAttitudeController),
    /// Quadrotor-attitude tracking.
    QuadAttitude(QuadAttitudeController),
}

macro_rules! dispatch {
    ($self:expr, $c:ident => $e:expr) => {
        match $self {
            AnyController::Geometric($c) => $e,
            AnyController::LoadAttitude($c) => $e,
            AnyController::QuadAttitude($c) => $e,
        }
    };
}

impl AnyController {
    /// The geometric controller (C_O, C_Z), if this is one.
    pub fn geometric(&self) -> Option<&GeometricController> {
        match self {
            AnyController::Geometric(g) => Some(g),
            _ => None,
        }
    }

    /// Turns the hold compensation of control.md §7 (3) on or off.
    pub fn set_hold_compensation(&mut self, on: bool) {
        dispatch!(self, c => c.set_hold_compensation(on))
    }
}

impl Controller for AnyController {
    fn law(&self, t: f64, s: &TautState, mem: &Memory) -> Result<LawOutput> {
        dispatch!(self, c => c.law(t, s, mem))
    }
    fn memory(&self) -> Memory {
        dispatch!(self, c => c.memory())
    }
    fn set_memory(&mut self, mem: Memory, errors: TrackingErrors) {
        dispatch!(self, c => c.set_memory(mem, errors))
    }
    fn errors(&self) -> TrackingErrors {
        dispatch!(self, c => c.errors())
    }
    fn model(&self) -> Option<&Params> {
        dispatch!(self, c => Controller::model(c))
    }
    fn hold_compensation(&self) -> bool {
        dispatch!(self, c => Controller::hold_compensation(c))
    }
    fn desired_load_position(&self, t: f64) -> Option<Vector3<f64>> {
        dispatch!(self, c => c.desired_load_position(t))
    }
    fn prepare(&mut self, t0: f64, dt: f64, steps: usize, cancel: &Cancel) {
        dispatch!(self, c => c.prepare(t0, dt, steps, cancel))
    }
    fn prepare_ahead(&mut self, t0: f64, dt: f64, steps: usize, cancel: &Cancel) -> Ahead {
        dispatch!(self, c => c.prepare_ahead(t0, dt, steps, cancel))
    }
    fn compute(&mut self, t: f64, s: &TautState, hold: Option<f64>) -> Result<(f64, Vector3<f64>)> {
        dispatch!(self, c => c.compute(t, s, hold))
    }
}

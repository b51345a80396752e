//! The hybrid cable (paper Section II-B, Remark 2; `equations.md` §3): taut flight
//! (eq. 7-11), slack flight (eq. 12-14), and the switching between them with located
//! events.
//!
//! # Guards
//! - **taut → slack** when the taut tension `T` (N) computed from the taut model with the
//!   held input falls below zero, including at the very start of a step: a new held
//!   input that makes `T` negative makes the cable go slack at that instant. The cable
//!   maps by [`to_slack`] (exact).
//! - **slack → taut** when `|x_L − x_S|` reaches `L` while separating
//!   (`v_rel = q·(v_L − v_S) > 0`): the [`impact`] map, then the taut mode (via
//!   [`to_taut`]) if the cable stays taut, else the slack mode again.
//!
//! # Event location
//! Within a step of `dt` with the input held, each mode is integrated by one RK4 step
//! from the current point to the end of the step. When the guard function changes sign
//! (`−T` in taut mode, `|x_L − x_S| − L` in slack mode), its root in the sub-step length
//! is bracketed and located by the Illinois method on the length `h` of an RK4 step from
//! the same start point (so the located state is exactly the state the integrator
//! would reach there), down to a bracket of `event_tol` seconds. The rest of the step
//! continues in the new mode from the located state; any number of events (up to the
//! cap below) may happen in one step. A guard that changes sign twice inside one
//! step is caught from the RK4 stage tensions (taut) or a cubic Hermite model of the gap
//! from its values and rates at both ends (slack), then probed at the suspected point.
//!
//! # Zeno rule
//! Chattering must not stall a simulation. Four rules, all in [`HybridOptions`]:
//! 1. *Tension hysteresis*: the cable stays taut while `T ≥ −tension_tol` (default
//!    1e-9 N), and a cable resting at full length with `|v_rel| ≤ contact_speed`
//!    re-tautens only when `T > +tension_tol`. Rounding noise around `T = 0` (a freely
//!    falling system, the paper's initial state with the cable horizontal) thus never
//!    switches.
//! 2. *Inelastic small impacts*: an impact whose rebound speed `e v_rel` would not exceed
//!    `contact_speed` (default 1e-3 m/s) is perfectly inelastic (`e = 0`). This ends
//!    the bouncing-ball cascade `v, e v, e² v, …` (which would otherwise take infinitely
//!    many impacts in finite time) after about `ln(contact_speed/v)/ln e` impacts.
//! 3. *Contact*: a cable at full length (`|x_L − x_S| ≥ L`) with `|v_rel| ≤
//!    contact_speed` is a contact, not an impact: it goes taut (with the small
//!    inelastic impulse that removes the residual `v_rel`) iff the taut tension is
//!    `> tension_tol`.
//! 4. *Cap*: after `max_events_per_step` events (default 64) in one step, the rest of
//!    that step is integrated in its current mode without watching the guards; the next
//!    step watches them again from its start (a slack cable left beyond `L` then snaps
//!    at that start).
//!
//! # Events
//! Events go out through a callback (nothing on this path allocates; [`advance_in_pieces`],
//! which may drop an attempt's events, appends them to a `Vec`). They alternate
//! `Slack, Taut, Slack, …` and after an event of kind `K` the mode is `K`, at least for
//! an instant: a bouncing impact (`e > 0`) or an inelastic snap after which the tension
//! is negative reports `Taut` (with its impulse) followed by `Slack` at the same time.

use super::impact::impact;
use super::slack::{beyond_reach, cable_vector, separation_speed, slack_energy, step_slack, to_slack, to_taut, REACH_TOL};
use super::taut::step_taut;
use super::taut::{energy, taut_derivative, tension};
use super::Input;
use crate::error::fmt_vec;
use crate::error::{check_finite, fmt_time, Error, Result};
use crate::integrate::rk4;
use crate::params::Params;
use crate::state::{SlackState, TautState, STATE_DIM};
use nalgebra::Vector3;

/// The mode of the cable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// The cable is a rigid rod of length `L` (eq. 7-11); state layout [`TautState`].
    Taut,
    /// The cable is slack, load and quadrotor fly free (eq. 12-14); layout [`SlackState`].
    Slack,
}

impl Mode {
    /// `0` for taut, `1` for slack (the `mode` column of simulation results).
    #[inline]
    pub fn index(self) -> u8 {
        match self {
            Mode::Taut => 0,
            Mode::Slack => 1,
        }
    }

    /// The modes by their Python names (`mode="taut"` / `"slack"`).
    pub const NAMES: [(&'static str, Mode); 2] = [("taut", Mode::Taut), ("slack", Mode::Slack)];

    /// `"taut"` or `"slack"` (its entry in [`Mode::NAMES`]).
    pub fn name(self) -> &'static str {
        crate::present::name_of(self, &Self::NAMES)
    }
}

/// A state of the hybrid system: the state of its current mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HybridState {
    /// Taut cable, layout `x_L v_L q ω R Ω`.
    Taut(TautState),
    /// Slack cable, layout `x_L v_L x_Q v_Q R Ω`.
    Slack(SlackState),
}

impl HybridState {
    /// The current mode.
    #[inline]
    pub fn mode(&self) -> Mode {
        match self {
            HybridState::Taut(_) => Mode::Taut,
            HybridState::Slack(_) => Mode::Slack,
        }
    }

    /// Reads a flat 24-entry state in the layout of `mode` (panics if `a.len() < 24`).
    pub fn from_array(mode: Mode, a: &[f64]) -> Self {
        match mode {
            Mode::Taut => HybridState::Taut(TautState::from_array(a)),
            Mode::Slack => HybridState::Slack(SlackState::from_array(a)),
        }
    }

    /// The flat 24-entry state in the layout of its mode (`R` row-major).
    #[inline]
    pub fn to_array(&self) -> [f64; STATE_DIM] {
        match self {
            HybridState::Taut(s) => s.to_array(),
            HybridState::Slack(s) => s.to_array(),
        }
    }

    /// Load position `x_L`, m, world (the first three entries in both layouts).
    #[inline]
    pub fn load_position(&self) -> Vector3<f64> {
        match self {
            HybridState::Taut(s) => s.x_l,
            HybridState::Slack(s) => s.x_l,
        }
    }

    /// Load velocity `v_L`, m/s, world (entries 3..6 in both layouts).
    #[inline]
    pub fn load_velocity(&self) -> Vector3<f64> {
        match self {
            HybridState::Taut(s) => s.v_l,
            HybridState::Slack(s) => s.v_l,
        }
    }

    /// The taut view: the state itself, or [`to_taut`] of a slack state (the cable
    /// direction and the perpendicular relative velocity); what controllers see.
    #[inline]
    pub fn taut_view(&self, p: &Params) -> TautState {
        match self {
            HybridState::Taut(s) => *s,
            HybridState::Slack(s) => to_taut(p, s),
        }
    }

    /// The slack layout of the state ([`to_slack`] of a taut state; exact).
    #[inline]
    pub fn slack_view(&self, p: &Params) -> SlackState {
        match self {
            HybridState::Taut(s) => to_slack(p, s),
            HybridState::Slack(s) => *s,
        }
    }

    /// The cable tension (N) under the input `thrust` (N), `moment` (N m, body): the taut
    /// model's `T` while taut, `0` while slack.
    #[inline]
    pub fn tension(&self, p: &Params, thrust: f64, moment: &Vector3<f64>) -> f64 {
        match self {
            HybridState::Taut(s) => tension(p, s, thrust, moment),
            HybridState::Slack(_) => 0.0,
        }
    }

    /// Total mechanical energy (J), the same expression in both modes.
    pub fn energy(&self, p: &Params) -> f64 {
        match self {
            HybridState::Taut(s) => energy(p, s),
            HybridState::Slack(s) => slack_energy(p, s),
        }
    }
}

/// What happened at an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EventKind {
    /// The cable went slack (taut → slack; no impulse).
    Slack,
    /// The cable snapped taut (slack → taut, with the impact impulse).
    Taut,
}

impl EventKind {
    /// `"slack"` or `"taut"`.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Slack => "slack",
            EventKind::Taut => "taut",
        }
    }
}

/// A located mode switch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// Simulated time of the switch, s (within `event_tol` of the true guard crossing of
    /// the integrated trajectory).
    pub time: f64,
    /// The kind of switch; the mode just after it.
    pub kind: EventKind,
    /// The impact impulse `P` (N s) of a [`EventKind::Taut`] event; `0` for `Slack`.
    pub impulse: f64,
}

/// Options of the hybrid integration: the impact law, the event tolerance and the
/// Zeno rule (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HybridOptions {
    /// Coefficient of restitution `e ∈ [0, 1]` of the slack → taut impact; 0 (default)
    /// is the perfectly inelastic cable.
    pub restitution: f64,
    /// Width (s) to which event times are bracketed; default 1e-9 s.
    pub event_tol: f64,
    /// Tension hysteresis (N): taut stays taut while `T ≥ −tension_tol`; a resting
    /// contact re-tautens when `T > tension_tol`. Default 1e-9 N.
    pub tension_tol: f64,
    /// Separating speed (m/s) at or below which an impact is inelastic and a cable at
    /// full length is a contact. Default 1e-3 m/s.
    pub contact_speed: f64,
    /// Most events watched in one step (default 64); the rest of the step then runs in
    /// its mode without guards.
    pub max_events_per_step: usize,
}

impl Default for HybridOptions {
    fn default() -> Self {
        HybridOptions { restitution: 0.0, event_tol: 1e-9, tension_tol: 1e-9, contact_speed: 1e-3, max_events_per_step: 64 }
    }
}

impl HybridOptions {
    /// Checks every option; messages name the option.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.restitution) {
            return Err(Error::invalid("restitution", self.restitution, "in [0, 1] (0 inelastic, 1 elastic)"));
        }
        if !(self.event_tol.is_finite() && self.event_tol > 0.0) {
            return Err(Error::invalid("event_tol", self.event_tol, "finite and > 0 (seconds)"));
        }
        if !(self.tension_tol.is_finite() && self.tension_tol >= 0.0) {
            return Err(Error::invalid("tension_tol", self.tension_tol, "finite and >= 0 (N)"));
        }
        if !(self.contact_speed.is_finite() && self.contact_speed >= 0.0) {
            return Err(Error::invalid("contact_speed", self.contact_speed, "finite and >= 0 (m/s)"));
        }
        if self.max_events_per_step == 0 {
            return Err(Error::invalid("max_events_per_step", 0, ">= 1"));
        }
        Ok(())
    }
}

/// Advances the hybrid system by one step of `dt` seconds from time `t` (s) with the input
/// `u` (thrust N along `b3`, moment N m body) held, switching modes at the
/// located guard crossings (module documentation) and reporting each switch to
/// `on_event` in time order. Returns the state at `t + dt` in the layout of its mode.
///
/// `dt = 0` only applies the guards at `t` (a new input that makes the tension negative
/// makes the cable slack; a cable at full length that separates snaps taut).
/// The state is checked: finite, and on the manifold to [`crate::MANIFOLD_TOL`] (taut:
/// `|q| = 1`, `ω ⊥ q`, `R ∈ SO(3)`; slack: `R ∈ SO(3)` and the load within the cable's
/// reach, [`super::slack::check_cable_reach`]).
///
/// # Errors
/// Invalid options, a non-finite or negative `dt`, a non-finite input, a state that is
/// not finite or off the manifold, a step whose result (state or impulse) is not finite
/// (the inputs overflow), a step too long for its flight (naming `dt`; [`advance_in_pieces`]
/// takes such a step in pieces): a slack flight that ends beyond the cable's reach with no
/// impact located, or an impact located with the load moving inward faster than
/// `contact_speed` (its impulse would push); no event is reported with a non-finite impulse.
///
/// ```
/// use offsetquad::{Input, Params, TautState};
/// use offsetquad::dynamics::hybrid::{advance, HybridOptions, HybridState, Mode};
/// use nalgebra::Vector3;
/// let p = Params::paper();
/// let x = HybridState::Taut(TautState::hover(Vector3::zeros(), 0.0));
/// let mut events = Vec::new();
/// // A negative thrust pushes S towards the hanging load: the tension is negative at
/// // once and the cable goes slack at t = 0 (any f > 0 would keep this load taut).
/// let y = advance(&p, &x, &Input::new(-1.0, Vector3::zeros()), 0.0, 1e-3, &HybridOptions::default(), &mut |e| events.push(e)).unwrap();
/// assert_eq!(y.mode(), Mode::Slack);
/// assert_eq!(events[0].time, 0.0);
/// ```
pub fn advance(
    p: &Params,
    x: &HybridState,
    u: &Input,
    t: f64,
    dt: f64,
    opts: &HybridOptions,
    on_event: &mut dyn FnMut(Event),
) -> Result<HybridState> {
    check_args(p, x, u, t, dt, opts)?;
    let y = advance_unchecked(p, x, u, t, dt, opts, on_event)?;
    check_result(&y)
}

/// [`advance`] with the events appended to `events`, and a step that [`advance`] refuses
/// because its flight could not be resolved in one piece taken again in pieces. Those are a
/// slack flight that would end beyond the cable's reach with no impact located (RK4 over a
/// long step, or with a fast spin, can carry the load out where the flight itself comes
/// back to `L` first; or chattering events at one instant use up `max_events_per_step`),
/// and an impact located while the load moves inward (a crossing of `L` that only the
/// long step's RK4 path makes). Such a step is taken as two halves, and each piece of it is
/// kept only when it agrees with its own two halves to [`PIECE_TOL`] (step doubling: RK4's
/// error over the piece is about 16/15 of the difference; the halves are kept), else
/// split again, into 2 to 16 equal pieces as RK4's `h^5` local error asks, down to pieces
/// of `dt / 2^MAX_SPLIT_DEPTH`; there the step is refused, naming `dt`. A step that
/// [`advance`] takes is taken the same, bit for bit (its events too);
/// `max_events_per_step` then counts per piece. The events of the attempts not kept
/// are dropped, which is why this takes a `Vec` where [`advance`] takes a callback.
pub fn advance_in_pieces(
    p: &Params,
    x: &HybridState,
    u: &Input,
    t: f64,
    dt: f64,
    opts: &HybridOptions,
    events: &mut Vec<Event>,
) -> Result<HybridState> {
    check_args(p, x, u, t, dt, opts)?;
    let y = advance_in_pieces_unchecked(p, x, u, t, dt, opts, events)?;
    check_result(&y)
}

/// How many times [`advance_in_pieces`] halves a step at most (pieces of `dt / 1024`).
pub const MAX_SPLIT_DEPTH: u32 = 10;

/// How closely a piece of a split step must agree with its two halves to be kept
/// ([`advance_in_pieces`]): each vector of the slack layout (m, m/s, R's rows, rad/s)
/// within `PIECE_TOL · (1 + |vector|)`.
pub const PIECE_TOL: f64 = 1e-6;

/// The fixed arguments of one step taken in pieces.
type Ctx<'a> = (&'a Params, &'a Input, &'a HybridOptions);

/// [`advance_in_pieces`] after its argument checks.
pub(crate) fn advance_in_pieces_unchecked(
    p: &Params,
    x: &HybridState,
    u: &Input,
    t: f64,
    dt: f64,
    opts: &HybridOptions,
    events: &mut Vec<Event>,
) -> Result<HybridState> {
    let mark = events.len();
    match attempt(p, x, u, t, dt, opts, &mut |e| events.push(e)) {
        Err(f) if f.splits() => {
            events.truncate(mark);
            split_into((p, u, opts), x, t, dt, 1, 1, events)
        }
        other => other,
    }
    .map_err(|f| f.error(dt))
}

/// One attempt at a piece whose result another piece starts from: a non-finite result is
/// refused here, as [`advance`] refuses it, not as the next piece's argument.
fn piece_attempt(
    (p, u, opts): Ctx<'_>,
    x: &HybridState,
    t: f64,
    h: f64,
    events: &mut Vec<Event>,
) -> std::result::Result<HybridState, Failed> {
    let y = attempt(p, x, u, t, h, opts, &mut |e| events.push(e))?;
    Ok(check_result(&y)?)
}

/// The piece of `h` s from `x` at `t` as `2^levels` equal pieces (halves of halves), each
/// a [`checked_piece`] at split depth `depth` (the pieces' own).
fn split_into(
    ctx: Ctx<'_>,
    x: &HybridState,
    t: f64,
    h: f64,
    depth: u32,
    levels: u32,
    events: &mut Vec<Event>,
) -> std::result::Result<HybridState, Failed> {
    if levels == 0 {
        return checked_piece(ctx, x, t, h, depth, events);
    }
    let half = 0.5 * h;
    let y = split_into(ctx, x, t, half, depth, levels - 1, events)?;
    split_into(ctx, &y, t + half, h - half, depth, levels - 1, events)
}

/// How many levels deeper than `depth` a piece whose halves disagree with it by `diff`
/// is split: RK4's disagreement falls as `h^5`, so by `(diff / PIECE_TOL)^(1/5)` the
/// pieces that should agree are that many times shorter (one level at least, at most
/// four at once, so a disagreement that is not smooth, at an event, costs little more
/// than halving; never past [`MAX_SPLIT_DEPTH`]).
fn levels_for(diff: f64, depth: u32) -> u32 {
    let want = ((diff / PIECE_TOL).log2() / 5.0).ceil();
    let want = if want.is_finite() { want.clamp(1.0, 4.0) as u32 } else { 1 };
    want.min(MAX_SPLIT_DEPTH - depth).max(1)
}

/// A piece of `h` s of a split step, at split depth `depth`: taken whole and as two plain
/// halves; the halves are kept when the two agree ([`agree`]), else the piece is split
/// further ([`split_into`], [`levels_for`]) down to [`MAX_SPLIT_DEPTH`], where it fails.
fn checked_piece(
    ctx: Ctx<'_>,
    x: &HybridState,
    t: f64,
    h: f64,
    depth: u32,
    events: &mut Vec<Event>,
) -> std::result::Result<HybridState, Failed> {
    let deeper = depth < MAX_SPLIT_DEPTH;
    let mark = events.len();
    let whole = match piece_attempt(ctx, x, t, h, events) {
        Err(f) if f.splits() && deeper => {
            events.truncate(mark);
            return split_into(ctx, x, t, h, depth + 1, 1, events);
        }
        other => other?,
    };
    let mid = events.len();
    let half = 0.5 * h;
    let split = piece_attempt(ctx, x, t, half, events).and_then(|y| piece_attempt(ctx, &y, t + half, h - half, events));
    match split {
        Ok(y) => match agree(ctx.0, &whole, &y) {
            Ok(()) => {
                events.drain(mark..mid);
                Ok(y)
            }
            Err(diff) if deeper => {
                events.truncate(mark);
                let levels = levels_for(diff, depth);
                split_into(ctx, x, t, h, depth + levels, levels, events)
            }
            Err(diff) => Err(Failed::Disagree { t0: t, h, diff }),
        },
        Err(f) if f.splits() && deeper => {
            events.truncate(mark);
            split_into(ctx, x, t, h, depth + 1, 1, events)
        }
        Err(f) => Err(f),
    }
}

/// Whether two results of one piece agree to [`PIECE_TOL`], compared in the slack layout
/// (a taut state is mapped to it, so a piece ending taut and its halves ending at full
/// length but slack compare by their positions and velocities) vector by vector: `x_L`,
/// `v_L`, `x_Q`, `v_Q`, the rows of `R` and `Omega`, each difference relative to
/// `1 + |vector|` (m, m/s, rad/s); `Err` the largest.
fn agree(p: &Params, a: &HybridState, b: &HybridState) -> std::result::Result<(), f64> {
    let worst = disagreement(p, a, b);
    if worst <= PIECE_TOL {
        Ok(())
    } else {
        Err(worst)
    }
}

/// The largest relative difference of [`agree`].
fn disagreement(p: &Params, a: &HybridState, b: &HybridState) -> f64 {
    let (a, b) = (a.slack_view(p).to_array(), b.slack_view(p).to_array());
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    a.chunks_exact(3).zip(b.chunks_exact(3)).fold(0.0, |worst: f64, (u, w)| {
        let d = [u[0] - w[0], u[1] - w[1], u[2] - w[2]];
        worst.max(norm(&d) / (1.0 + norm(u).max(norm(w))))
    })
}

/// The checks of [`advance`]'s arguments.
fn check_args(p: &Params, x: &HybridState, u: &Input, t: f64, dt: f64, opts: &HybridOptions) -> Result<()> {
    opts.validate()?;
    if !(dt.is_finite() && dt >= 0.0) {
        return Err(Error::invalid("dt", dt, "finite and >= 0 (seconds)"));
    }
    if !u.thrust.is_finite() {
        return Err(Error::invalid("thrust", u.thrust, "finite"));
    }
    if !u.moment.iter().all(|m| m.is_finite()) {
        return Err(Error::invalid("moment", fmt_vec(u.moment.as_slice()), "finite"));
    }
    check_finite("t", &[t])?;
    match x {
        HybridState::Taut(s) => s.check_manifold(crate::state::MANIFOLD_TOL)?,
        HybridState::Slack(s) => {
            super::slack::check_slack(s, crate::state::MANIFOLD_TOL, "state")?;
            super::slack::check_cable_reach(p, s, "state")?
        }
    }
    Ok(())
}

/// Refuses a non-finite result of a step (or of a sub-step inside it).
fn check_result(y: &HybridState) -> Result<HybridState> {
    if !y.to_array().iter().all(|v| v.is_finite()) {
        return Err(Error::invalid(
            "state after the step",
            "a non-finite result",
            format!("finite ({})", crate::batch::failed_because("step")),
        ));
    }
    Ok(*y)
}

/// Why an attempt at a step failed: its slack flight from `t0` over `h` s ended `d` m from
/// the suspension point, beyond the cable's reach, with no impact located; an impact was
/// located at `t0` with the load moving inward at `v` m/s; a piece of a split step from
/// `t0` of `h` s disagreed with its halves by `diff` ([`agree`]) at the last depth; or
/// another error. The first two may be resolved by pieces of the step
/// ([`advance_in_pieces`]).
enum Failed {
    Beyond { t0: f64, h: f64, d: f64, l: f64 },
    Inward { t0: f64, v: f64 },
    Disagree { t0: f64, h: f64, diff: f64 },
    Other(Error),
}

impl From<Error> for Failed {
    fn from(e: Error) -> Self {
        Failed::Other(e)
    }
}

impl Failed {
    /// Whether pieces of the step may resolve it.
    fn splits(&self) -> bool {
        matches!(self, Failed::Beyond { .. } | Failed::Inward { .. })
    }

    /// The error of a step of `dt` s that failed so: the refusals of a flight the step
    /// could not resolve name `dt` and the piece of it that failed (the fix: a smaller `dt`).
    fn error(self, dt: f64) -> Error {
        let fix = "; take a smaller dt";
        let why = match self {
            Failed::Other(e) => return e,
            Failed::Beyond { t0, h, d, l } => format!(
                "short enough to locate the taut event: the slack flight from t = {} s over {} s carried the load \
                 to {d} m from the suspension point, beyond the cable length L = {l} m, and no crossing of L was found \
                 inside it (a fast spin or a long step){fix}",
                fmt_time(t0),
                fmt_time(h)
            ),
            Failed::Inward { t0, v } => format!(
                "short enough to locate the taut event: the cable reached full length at t = {} s with the load \
                 moving inward at {v:.3e} m/s, a crossing only the step's RK4 path makes (a fast spin or a long step){fix}",
                fmt_time(t0)
            ),
            Failed::Disagree { t0, h, diff } => format!(
                "short enough for RK4 on the flight: the step was split, and its piece from t = {} s of {} s and \
                 that piece's two halves disagree by {diff:.2e} (relative; at most {PIECE_TOL:.0e} is kept) (a fast \
                 spin or a long step){fix}",
                fmt_time(t0),
                fmt_time(h)
            ),
        };
        Error::invalid("dt", format!("{dt} s"), why)
    }
}

/// [`advance`] after its argument checks: for callers that already guarantee valid options,
/// finite inputs and a state on the manifold (the simulator, which validates once and then
/// only feeds its own projected states and checks finiteness after every step).
pub(crate) fn advance_unchecked(
    p: &Params,
    x: &HybridState,
    u: &Input,
    t: f64,
    dt: f64,
    opts: &HybridOptions,
    on_event: &mut dyn FnMut(Event),
) -> Result<HybridState> {
    attempt(p, x, u, t, dt, opts, on_event).map_err(|f| f.error(dt))
}

/// [`advance_unchecked`], telling a flight beyond the cable's reach from other failures.
fn attempt(
    p: &Params,
    x: &HybridState,
    u: &Input,
    t: f64,
    dt: f64,
    opts: &HybridOptions,
    on_event: &mut dyn FnMut(Event),
) -> std::result::Result<HybridState, Failed> {
    let (thrust, moment) = (u.thrust, &u.moment);
    let mut run = Run { p, f: thrust, m: *moment, ext: u.external, opts, on_event, events: 0 };
    let mut x = *x;
    let mut tau = 0.0;
    loop {
        let h = dt - tau;
        let watch = run.events < opts.max_events_per_step;
        match x {
            HybridState::Taut(s) => {
                if !watch {
                    return Ok(HybridState::Taut(run.step_taut(&s, h)));
                }
                match run.taut_substep(&s, h) {
                    Substep::Done(y) => return Ok(y),
                    Substep::Switch(hb, y) => {
                        tau = if hb >= h { dt } else { tau + hb };
                        run.emit(t + tau, EventKind::Slack, 0.0);
                        x = check_result(&y)?;
                    }
                }
            }
            HybridState::Slack(s) => {
                if !watch {
                    let y = run.step_slack(&s, h);
                    run.check_reach(&y, t + tau, h)?;
                    return Ok(HybridState::Slack(y));
                }
                match run.slack_substep(&s, h, t + tau)? {
                    Substep::Done(y) => return Ok(y),
                    Substep::Switch(ha, y) => {
                        tau = if ha >= h { dt } else { tau + ha };
                        // An overflow inside the step is said as one, not as a bad state at
                        // the impact (hostile trial helper-77).
                        x = run.snap(&check_result(&y)?.slack_view(p), t + tau)?;
                    }
                }
            }
        }
    }
}

/// Outcome of integrating the rest of a step in one mode.
enum Substep {
    /// No event: the state at the end of the step.
    Done(HybridState),
    /// An event after `h` seconds of the sub-step: the state there (taut → slack: already
    /// mapped to the slack layout; slack → taut: the slack state before the impact).
    Switch(f64, HybridState),
}

/// The fixed context of one [`advance`] call.
struct Run<'a> {
    p: &'a Params,
    f: f64,
    m: Vector3<f64>,
    /// External forces held over the step (zero: the paper's equations, bit for bit).
    ext: super::External,
    opts: &'a HybridOptions,
    on_event: &'a mut dyn FnMut(Event),
    events: usize,
}

impl Run<'_> {
    fn emit(&mut self, time: f64, kind: EventKind, impulse: f64) {
        self.events += 1;
        (self.on_event)(Event { time, kind, impulse });
    }

    fn tension(&self, s: &TautState) -> f64 {
        self.derivative(s).1
    }

    /// The taut derivative and tension under the held input (and external forces).
    #[inline]
    fn derivative(&self, s: &TautState) -> (TautState, f64) {
        if self.ext.is_zero() {
            taut_derivative(self.p, s, self.f, &self.m)
        } else {
            super::taut_derivative_external(self.p, s, self.f, &self.m, &self.ext)
        }
    }

    /// One taut RK4 step with projection under the held input (and external forces).
    #[inline]
    fn step_taut(&self, s: &TautState, h: f64) -> TautState {
        if self.ext.is_zero() {
            step_taut(self.p, s, self.f, &self.m, h)
        } else {
            rk4(s, h, |y| self.derivative(y).0).project()
        }
    }

    /// One slack RK4 step under the held input (and external forces).
    #[inline]
    fn step_slack(&self, s: &SlackState, h: f64) -> SlackState {
        if self.ext.is_zero() {
            return step_slack(self.p, s, self.f, &self.m, h);
        }
        let x = rk4(s, h, |y| super::slack_derivative_external(self.p, y, self.f, &self.m, &self.ext));
        SlackState { rot: crate::math::reorthonormalize(&x.rot), ..x }
    }

    /// Taut mode for the rest of the step (`h` s): the guard is `T < −tension_tol`.
    fn taut_substep(&self, s: &TautState, h: f64) -> Substep {
        let (p, tol) = (self.p, self.opts.tension_tol);
        if h <= 0.0 {
            return if self.tension(s) < -tol {
                Substep::Switch(0.0, HybridState::Slack(to_slack(p, s)))
            } else {
                Substep::Done(HybridState::Taut(*s))
            };
        }
        // The step itself, keeping the stage tensions: the first is T at the start (the
        // immediate guard), the others reveal a dip below zero inside the step.
        let mut stage_t = [0.0; 4];
        let mut k = 0;
        let s1 = rk4(s, h, |y| {
            let (d, tt) = self.derivative(y);
            stage_t[k.min(3)] = tt;
            k += 1;
            d
        })
        .project();
        let t0 = stage_t[0];
        if t0 < -tol {
            return Substep::Switch(0.0, HybridState::Slack(to_slack(p, s)));
        }
        let t_min = stage_t[1].min(stage_t[2]).min(stage_t[3]);
        let t1 = self.tension(&s1);
        // Locate T = 0 when the step starts with T > 0; a step starting inside the
        // hysteresis band [−tol, 0] locates T = −tol instead.
        let level = if t0 > 0.0 { 0.0 } else { -tol };
        let bracket = if t1 < -tol {
            Some((h, level - t1, s1))
        } else if t_min < -tol {
            let sm = self.step_taut(s, 0.5 * h);
            let tm = self.tension(&sm);
            (tm < -tol).then_some((0.5 * h, level - tm, sm))
        } else {
            None
        };
        let Some((hb, gb, sb)) = bracket else {
            return Substep::Done(HybridState::Taut(s1));
        };
        let ga = level - t0;
        let (hb, sb) = if ga >= 0.0 {
            (0.0, *s)
        } else {
            let eval = |hh: f64| {
                let y = self.step_taut(s, hh);
                (level - self.tension(&y), y)
            };
            locate(eval, (0.0, ga, *s), (hb, gb, sb), self.opts.event_tol).1
        };
        Substep::Switch(hb, HybridState::Slack(to_slack(p, &sb)))
    }

    /// The slack guard's gap `|x_L − x_S| − L` (m) of `y`: ≥ 0 at or beyond full length.
    #[inline]
    fn gap(&self, y: &SlackState) -> f64 {
        cable_vector(self.p, y).norm() - self.p.cable_length
    }

    /// Fails on the slack state `y` that a sub-step of `h` s from `t0` left beyond the
    /// cable's reach (more than [`REACH_TOL`] L: an impact the step could not locate); the
    /// next call would refuse `y` as its argument anyway.
    fn check_reach(&self, y: &SlackState, t0: f64, h: f64) -> std::result::Result<(), Failed> {
        match beyond_reach(self.p, y) {
            Some(d) => Err(Failed::Beyond { t0, h, d, l: self.p.cable_length }),
            None => Ok(()),
        }
    }

    /// The first impact inside a slack sub-step of `h` s from `s`, found from probes on ever
    /// finer uniform grids (16, 128, 1024 points; each probe one RK4 step from `s`, as
    /// [`locate`] evaluates) and located between the two probes around it: the gap
    /// `|x_L − x_S| − L` returning to `≥ 0` after a probe inside (located on the gap), or, at
    /// full length from one probe to the next, the separation speed passing `contact_speed`
    /// (located on the speed). What the end points of a long step, or of one with a fast
    /// spin, hide. `(h, state)` on the inner side of a gap bracket, on the outer side of a
    /// speed bracket (as the callers' single-bracket cases); `None` when no probe shows one.
    fn first_impact(&self, s: &SlackState, h: f64) -> Option<(f64, SlackState)> {
        let (p, cs, tol) = (self.p, self.opts.contact_speed, self.opts.event_tol);
        let gap = |y: &SlackState| self.gap(y);
        let eval_gap = |hh: f64| {
            let y = self.step_slack(s, hh);
            (gap(&y), y)
        };
        let eval_speed = |hh: f64| {
            let y = self.step_slack(s, hh);
            (separation_speed(p, &y) - cs, y)
        };
        let start = (0.0, gap(s), separation_speed(p, s), *s);
        for k in [16usize, 128, 1024] {
            let mut prev = start;
            for j in 1..=k {
                let hh = h * j as f64 / k as f64;
                let y = self.step_slack(s, hh);
                let (g, v) = (gap(&y), separation_speed(p, &y));
                if !(g.is_finite() && v.is_finite()) {
                    return None;
                }
                if g >= 0.0 && prev.1 < 0.0 {
                    return Some(locate(eval_gap, (prev.0, prev.1, prev.3), (hh, g, y), tol).0);
                }
                if g >= 0.0 && v > cs && prev.2 <= cs {
                    return Some(locate(eval_speed, (prev.0, prev.2 - cs, prev.3), (hh, v - cs, y), tol).1);
                }
                prev = (hh, g, v, y);
            }
        }
        None
    }

    /// Whether a slack sub-step of `h` s from `s` to `s1` is long for its motion (more than
    /// half a radian of the body's spin, of the load's swing about the suspension point or of
    /// a pendulum under the thrust's acceleration): the cubic model of the gap from the end
    /// points then cannot be trusted to show an impact in between, and [`Run::first_impact`]
    /// probes the step. Never on the paper's runs (dt = 1 ms: that needs spins of 500 rad/s).
    fn is_long(&self, s: &SlackState, s1: &SlackState, h: f64) -> bool {
        let p = self.p;
        let spin = s.big_omega.norm().max(s1.big_omega.norm());
        let swing = (s.v_l - s.v_q).norm().max((s1.v_l - s1.v_q).norm()) / p.cable_length;
        let pendulum = ((p.gravity + self.f.abs() / p.quad_mass) / p.cable_length).sqrt();
        h * (spin + swing + pendulum) > 0.5
    }

    /// Slack mode for the rest of the step (`h` s, starting at `t0`): the guard is
    /// `|x_L − x_S| ≥ L` while separating. Returns the slack state at the impact, on the
    /// inner side of the located bracket (the gap is `≤ L` there, so a rebound starts
    /// strictly inside). A sub-step that would end beyond the cable's reach with no impact
    /// found fails ([`Run::check_reach`]).
    fn slack_substep(&self, s: &SlackState, h: f64, t0: f64) -> std::result::Result<Substep, Failed> {
        let p = self.p;
        let (cs, tol) = (self.opts.contact_speed, self.opts.tension_tol);
        let gap = |y: &SlackState| self.gap(y);
        let (phi0, v0) = (gap(s), separation_speed(p, s));
        if phi0 >= 0.0 && (v0 > cs || (v0 >= -cs && self.tension(&to_taut(p, s)) > tol)) {
            // At full length and separating (an impact), or a resting contact that pulls.
            return Ok(Substep::Switch(0.0, HybridState::Slack(*s)));
        }
        if h <= 0.0 {
            return Ok(Substep::Done(HybridState::Slack(*s)));
        }
        let s1 = self.step_slack(s, h);
        let (phi1, v1) = (gap(&s1), separation_speed(p, &s1));
        let eval_gap = |hh: f64| {
            let y = self.step_slack(s, hh);
            (gap(&y), y)
        };
        let tol_t = self.opts.event_tol;
        if phi0 < 0.0 {
            let bracket = if phi1 >= 0.0 {
                Some((h, phi1, s1))
            } else {
                // Both ends inside: did the gap poke out in between? Probe the maximum of
                // the cubic Hermite model of the gap (values and rates v_rel at both ends).
                hermite_max(phi0, v0 * h, phi1, v1 * h).and_then(|theta| {
                    let (pm, sm) = eval_gap(theta * h);
                    (pm >= 0.0).then_some((theta * h, pm, sm))
                })
            };
            return Ok(match bracket {
                // A long step may hide an impact the cubic misses (hostile trial helper-75).
                None if self.is_long(s, &s1, h) => match self.first_impact(s, h) {
                    Some((ha, sa)) => Substep::Switch(ha, HybridState::Slack(sa)),
                    None => Substep::Done(HybridState::Slack(s1)),
                },
                None => Substep::Done(HybridState::Slack(s1)),
                Some(b) => {
                    let (ha, sa) = locate(eval_gap, (0.0, phi0, *s), b, tol_t).0;
                    Substep::Switch(ha, HybridState::Slack(sa))
                }
            });
        }
        // Resting at full length (|v_rel| ≤ contact_speed or moving in): the cable
        // re-tautens if, still at full length, it starts separating faster than
        // contact_speed during the step.
        // If instead the load went inside and came back out (a long step, a fast spin: the
        // end points do not show it), the impact is the gap's return to L, not a speed.
        let reach = REACH_TOL * p.cable_length;
        if phi1 >= 0.0 && v1 > cs {
            let eval_speed = |hh: f64| {
                let y = self.step_slack(s, hh);
                (separation_speed(p, &y) - cs, y)
            };
            let (hb, sb) = locate(eval_speed, (0.0, v0 - cs, *s), (h, v1 - cs, s1), tol_t).1;
            if gap(&sb) >= -reach {
                return Ok(Substep::Switch(hb, HybridState::Slack(sb)));
            }
            if let Some((ha, sa)) = self.first_impact(s, h) {
                return Ok(Substep::Switch(ha, HybridState::Slack(sa)));
            }
            return Ok(Substep::Switch(hb, HybridState::Slack(sb)));
        }
        // Ending beyond the reach, or a long step that ends inside: probe it (an impact the
        // end points hide: in and back out, or pulled taut at full length and let go).
        if phi1 > reach || self.is_long(s, &s1, h) {
            if let Some((ha, sa)) = self.first_impact(s, h) {
                return Ok(Substep::Switch(ha, HybridState::Slack(sa)));
            }
        }
        self.check_reach(&s1, t0, h)?;
        Ok(Substep::Done(HybridState::Slack(s1)))
    }

    /// The slack → taut impact at `time`, then the mode decision (module docs, Zeno rules
    /// 2-3): a rebound faster than `contact_speed` stays slack; otherwise the impact is
    /// inelastic and the cable is taut iff the taut tension is `≥ −tension_tol`.
    /// An impact located with the load moving inward faster than `contact_speed` (a
    /// crossing of `L` made by a long step's RK4 path, whose impulse would push) fails.
    fn snap(&mut self, s: &SlackState, time: f64) -> std::result::Result<HybridState, Failed> {
        let (cs, tol) = (self.opts.contact_speed, self.opts.tension_tol);
        let v_rel = separation_speed(self.p, s);
        if v_rel < -cs {
            return Err(Failed::Inward { t0: time, v: -v_rel });
        }
        let e = if self.opts.restitution * v_rel > cs { self.opts.restitution } else { 0.0 };
        let (after, impulse) = impact(self.p, s, e)?;
        if !(impulse.is_finite() && after.is_finite()) {
            return Err(Error::invalid("state at the impact", format!("impulse {impulse} N s"), "finite (the velocities overflow)").into());
        }
        self.emit(time, EventKind::Taut, impulse);
        if e > 0.0 {
            self.emit(time, EventKind::Slack, 0.0);
            return Ok(HybridState::Slack(after));
        }
        let taut = to_taut(self.p, &after);
        if self.tension(&taut) >= -tol {
            Ok(HybridState::Taut(taut))
        } else {
            self.emit(time, EventKind::Slack, 0.0);
            Ok(HybridState::Slack(after))
        }
    }
}

/// Locates the sign change of `g` on `[a, b]` with `g(a) < 0 ≤ g(b)` by the Illinois
/// method (regula falsi that halves the stale end's value), each trial kept at least
/// `tol/2` inside the bracket and a bisection whenever three trials fail to halve it.
/// `eval(h)` returns `(g(h), state at h)`. Returns both ends `(a, state)`, `(b, state)`
/// of the final bracket, whose width is `≤ tol`.
fn locate<S: Copy>(mut eval: impl FnMut(f64) -> (f64, S), lo: (f64, f64, S), hi: (f64, f64, S), tol: f64) -> ((f64, S), (f64, S)) {
    let (mut a, mut fa, mut sa) = lo;
    let (mut b, mut fb, mut sb) = hi;
    let (mut side, mut since, mut mark, mut bisect) = (0i8, 0u8, b - a, false);
    // 200 trials: enough for any bracket down to tol (bisection alone needs ~60).
    for _ in 0..200 {
        if b - a <= tol {
            break;
        }
        let mut c = if bisect { 0.5 * (a + b) } else { (a * fb - b * fa) / (fb - fa) };
        if !c.is_finite() {
            c = 0.5 * (a + b);
        }
        let c = c.clamp(a + 0.5 * tol, b - 0.5 * tol);
        let (gc, sc) = eval(c);
        if gc >= 0.0 {
            (b, fb, sb) = (c, gc, sc);
            if side > 0 {
                fa *= 0.5;
            }
            side = 1;
        } else {
            (a, fa, sa) = (c, gc, sc);
            if side < 0 {
                fb *= 0.5;
            }
            side = -1;
        }
        since += 1;
        bisect = false;
        if since == 3 {
            bisect = b - a > 0.5 * mark;
            mark = b - a;
            since = 0;
        }
    }
    ((a, sa), (b, sb))
}

/// The interior maximiser `θ ∈ (0, 1)` of the cubic Hermite interpolant with values
/// `y0, y1` and (scaled) slopes `d0, d1` at `θ = 0, 1`, if it exceeds both end values.
fn hermite_max(y0: f64, d0: f64, y1: f64, d1: f64) -> Option<f64> {
    // p(θ) = y0 + d0 θ + c2 θ² + c3 θ³.
    let c2 = 3.0 * (y1 - y0) - 2.0 * d0 - d1;
    let c3 = 2.0 * (y0 - y1) + d0 + d1;
    let p = |th: f64| y0 + th * (d0 + th * (c2 + th * c3));
    // p'(θ) = d0 + 2 c2 θ + 3 c3 θ² = 0.
    let (qa, qb, qc) = (3.0 * c3, 2.0 * c2, d0);
    let mut best: Option<f64> = None;
    let mut consider = |th: f64| {
        if th > 0.0 && th < 1.0 && p(th) > y0.max(y1) && best.is_none_or(|b| p(th) > p(b)) {
            best = Some(th);
        }
    };
    if qa.abs() < 1e-300 {
        if qb != 0.0 {
            consider(-qc / qb);
        }
    } else {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            consider((-qb + sq) / (2.0 * qa));
            consider((-qb - sq) / (2.0 * qa));
        }
    }
    best.filter(|&th| p(th) >= 0.0)
}

#[cfg(test)]
#[path = "hybrid_tests.rs"]
mod tests;

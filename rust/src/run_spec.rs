//! The run arguments of the bindings' `simulate` and `simulate_many` as the caller gave them
//! (`None`: not given), with their defaults and checks ([`RunSpec::options`]), the checked
//! `thrust_limits`, how a run that ended early is reported ([`failure`]), and the checked
//! single hybrid step of `hybrid_step` ([`hybrid_step`]).

use crate::dynamics::hybrid::{advance_in_pieces, Event, HybridOptions, HybridState, Mode};
use crate::error::{Error, Result};
use crate::sim::{Cable, SimFailure, SimOptions, SimRecord};
use crate::state::STATE_DIM;

/// The run arguments shared by `simulate` and `simulate_many` (no thrust limits, no vehicle).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSpec {
    /// Duration, s.
    pub duration: f64,
    /// Step, s.
    pub dt: f64,
    /// Record every this many steps (default 1).
    pub record_every: Option<usize>,
    /// The run stops when `|x_L|` exceeds this, m (default 1e4).
    pub envelope: Option<f64>,
    /// The cable model (its hybrid options from [`RunSpec::hybrid_options`]).
    pub cable: Cable,
}

impl RunSpec {
    /// `record_every` when not given.
    pub const RECORD_EVERY: usize = 1;
    /// `envelope` when not given, m.
    pub const ENVELOPE: f64 = 1e4;

    /// The hybrid options of a run: the restitution given (default 0), the rest default;
    /// checked whatever the cable model (a bad value is refused, not ignored by a taut run).
    pub fn hybrid_options(restitution: Option<f64>) -> Result<HybridOptions> {
        let hybrid = HybridOptions { restitution: restitution.unwrap_or(HybridOptions::default().restitution), ..Default::default() };
        hybrid.validate()?;
        Ok(hybrid)
    }

    /// The options of the run, checked (the step count must fit).
    pub fn options(&self) -> Result<SimOptions<'static>> {
        let (duration, dt, cable) = (self.duration, self.dt, self.cable);
        let record_every = self.record_every.unwrap_or(Self::RECORD_EVERY);
        let opts =
            SimOptions { duration, dt, record_every, envelope: self.envelope.unwrap_or(Self::ENVELOPE), cable, ..Default::default() };
        opts.steps()?;
        Ok(opts)
    }
}

/// `thrust_limits` of `shape` holding `values`: `(min, max)`, N (infinite bounds allowed).
pub fn thrust_limits(values: &[f64], shape: &[usize]) -> Result<(f64, f64)> {
    match values {
        [lo, hi] if shape == [2] => Ok((*lo, *hi)),
        _ => Err(Error::invalid("thrust_limits", format!("shape {}", crate::error::fmt_shape(shape)), "None or (min, max) in N")),
    }
}

/// How a run ended early, for the Python wrapper: `(kind, message, time, step)` with kind
/// "diverged" or "interrupted".
pub type Failure = (&'static str, String, f64, usize);

/// `initial_states` of shape `(24,)` (one taut state, shared) or `(N, 24)`, holding `values`:
/// each checked on the manifold (a row's error names `initial_states[i]`, a shared
/// state's `initial_states`).
pub fn initial_states(values: &[f64], shape: &[usize]) -> Result<Vec<HybridState>> {
    crate::error::check_len("initial_states", values.len(), shape)?;
    // Rows are named `initial_states[i]` (as the envelope check names them), a shared
    // state `initial_states`.
    let row = |i: usize| crate::batch::read_state(values, i, false).map_err(|e| crate::batch::prefix_as(e, "initial_states", i, true));
    match shape {
        [n, STATE_DIM] => (0..*n).map(|i| row(i).map(HybridState::Taut)).collect(),
        _ => {
            let named = under("initial_states");
            let x = crate::TautState::from_slice(values).map_err(&named)?;
            x.check_manifold(crate::state::MANIFOLD_TOL).map_err(&named)?;
            Ok(vec![HybridState::Taut(x)])
        }
    }
}

/// The [`Failure`] of a run stopped by `error` (`None`: a bad argument, no partial run).
pub fn failure(error: &Error) -> Option<Failure> {
    match error {
        Error::Diverged { time, step, .. } => Some(("diverged", error.to_string(), *time, *step)),
        Error::Interrupted { time, step } => Some(("interrupted", error.to_string(), *time, *step)),
        Error::Invalid { .. } | Error::TooBig { .. } => None,
    }
}

/// The [`Failure`] of a run interrupted by the caller (Ctrl-C) after recording `rec`.
pub fn interrupted(rec: &SimRecord) -> Failure {
    let t_end = rec.t.last().copied().unwrap_or(0.0);
    ("interrupted", format!("interrupted at t = {t_end} s"), t_end, rec.len())
}

/// What a run returns from its `outcome`, `interrupted` when the caller stopped it (Ctrl-C,
/// seen by the signal poll or raised inside a callback): the record (the partial one of a
/// run that ended early) with `None` or the [`Failure`] that ended it, or the error of a run
/// that did not start (a bad argument: no partial record).
pub fn outcome(outcome: std::result::Result<SimRecord, SimFailure>, interrupted: bool) -> Result<(SimRecord, Option<Failure>)> {
    match (outcome, interrupted) {
        (Ok(rec), false) => Ok((rec, None)),
        (outcome, true) => {
            let rec = outcome.unwrap_or_else(|fail| fail.record);
            let info = self::interrupted(&rec);
            Ok((rec, Some(info)))
        }
        (Err(fail), false) => match failure(&fail.error) {
            Some(info) => Ok((fail.record, Some(info))),
            None => Err(fail.error),
        },
    }
}

/// An error of the argument `arg`, its field named under it (`initial_state: q (state[6:9])`).
fn under(arg: &str) -> impl Fn(Error) -> Error + '_ {
    move |e| match e {
        Error::Invalid { field, value, expected } => Error::Invalid { field: format!("{arg}: {field}"), value, expected },
        other => other,
    }
}

/// The modes of `simulate`'s `initial_mode`: whether the initial state is slack.
pub const INITIAL_MODES: [(&str, bool); 2] = [("taut", false), ("slack", true)];

/// `simulate`'s `initial_state` (its 24 entries `values`) in the layout of its mode: taut,
/// checked on the manifold to [`crate::MANIFOLD_TOL`], or slack (checked finite); an error
/// names `initial_state`.
pub fn initial_state(values: &[f64], slack: bool) -> Result<HybridState> {
    let named = under("initial_state");
    if slack {
        return crate::SlackState::from_slice(values).map(HybridState::Slack).map_err(named);
    }
    let x = crate::TautState::from_slice(values).map_err(&named)?;
    x.check_manifold(crate::MANIFOLD_TOL).map_err(named)?;
    Ok(HybridState::Taut(x))
}

/// The `(24,)` state `data` in the layout of `mode`, checked on its manifold.
pub fn read_hybrid(mode: Mode, data: &[f64]) -> Result<HybridState> {
    Ok(match mode {
        Mode::Taut => HybridState::Taut(crate::batch::read_state(data, 0, false)?),
        Mode::Slack => HybridState::Slack(crate::slack_batch::read_slack(data, 0, false)?),
    })
}

/// One hybrid step of `dt` s from `t` with the input `u` held, its events appended to
/// `events` ([`advance_in_pieces`]: a step whose flight it cannot locate in one piece is
/// split); `dt` must be `> 0` (a step of zero length would only apply the guards; the
/// simulator uses that internally), and a non-finite result is refused.
pub fn hybrid_step(
    p: &crate::Params,
    x: &HybridState,
    u: &crate::Input,
    (t, dt): (f64, f64),
    opts: &HybridOptions,
    events: &mut Vec<Event>,
) -> Result<HybridState> {
    crate::error::check_positive("dt", dt)?;
    let y = advance_in_pieces(p, x, u, t, dt, opts, events)?;
    if !y.to_array().iter().all(|v| v.is_finite()) {
        return Err(Error::invalid("state", "a non-finite result", format!("finite ({})", crate::batch::failed_because("step"))));
    }
    Ok(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Absent arguments take the documented defaults; a bad restitution is refused for a
    /// taut run too; a step count that does not fit is refused.
    #[test]
    fn defaults_and_checks() {
        let spec = RunSpec { duration: 1.0, dt: 0.01, record_every: None, envelope: None, cable: Cable::Taut };
        let opts = spec.options().unwrap();
        assert_eq!((opts.record_every, opts.envelope, opts.cable), (1, 1e4, Cable::Taut));
        assert_eq!(RunSpec::hybrid_options(None).unwrap(), HybridOptions::default());
        assert_eq!(RunSpec::hybrid_options(Some(0.5)).unwrap().restitution, 0.5);
        assert!(RunSpec::hybrid_options(Some(1.5)).unwrap_err().to_string().starts_with("restitution must be in [0, 1]"));
        let hybrid = RunSpec { record_every: Some(5), envelope: Some(2.0), ..spec }.options().unwrap();
        assert_eq!((hybrid.record_every, hybrid.envelope), (5, 2.0));
        assert!(RunSpec { dt: 0.0, ..spec }.options().is_err());
    }

    /// `(min, max)` passes; another shape is refused naming it.
    #[test]
    fn limits_shape() {
        assert_eq!(thrust_limits(&[0.0, f64::INFINITY], &[2]).unwrap(), (0.0, f64::INFINITY));
        let e = thrust_limits(&[0.0; 3], &[3]).unwrap_err().to_string();
        assert_eq!(e, "thrust_limits must be None or (min, max) in N, got shape (3,)");
        assert!(thrust_limits(&[0.0, 1.0], &[1, 2]).unwrap_err().to_string().ends_with("got shape (1, 2)"));
    }

    /// Divergence and interruption are partial runs; a bad argument is not.
    #[test]
    fn failures() {
        let d = Error::Diverged { time: 1.5, step: 150, reason: "x".into() };
        assert_eq!(failure(&d).map(|f| (f.0, f.2, f.3)), Some(("diverged", 1.5, 150)));
        assert!(failure(&Error::invalid("dt", 0.0, "> 0")).is_none());
        let rec = SimRecord { t: vec![0.0, 0.5], ..Default::default() };
        assert_eq!(interrupted(&rec).1, "interrupted at t = 0.5 s");
    }

    /// A step of the hover state at the hover thrust stays taut and finite (the same as
    /// `advance`); an overflowing input is refused; a state off its manifold is refused.
    #[test]
    fn checked_hybrid_step() {
        let p = crate::Params::paper();
        let x = crate::TautState::hover(nalgebra::Vector3::zeros(), 0.0).to_array();
        let f = (p.quad_mass + p.load_mass) * p.gravity;
        let u = crate::Input::new(f, nalgebra::Vector3::zeros());
        let opts = HybridOptions::default();
        let s = read_hybrid(Mode::Taut, &x).unwrap();
        assert_eq!(s, HybridState::Taut(crate::TautState::from_array(&x)));
        let y = hybrid_step(&p, &s, &u, (0.0, 0.01), &opts, &mut Vec::new()).unwrap();
        let want = crate::dynamics::hybrid::advance(&p, &s, &u, 0.0, 0.01, &opts, &mut |_| {}).unwrap();
        assert_eq!(y.to_array(), want.to_array());
        let huge = crate::Input::new(1e308, nalgebra::Vector3::new(1e308, 0.0, 0.0));
        assert!(hybrid_step(&p, &s, &huge, (0.0, 0.01), &opts, &mut Vec::new()).is_err());
        let mut off = x;
        off[6] += 0.5;
        assert!(read_hybrid(Mode::Taut, &off).is_err());
        assert!(read_hybrid(Mode::Slack, &off).is_ok());
    }

    /// One state is shared; rows are checked each, an error naming the row; a state off the
    /// manifold is refused in both shapes.
    #[test]
    fn initial_state_rows() {
        let x = crate::TautState::hover(nalgebra::Vector3::zeros(), 0.0).to_array();
        assert_eq!(initial_states(&x, &[STATE_DIM]).unwrap().len(), 1);
        let mut rows = [x, x, x].concat();
        assert_eq!(initial_states(&rows, &[3, STATE_DIM]).unwrap().len(), 3);
        rows[STATE_DIM + 6] += 0.5;
        assert!(initial_states(&rows, &[3, STATE_DIM]).unwrap_err().to_string().starts_with("initial_states[1]: "));
        assert!(initial_states(&rows[STATE_DIM..2 * STATE_DIM], &[STATE_DIM]).is_err());
    }

    /// A finished run has no failure; a diverged one keeps its record and says when; a bad
    /// argument is an error; an interrupted run keeps its record, however it ended.
    #[test]
    fn outcomes() {
        let rec = |n: usize| SimRecord { t: vec![0.5; n], ..Default::default() };
        assert_eq!(outcome(Ok(rec(2)), false).unwrap().1, None);
        let diverged = Error::Diverged { time: 1.5, step: 3, reason: "x".into() };
        let (r, info) = outcome(Err(SimFailure { error: diverged, record: rec(3) }), false).unwrap();
        assert_eq!((r.t.len(), info.map(|i| (i.0, i.2, i.3))), (3, Some(("diverged", 1.5, 3))));
        let bad = Error::invalid("dt", -1.0, "> 0");
        assert_eq!(outcome(Err(SimFailure { error: bad.clone(), record: rec(0) }), false).unwrap_err(), bad);
        for run in [Ok(rec(2)), Err(SimFailure { error: bad, record: rec(2) })] {
            let (r, info) = outcome(run, true).unwrap();
            assert_eq!((r.t.len(), info.map(|i| (i.0, i.2, i.3))), (2, Some(("interrupted", 0.5, 2))));
        }
    }

    /// `simulate`'s one initial state: taut on the manifold or slack; an error names
    /// `initial_state` and the entry.
    #[test]
    fn initial_state_of_either_mode() {
        let mut x = crate::TautState::hover(nalgebra::Vector3::zeros(), 0.0).to_array();
        assert!(matches!(initial_state(&x, false), Ok(HybridState::Taut(_))));
        x[6] += 0.5;
        assert!(initial_state(&x, false).unwrap_err().to_string().starts_with("initial_state: q (state[6:9]) must be a unit vector"));
        assert!(matches!(initial_state(&x, true), Ok(HybridState::Slack(_))));
        x[0] = f64::NAN;
        for slack in [false, true] {
            assert!(initial_state(&x, slack).unwrap_err().to_string().starts_with("initial_state: state"), "{slack}");
        }
    }
}

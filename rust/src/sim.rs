//! The closed-loop simulator: RK4 with the controller's input held over each step
//! (zero-order hold), the whole loop in Rust, everything recorded into buffers allocated
//! once per run.

use crate::cancel::{Cancel, NEVER, POLL_EVERY};
use crate::control::Controller;
use crate::dynamics::hybrid::{advance_in_pieces_unchecked, advance_unchecked, Event, HybridOptions, HybridState};
use crate::dynamics::{step_taut_with_tension, Input};
use crate::error::{check_positive, fmt_real, Error, Result};
use crate::params::Params;
use crate::state::{TautState, STATE_DIM};
use nalgebra::Vector3;

/// The cable model of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cable {
    /// The rigid rod of the paper's taut model (eq. 7-11): the tension may go negative.
    Taut,
    /// The hybrid cable (equations.md §3): slack when the tension reaches zero, taut again
    /// with an impact when the cable is stretched to L.
    Hybrid(HybridOptions),
}

impl Cable {
    /// The cable models by their Python names (`cable="taut"` / `"hybrid"`), the hybrid one
    /// with the options `hybrid`.
    pub fn choices(hybrid: HybridOptions) -> [(&'static str, Cable); 2] {
        [("taut", Cable::Taut), ("hybrid", Cable::Hybrid(hybrid))]
    }
}

/// The paper's final error averages the load error over the last 5 s.
pub const FINAL_WINDOW: f64 = 5.0;

/// Slack (s) on the start of the final-error window, `t ≥ t_last − window − FINAL_WINDOW_TOL`,
/// so that a sample lying exactly on the boundary counts despite rounding of the times.
pub const FINAL_WINDOW_TOL: f64 = 1e-9;

/// Options of a closed-loop run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions<'a> {
    /// Simulated time, s (> 0).
    pub duration: f64,
    /// Step and hold length, s (> 0). A last, shorter step ends exactly at `duration`.
    pub dt: f64,
    /// Record every n-th step (≥ 1); the first and the last sample are always recorded.
    pub record_every: usize,
    /// A run whose |x_L| exceeds this (m) has diverged.
    pub envelope: f64,
    /// The cable model.
    pub cable: Cable,
    /// Actuator limits `(min, max)` on the thrust (N): the controller's thrust is clamped
    /// to them, and every clamped step is counted in [`SimRecord::saturated_steps`].
    pub thrust_limits: Option<(f64, f64)>,
    /// Record the controller's internals at each recorded sample into
    /// [`SimRecord::diagnostics`] (see [`crate::diagnostics`]); off: nothing is recorded.
    pub diagnostics: bool,
    /// The vehicle stage between the controller and the plant (rotors; none by default,
    /// which is the paper's loop bit for bit). It acts after `thrust_limits`.
    pub vehicle: crate::vehicle::Vehicle,
    /// A disturbance computed by the caller at each sample from `(t, state)`, added to
    /// `vehicle.disturbance` (None by default; see [`crate::vehicle::DisturbanceFn`]).
    pub disturbance_fn: Option<crate::vehicle::DisturbanceCallback<'a>>,
}

impl Default for SimOptions<'_> {
    /// The paper's runs: 40 s at 1 ms, every step recorded, envelope 1e4 m.
    fn default() -> Self {
        SimOptions {
            duration: 40.0,
            dt: 1e-3,
            record_every: 1,
            envelope: 1e4,
            cable: Cable::Taut,
            thrust_limits: None,
            diagnostics: false,
            vehicle: Default::default(),
            disturbance_fn: None,
        }
    }
}

impl SimOptions<'_> {
    /// A recorded sample's memory relative to [`BYTES_PER_SAMPLE`]: 1 without rotors, more
    /// with the rotor thrusts (8 bytes per rotor), so that the 4 GiB cap counts them.
    pub fn sample_weight(&self) -> f64 {
        let k = self.vehicle.rotors.map_or(0, |r| r.count());
        (BYTES_PER_SAMPLE + 8 * k) as f64 / BYTES_PER_SAMPLE as f64
    }

    /// Checks the options and returns the number of steps.
    pub fn steps(&self) -> Result<usize> {
        check_positive("duration", self.duration)?;
        check_positive("dt", self.dt)?;
        check_positive("envelope", self.envelope)?;
        if let Cable::Hybrid(h) = &self.cable {
            h.validate()?;
        }
        if self.record_every == 0 {
            return Err(Error::invalid("record_every", 0, "an integer >= 1"));
        }
        if let Some(s) = &self.vehicle.sensing {
            s.steps(self.dt)?;
        }
        if let Some((lo, hi)) = self.thrust_limits {
            if lo.is_nan() || hi.is_nan() || lo > hi || lo == f64::INFINITY || hi == f64::NEG_INFINITY {
                return Err(Error::invalid("thrust_limits", format!("({lo}, {hi})"), "(min, max) with min <= max, N"));
            }
        }
        let n = (self.duration / self.dt - 1e-9).ceil().max(1.0);
        if n > 1e9 {
            return Err(Error::invalid("duration/dt", n, "at most 1e9 steps"));
        }
        let samples = (n / self.record_every as f64).floor() + 2.0;
        check_samples("duration/(dt*record_every)", samples * self.sample_weight())?;
        if self.diagnostics {
            crate::diagnostics::check_samples(samples)?;
        }
        Ok(n as usize)
    }
}

/// Most samples one run (or one `simulate_many` call, all runs together) may record: the
/// record then takes at most [`crate::alloc::MAX_BUFFER_BYTES`] (4 GiB, ~1.6e7 samples). A
/// request beyond it is refused up front (`Error::TooBig`) instead of exhausting memory.
pub const MAX_SAMPLES: usize = crate::alloc::MAX_BUFFER_BYTES / BYTES_PER_SAMPLE;

/// Memory of one recorded sample: 24 + 1 + 3 + 1 + 3 + 1 f64s and the mode byte.
pub const BYTES_PER_SAMPLE: usize = 33 * 8 + 1;

/// Thrust changes smaller than this fraction of the plant's hover thrust `(m_Q + m_L) g`
/// do not count towards [`ThrustStats::alternations`]: 5 % of 5.76 N = 0.29 N for the
/// paper's vehicle, far above the per-step change of a smooth thrust at dt ≤ 10 ms, below the
/// 1-10 N flips of the paper variant's chatter (and above the ~0.1 N ripple that
/// `w2 = "estimate"` shows for 40 ms near t = 2.5 s in the paper's run).
pub const ALTERNATION_THRESHOLD: f64 = 0.05;

/// What the controller commanded over a run, seen at every control sample (not only the
/// recorded ones), before any thrust limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustStats {
    /// Control samples seen.
    pub samples: usize,
    /// Smallest and largest commanded thrust, N.
    pub min: f64,
    /// Largest commanded thrust, N.
    pub max: f64,
    /// Samples whose commanded thrust was negative (no rotor pulls).
    pub negative: usize,
    /// Time (s) of the first negative command.
    pub first_negative: Option<f64>,
    /// Alternations: samples k where the thrust changes `f_k − f_{k−1}` and
    /// `f_{k−1} − f_{k−2}` have opposite signs and both exceed [`ALTERNATION_THRESHOLD`]
    /// times the hover thrust (the signature of a discrete loop gain beyond −1).
    pub alternations: usize,
    /// Time (s) of the first alternation.
    pub first_alternation: Option<f64>,
    threshold: f64,
    prev: Option<f64>,
    prev_change: f64,
}

impl ThrustStats {
    /// An empty tally for the plant `p`.
    pub fn new(p: &Params) -> Self {
        ThrustStats {
            samples: 0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            negative: 0,
            first_negative: None,
            alternations: 0,
            first_alternation: None,
            threshold: ALTERNATION_THRESHOLD * (p.quad_mass + p.load_mass) * p.gravity,
            prev: None,
            prev_change: 0.0,
        }
    }

    /// Counts the thrust `f` (N) commanded at time `t` (s).
    #[inline]
    pub fn observe(&mut self, t: f64, f: f64) {
        self.samples += 1;
        self.min = self.min.min(f);
        self.max = self.max.max(f);
        if f < 0.0 {
            self.negative += 1;
            self.first_negative.get_or_insert(t);
        }
        if let Some(prev) = self.prev {
            let change = f - prev;
            if change.abs() > self.threshold && self.prev_change.abs() > self.threshold && change.signum() != self.prev_change.signum() {
                self.alternations += 1;
                self.first_alternation.get_or_insert(t);
            }
            self.prev_change = change;
        }
        self.prev = Some(f);
    }
}

/// The smallest tension of the taut cable over every control sample of a run (not only the
/// recorded ones): a negative value means a real cable would have gone slack there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TensionStats {
    /// Taut samples seen.
    pub samples: usize,
    /// The smallest tension, N (+inf before any taut sample).
    pub min: f64,
    /// Time (s) of the smallest tension.
    pub min_time: Option<f64>,
}

impl Default for TensionStats {
    fn default() -> Self {
        TensionStats { samples: 0, min: f64::INFINITY, min_time: None }
    }
}

impl TensionStats {
    /// Counts the tension `tension` (N) of a taut sample at time `t` (s).
    #[inline]
    pub fn observe(&mut self, t: f64, tension: f64) {
        self.samples += 1;
        if tension < self.min {
            self.min = tension;
            self.min_time = Some(t);
        }
    }
}

impl Default for ThrustStats {
    fn default() -> Self {
        ThrustStats::new(&Params::paper())
    }
}

/// Refuses a record of more than [`MAX_SAMPLES`] samples; the error names `field`.
fn check_samples(field: &str, samples: f64) -> Result<()> {
    if samples > MAX_SAMPLES as f64 {
        return Err(Error::TooBig {
            field: field.to_string(),
            bytes: (samples * BYTES_PER_SAMPLE as f64) as u128,
            detail: format!("{samples:e} recorded samples, over the limit of {MAX_SAMPLES} samples (4 GiB); raise record_every"),
        });
    }
    Ok(())
}

/// What a run recorded, one row per recorded sample (flat row-major buffers).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimRecord {
    /// Sample times, s.
    pub t: Vec<f64>,
    /// States, `(n, 24)`, each row in the layout of its mode (taut or slack).
    pub states: Vec<f64>,
    /// Cable mode of each sample: 0 taut, 1 slack.
    pub mode: Vec<u8>,
    /// Every cable event of the run, in order.
    pub events: Vec<Event>,
    /// Steps whose commanded thrust was clamped to [`SimOptions::thrust_limits`].
    pub saturated_steps: usize,
    /// Time (s) of the first clamped step.
    pub first_saturation: Option<f64>,
    /// The commanded thrust over every control sample.
    pub thrust_stats: ThrustStats,
    /// The taut cable's tension over every control sample.
    pub tension_stats: TensionStats,
    /// Thrust held from each sample, N.
    pub thrust: Vec<f64>,
    /// Moment held from each sample, `(n, 3)`, N m, body.
    pub moment: Vec<f64>,
    /// Cable tension at each sample under the held input, N.
    pub tension: Vec<f64>,
    /// Desired load position `(n, 3)`, m, world (NaN when the controller has none).
    pub desired: Vec<f64>,
    /// With rotors: the actual rotor thrusts at each sample `(n, rotor_count)`, N (empty
    /// without rotors).
    pub rotor_thrust: Vec<f64>,
    /// Rotors of the run (0 without rotors).
    pub rotor_count: usize,
    /// With rotors: what they did at every control sample.
    pub rotor_stats: Option<crate::vehicle::RotorStats>,
    /// `‖x_L − x_L^d‖`, m (NaN when the controller has no reference).
    pub load_error: Vec<f64>,
    /// The controller's internals at each recorded sample, when
    /// [`SimOptions::diagnostics`] is on.
    pub diagnostics: Option<crate::diagnostics::Diagnostics>,
}

impl SimRecord {
    /// Empties the record (equal to `SimRecord::default()` afterwards) but keeps its
    /// buffers' capacity; returns the diagnostics' buffers for reuse.
    fn clear(&mut self) -> Option<crate::diagnostics::Diagnostics> {
        for v in [&mut self.t, &mut self.states, &mut self.thrust, &mut self.moment, &mut self.tension, &mut self.desired] {
            v.clear();
        }
        self.load_error.clear();
        self.rotor_thrust.clear();
        self.mode.clear();
        self.events.clear();
        (self.saturated_steps, self.first_saturation, self.rotor_count, self.rotor_stats) = (0, None, 0, None);
        (self.thrust_stats, self.tension_stats) = (ThrustStats::default(), TensionStats::default());
        self.diagnostics.take()
    }

    /// Room for `n` samples (reserved fallibly where the buffers are smaller: the record
    /// then never grows), with `rotors` rotor thrusts each.
    fn reserve(&mut self, n: usize, rotors: usize) -> Result<()> {
        let f = "duration/(dt*record_every)";
        for (v, w) in [(&mut self.t, 1), (&mut self.states, STATE_DIM), (&mut self.thrust, 1), (&mut self.moment, 3)] {
            crate::alloc::reserve_empty(f, v, w * n)?;
        }
        for (v, w) in [(&mut self.tension, 1), (&mut self.desired, 3), (&mut self.load_error, 1), (&mut self.rotor_thrust, rotors)] {
            crate::alloc::reserve_empty(f, v, w * n)?;
        }
        crate::alloc::reserve_empty(f, &mut self.mode, n)?;
        self.rotor_count = rotors;
        Ok(())
    }

    /// Number of recorded samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    fn push(&mut self, t: f64, s: &HybridState, f: f64, m: &Vector3<f64>, tension: f64, desired: Option<Vector3<f64>>) {
        self.t.push(t);
        self.states.extend_from_slice(&s.to_array());
        self.mode.push(s.mode().index());
        self.thrust.push(f);
        self.moment.extend_from_slice(m.as_slice());
        self.tension.push(tension);
        match desired {
            Some(d) => {
                self.desired.extend_from_slice(d.as_slice());
                self.load_error.push((s.load_position() - d).norm());
            }
            None => {
                self.desired.extend_from_slice(&[f64::NAN; 3]);
                self.load_error.push(f64::NAN);
            }
        }
    }

    /// Mean and standard deviation of `load_error` over the samples with `t ≥ t_end − window`.
    pub fn final_error(&self, window: f64) -> (f64, f64) {
        final_error(&self.t, &self.load_error, window)
    }
}

/// Mean and (population) standard deviation of `err` over the samples with
/// `t ≥ t_last − window` (the paper's "final error" with window = 5 s), summed in sample
/// order. The sample times are nondecreasing (a record's are), so those samples are the
/// run's last ones: they are found from the end, reading the window's samples only (a
/// filter over the whole run cost about a million instructions per 40 s run at 1 ms).
pub fn final_error(t: &[f64], err: &[f64], window: f64) -> (f64, f64) {
    let Some(&t_end) = t.last() else { return (f64::NAN, f64::NAN) };
    let tail = &err[window_start(t, t_end - window - FINAL_WINDOW_TOL).min(err.len())..t.len().min(err.len())];
    let n = tail.len() as f64;
    let mean = tail.iter().sum::<f64>() / n;
    let var = tail.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// The first index of the nondecreasing `t`'s last samples with `t ≥ from` (`t.len()` when
/// there are none): what a filter over all of `t` would keep, found from the end.
fn window_start(t: &[f64], from: f64) -> usize {
    debug_assert!(t.windows(2).all(|w| w[0] <= w[1]), "sample times are nondecreasing");
    t.len() - t.iter().rev().take_while(|&&ti| ti >= from).count()
}

/// A run that stopped early, with everything recorded until then.
#[derive(Debug, Clone)]
pub struct SimFailure {
    /// Why it stopped ([`Error::Diverged`] or an error of the controller).
    pub error: Error,
    /// The samples recorded before the failure.
    pub record: SimRecord,
}

/// Runs the closed loop from the taut state `x0`; see [`simulate_from`].
pub fn simulate(p: &Params, ctrl: &mut dyn Controller, x0: &TautState, opts: &SimOptions) -> std::result::Result<SimRecord, SimFailure> {
    simulate_from(p, ctrl, &HybridState::Taut(*x0), opts)
}

/// Runs the closed loop from `x0` (taut, or slack for a hybrid run); see
/// [`simulate_cancellable`] (this one cannot be cancelled).
pub fn simulate_from(
    p: &Params,
    ctrl: &mut dyn Controller,
    x0: &HybridState,
    opts: &SimOptions,
) -> std::result::Result<SimRecord, SimFailure> {
    simulate_cancellable(p, ctrl, x0, opts, &NEVER)
}

/// Runs the closed loop from `x0` (taut, or slack for a hybrid run).
///
/// The controller starts from its initial memory ([`Controller::reset`] is called first),
/// so the run depends only on the arguments. Afterwards its memory is that of the last
/// applied input (the final sample, at `duration`, is evaluated without advancing it, so a
/// loop continued from the final state goes on as one longer run) and its errors those of
/// the final sample. At each step k the controller is evaluated at `(t_k, x_k)` (a slack state is shown to it
/// through [`HybridState::taut_view`]: the cable direction and the perpendicular relative
/// velocity), its input is held over `[t_k, t_k + dt)`, and the plant `p` advances by one
/// RK4 step with projection (taut) or by [`crate::dynamics::hybrid::advance`] (hybrid: located events, impacts).
/// A run whose state becomes non-finite or leaves `|x_L| ≤ envelope` stops with
/// [`Error::Diverged`] and keeps what it recorded; one whose `cancel` flag is raised stops
/// within [`POLL_EVERY`] steps (one step with the hybrid cable) with
/// [`Error::Interrupted`], also keeping its record.
pub fn simulate_cancellable(
    p: &Params,
    ctrl: &mut dyn Controller,
    x0: &HybridState,
    opts: &SimOptions,
    cancel: &Cancel,
) -> std::result::Result<SimRecord, SimFailure> {
    let mut record = SimRecord::default();
    match run_into(p, ctrl, x0, opts, cancel, &mut record) {
        Ok(()) => Ok(record),
        Err(error) => Err(SimFailure { error, record }),
    }
}

/// [`simulate_cancellable`] recording into `rec`, whose buffers are reused when they are
/// big enough (a worker of [`crate::many`] runs many systems through one record, so its
/// pages are touched once, not per system). On an error `rec` holds what was recorded.
/// Generic over the controller so that a concrete one ([`crate::many`]'s) is inlined into
/// the loop, without a dynamic call per step; a `&mut dyn Controller` works as well.
pub fn run_into<C: Controller + ?Sized>(
    p: &Params,
    ctrl: &mut C,
    x0: &HybridState,
    opts: &SimOptions,
    cancel: &Cancel,
    rec: &mut SimRecord,
) -> Result<()> {
    let spare = rec.clear();
    let n = opts.steps()?;
    let check = match (x0, &opts.cable) {
        (HybridState::Taut(s), _) => s.check_manifold(crate::state::MANIFOLD_TOL),
        (HybridState::Slack(s), Cable::Hybrid(_)) => crate::dynamics::slack::check_slack(s, crate::state::MANIFOLD_TOL, "state")
            .and_then(|_| crate::dynamics::slack::check_cable_reach(p, s, "state")),
        (HybridState::Slack(_), Cable::Taut) => Err(Error::invalid("initial_mode", "'slack'", "'taut' unless the cable model is hybrid")),
    };
    check?;
    check_envelope(x0, opts.envelope, || "initial_state".to_string())?;
    let rotors = opts.vehicle.rotors.as_ref();
    let mut rotor_state = crate::vehicle::RotorState::new();
    let aero = opts.vehicle.drag.as_ref();
    let disturbance = opts.vehicle.disturbance.as_ref();
    let external = opts.vehicle.has_external() || opts.disturbance_fn.is_some();
    let mut wind = opts.vehicle.wind.as_ref().map(crate::vehicle::WindState::new);
    let mut sensors = opts.vehicle.sensing.as_ref().map(|s| crate::vehicle::SensorState::new(s, opts.dt)).transpose()?;
    rec.reserve(n / opts.record_every + 2, rotors.map_or(0, |r| r.count()))?;
    rec.thrust_stats = ThrustStats::new(p);
    if opts.diagnostics {
        rec.diagnostics = Some(spare.unwrap_or_default());
        rec.diagnostics.as_mut().map_or(Ok(()), |d| d.reserve(n / opts.record_every + 2))?;
    }
    ctrl.reset();
    // The feed-forward table fills while the loop runs (a helper ahead of it, when there is
    // a spare thread); the guard stops the helper however the run ends.
    let _ahead = if cancel.is_cancelled() { Default::default() } else { ctrl.prepare_ahead(0.0, opts.dt, n, cancel) };
    let mut x = *x0;
    // The next step recorded (every `record_every`-th; a counter, not a division per step).
    let mut next_record = 0;
    // A hybrid step may be taken in many pieces (a long or fast flight): such a run polls
    // the flag at every step, so Ctrl-C does not wait for thousands of them.
    // (A flag, not a variable modulus: `k % POLL_EVERY` stays a mask in the taut loop.)
    let every_step = matches!(opts.cable, Cable::Hybrid(_));
    for k in 0..=n {
        let t = if k == n { opts.duration } else { k as f64 * opts.dt };
        if every_step || k % POLL_EVERY == 0 {
            cancel.check(t, k)?;
        }
        // The last sample's input is recorded but never applied: evaluating it leaves the
        // memory at the last applied sample, so a loop continued from the final state goes
        // on exactly as one longer run.
        // A taut state is shown to the controller as it is (borrowed, not copied).
        let shown;
        let taut_view = match (&x, sensors.as_mut()) {
            (HybridState::Taut(s), None) => s,
            (_, sensors) => {
                let view = x.taut_view(p);
                // The vehicle stage's sensors: noisy, sampled, delayed.
                shown = sensors.map_or(view, |s| s.observe(k, &view));
                &shown
            }
        };
        // Everything the law computed only where the diagnostics record it; elsewhere just
        // the input (the same bits and memory update, without building a `LawOutput`).
        let recorded = k == next_record || k == n;
        if k == next_record {
            next_record += opts.record_every;
        }
        let law = match (rec.diagnostics.is_some() && recorded, k == n) {
            (true, true) => Some(ctrl.evaluate_output(t, taut_view, Some(opts.dt)).map_err(|e| stopped(e, t, k))?),
            (true, false) => Some(ctrl.compute_output(t, taut_view, Some(opts.dt)).map_err(|e| stopped(e, t, k))?),
            (false, _) => None,
        };
        let (mut f, m) = match &law {
            Some(law) => (law.thrust, law.moment),
            None if k == n => ctrl.evaluate(t, taut_view, Some(opts.dt)).map_err(|e| stopped(e, t, k))?,
            None => ctrl.compute(t, taut_view, Some(opts.dt)).map_err(|e| stopped(e, t, k))?,
        };
        rec.thrust_stats.observe(t, f);
        if let Some((lo, hi)) = opts.thrust_limits {
            if f < lo || f > hi {
                f = f.clamp(lo, hi);
                rec.saturated_steps += 1;
                rec.first_saturation.get_or_insert(t);
            }
        }
        let h = if k + 1 == n { last_step(opts) } else { opts.dt };
        // The vehicle stage: the body receives the rotors' wrench over the step (the
        // commanded one itself when nothing saturates and there is no lag).
        let m = match rotors {
            None => m,
            Some(r) => {
                let stats = rec.rotor_stats.get_or_insert_with(crate::vehicle::RotorStats::new);
                let (f_body, m_body) = rotor_state.control(r, stats, t, f, &m, if k == n { 0.0 } else { h });
                if recorded {
                    rec.rotor_thrust.extend_from_slice(&rotor_state.at_sample[..r.count()]);
                }
                f = f_body;
                m_body
            }
        };
        // External forces held over the step: the disturbance at the sample, and with the
        // hybrid cable the drag at the sample too.
        let mut held = disturbance.map_or_else(Default::default, |d| d.at(t));
        if let Some(cb) = &opts.disturbance_fn {
            held = match cb.add_to(held, t, &x) {
                Ok(e) => e,
                // An `Invalid` already names the callback, the part and the time (said once).
                Err(e @ Error::Invalid { .. }) => return Err(Error::Diverged { time: t, step: k, reason: e.to_string() }),
                Err(e) => return Err(Error::Diverged { time: t, step: k, reason: format!("the disturbance callback failed: {e}") }),
            };
        }
        let input = match (aero, &opts.cable) {
            (Some(d), Cable::Hybrid(_)) => {
                let w = wind.as_ref().map_or_else(Vector3::zeros, |w| w.velocity());
                let e = crate::vehicle::aero::hybrid_drag(p, d, &x, &w);
                let external = crate::vehicle::External {
                    force_quad: e.force_quad + held.force_quad,
                    moment: held.moment,
                    force_load: e.force_load + held.force_load,
                };
                Input { external, ..Input::new(f, m) }
            }
            _ => Input { external: held, ..Input::new(f, m) },
        };
        if let Cable::Hybrid(o) = &opts.cable {
            // The guards at the control sample itself: a new held input that makes the
            // tension negative slackens the cable at that instant.
            let events = &mut rec.events;
            x = advance_unchecked(p, &x, &input, t, 0.0, o, &mut |e| events.push(e)).map_err(|e| Error::Diverged {
                time: t,
                step: k,
                reason: e.to_string(),
            })?;
        }
        // The rigid cable's tension at this sample under the held input (0 while slack): the
        // taut step's first RK4 stage gives it.
        let (stepped, tension) = match (&opts.cable, &x, external) {
            (Cable::Taut, HybridState::Taut(s), false) if k < n => {
                let (y, tension) = step_taut_with_tension(p, s, f, &m, h);
                (Some(HybridState::Taut(y)), tension)
            }
            // The vehicle stage's aerodynamics: drag at every stage in the held wind.
            (Cable::Taut, HybridState::Taut(s), true) => {
                let w = wind.as_ref().map_or_else(Vector3::zeros, |w| w.velocity());
                let (y, tension) = crate::vehicle::aero::step_taut_external(p, s, f, &m, aero, &w, &held, if k < n { h } else { 0.0 });
                (if k < n { Some(HybridState::Taut(y)) } else { None }, tension)
            }
            (_, HybridState::Taut(s), true) => (None, crate::vehicle::aero::taut_derivative_external(p, s, f, &m, &input.external).1),
            _ => (None, x.tension(p, f, &m)),
        };
        if let Some(w) = wind.as_mut() {
            w.advance(h);
        }
        if x.mode() == crate::dynamics::hybrid::Mode::Taut {
            rec.tension_stats.observe(t, tension);
        }
        if recorded {
            rec.push(t, &x, f, &m, tension, ctrl.desired_load_position(t));
            if let (Some(d), Some(law)) = (rec.diagnostics.as_mut(), &law) {
                d.push(law);
            }
        }
        if k == n {
            break;
        }
        let next = match (&opts.cable, &x, stepped) {
            (Cable::Taut, HybridState::Taut(_), Some(y)) => y,
            (Cable::Hybrid(o), _, _) => advance_in_pieces_unchecked(p, &x, &input, t, h, o, &mut rec.events)
                .map_err(|e| Error::Diverged { time: t + h, step: k + 1, reason: e.to_string() })?,
            (Cable::Taut, _, _) => return Err(Error::invalid("initial_mode", "'slack'", "'taut' unless the cable model is hybrid")),
        };
        let x_l = next.load_position();
        let finite = crate::math::all_finite(&next.to_array());
        if !finite || x_l.norm() > opts.envelope {
            let reason = if finite {
                format!("|x_L| = {} m left the envelope {} m", fmt_real(x_l.norm()), fmt_real(opts.envelope))
            } else {
                "the state became non-finite".to_string()
            };
            return Err(Error::Diverged { time: t + h, step: k + 1, reason });
        }
        x = next;
    }
    Ok(())
}

/// An error of the controller at sample `k` (time `t`). After the first sample the run has
/// computed something, so it stops as a failed run ([`Error::Diverged`]: it says when, and
/// the caller keeps the record); at the first sample nothing has run, and the controller's
/// own error (a bad reference or configuration) is returned as it is.
fn stopped(e: Error, t: f64, k: usize) -> Error {
    match e {
        Error::Invalid { .. } if k > 0 => Error::Diverged { time: t, step: k, reason: format!("the controller failed: {e}") },
        other => other,
    }
}

/// Refuses a start `x0` (the argument `name`) whose load is outside the run's envelope
/// `|x_L| <= envelope`: stepping it would report a divergence at step 1 that the run did not
/// cause.
pub(crate) fn check_envelope(x0: &HybridState, envelope: f64, name: impl FnOnce() -> String) -> Result<()> {
    let r = x0.load_position().norm();
    if r > envelope {
        return Err(Error::invalid(
            format!("{}: x_L (state[0:3])", name()),
            format!("|x_L| = {} m", fmt_real(r)),
            format!("inside the envelope |x_L| <= {} m (a run stops when the load leaves it)", fmt_real(envelope)),
        ));
    }
    Ok(())
}

/// Checks the lengths (each 1 or `N`) and the options of a `simulate_many` call, its starts
/// against the envelope (the row named) and the memory of all its records together;
/// returns `(N, steps per run)`.
pub(crate) fn check_many(plants: usize, ctrls: usize, starts: &[HybridState], opts: &SimOptions) -> Result<(usize, usize)> {
    let x0 = starts.len();
    let n = plants.max(ctrls).max(x0);
    for (name, len) in [("params", plants), ("controllers", ctrls), ("initial_states", x0)] {
        if len == 0 {
            return Err(Error::invalid(name, "0 entries (an empty list or array)", "one or N entries"));
        }
        if len != 1 && len != n {
            return Err(Error::invalid(name, format!("{len} entries"), format!("one or {n} (one per system)")));
        }
    }
    for (i, x) in starts.iter().enumerate() {
        check_envelope(x, opts.envelope, || if x0 == 1 { "initial_states".to_string() } else { format!("initial_states[{i}]") })?;
    }
    let steps = opts.steps()?;
    let samples = (steps / opts.record_every + 2) as f64 * n as f64;
    check_samples("runs*duration/(dt*record_every)", samples * opts.sample_weight())?;
    if opts.diagnostics {
        crate::diagnostics::check_samples(samples)?;
    }
    Ok((n, steps))
}

/// The length of a run's last step, `duration − (n − 1) dt`: shorter than `dt` when
/// `duration` is not a whole number of steps, and exactly `dt` when it is up to rounding
/// (so that a loop of `n` steps of `dt` reproduces the run bit for bit).
fn last_step(opts: &SimOptions) -> f64 {
    let n = (opts.duration / opts.dt - 1e-9).ceil().max(1.0);
    let h = opts.duration - (n - 1.0) * opts.dt;
    if (h - opts.dt).abs() <= 1e-9 * opts.dt {
        opts.dt
    } else {
        h
    }
}

/// Runs `N` closed loops in parallel, each exactly as [`simulate_from`] would (so the
/// results are bit-identical to single runs whatever the thread count).
///
/// `plants`, `ctrls` and `x0` each have `N` entries or 1 (shared by every system). The
/// controllers passed in are not changed: every system runs its own copy, which starts
/// from the initial memory. A shared controller has its feed-forward tabulated once, and
/// the copies share that table. A raised `cancel` stops every run within
/// [`POLL_EVERY`] steps (each keeps its record, with [`Error::Interrupted`]).
pub fn simulate_many<C: Controller + Clone + Send + Sync>(
    plants: &[Params],
    ctrls: &[C],
    x0: &[HybridState],
    opts: &SimOptions,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<Vec<std::result::Result<SimRecord, SimFailure>>> {
    use rayon::prelude::*;
    let (n, steps) = check_many(plants.len(), ctrls.len(), x0, opts)?;
    crate::parallel::with_threads(threads, || {
        let mut runs: Vec<C> = if ctrls.len() == 1 {
            let mut proto = ctrls[0].clone();
            proto.prepare(0.0, opts.dt, steps, cancel);
            vec![proto; n]
        } else {
            ctrls.to_vec()
        };
        runs.par_iter_mut()
            .enumerate()
            .map(|(i, c)| {
                let p = &plants[if plants.len() == 1 { 0 } else { i }];
                let x = &x0[if x0.len() == 1 { 0 } else { i }];
                let o = SimOptions { vehicle: opts.vehicle.for_system(i), ..*opts };
                simulate_cancellable(p, c, x, &o, cancel)
            })
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The formula as a filter over every sample (what `final_error` computed before it
    /// read the window from the end): the same bits on the sample times a run records.
    fn filtered(t: &[f64], err: &[f64], window: f64) -> (f64, f64) {
        let Some(&t_end) = t.last() else { return (f64::NAN, f64::NAN) };
        let tail: Vec<f64> = t.iter().zip(err).filter(|(ti, _)| **ti >= t_end - window - FINAL_WINDOW_TOL).map(|(_, e)| *e).collect();
        let n = tail.len() as f64;
        let mean = tail.iter().sum::<f64>() / n;
        let var = tail.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / n;
        (mean, var.sqrt())
    }

    /// The bit patterns, every NaN as one: an empty window's 0/0 is a NaN whose sign bit
    /// depends on whether the compiler folded the division (+NaN) or the CPU did it (x86's
    /// default NaN has the sign bit set), which differs between two builds of the same sum.
    fn bits((a, b): (f64, f64)) -> (u64, u64) {
        let one = |x: f64| if x.is_nan() { f64::NAN.to_bits() } else { x.to_bits() };
        (one(a), one(b))
    }

    /// Grids `t_k = k dt` ending at `duration` (dt dividing it or not, every `every`-th sample,
    /// repeated times, runs shorter than the window, one sample, none), errors with a
    /// rounding-sensitive mix of magnitudes: the window read from the end gives the filter's
    /// bits, also where a sample lies on the window's start (to the slack) or just before it.
    #[test]
    fn final_error_reads_the_window_from_the_end() {
        let mut cases: Vec<Vec<f64>> =
            vec![vec![], vec![3.0], vec![0.0, 0.0, 1.0, 1.0], vec![0.0, 5.0 - 1e-9, 10.0], vec![0.0, 5.0 - 2e-9, 10.0]];
        for (duration, dt, every) in [(40.0, 1e-3, 1), (40.0, 1e-3, 7), (3.0, 1e-2, 1), (5.0, 1e-3, 1), (12.345, 0.01, 3), (7.0, 0.3, 1)] {
            let n = SimOptions { duration, dt, ..SimOptions::default() }.steps().unwrap();
            cases.push((0..=n).step_by(every).map(|k| if k == n { duration } else { k as f64 * dt }).collect());
        }
        for t in &cases {
            let err: Vec<f64> = (0..t.len()).map(|i| 1e-3 * (1.0 + (i as f64 * 0.37).sin()) + 1e-12 * i as f64).collect();
            for window in [FINAL_WINDOW, 0.0, 1.0, 100.0] {
                assert_eq!(
                    bits(final_error(t, &err, window)),
                    bits(filtered(t, &err, window)),
                    "t of {} samples, window {window}",
                    t.len()
                );
            }
            let short = &err[..err.len() / 2];
            assert_eq!(bits(final_error(t, short, FINAL_WINDOW)), bits(filtered(t, short, FINAL_WINDOW)), "fewer errors than times");
        }
        assert_eq!(window_start(&[0.0, 1.0, 2.0], 5.0), 3, "no sample in the window");
        assert_eq!(window_start(&[0.0, 1.0, 2.0], -1.0), 0, "every sample");
        assert_eq!(window_start(&[0.0, 1.0, 1.0, 2.0], 1.0), 1, "repeated times on the start");
    }
}

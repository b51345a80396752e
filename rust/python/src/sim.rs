//! `offsetquad._core.simulate` and `simulate_many`: the closed loop in Rust, results as
//! NumPy arrays; controllers written in Python.

use crate::control::{read_taut_state, PyController};
use crate::convert::{bad_shape, choice, fixed, float, opt_float, opt_int, vec3, Any};
use crate::errors::{type_error, value_error, PyResult};
use crate::interrupt::detach_interruptible;
use crate::params::{Par, PyParams};
use crate::value::{dict_of, plain};
use nalgebra::Vector3;
use numpy::PyArray1;
use offsetquad::control::{AnyController, Controller, LawOutput, Memory, TrackingErrors};
use offsetquad::dynamics::hybrid::{Event, HybridOptions, HybridState};
use offsetquad::error::{Error, Result};
use offsetquad::sim::{simulate_cancellable, Cable, SimFailure, SimOptions, SimRecord, TensionStats, ThrustStats};
use offsetquad::stack::{Column, ColumnBuf, Stacked};
use offsetquad::state::{SlackState, STATE_DIM};
use pyo3::exceptions::{PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::Mutex;

/// A controller written in Python: an object with `compute(t, state)` or a callable
/// `f(t, state)`, returning `(thrust, moment)`. Its memory is its own: [`Controller::reset`]
/// calls the object's `reset()` if it has one. Its exception is kept and re-raised.
struct PyCallbackController {
    obj: Py<PyAny>,
    method: bool,
    error: Mutex<Option<PyErr>>,
}

impl PyCallbackController {
    /// Wraps `controller`: an object with `compute(t, state)` or a callable.
    fn new(controller: &Any<'_>) -> PyResult<Self> {
        let method = controller.hasattr("compute")?;
        if !method && !controller.is_callable() {
            let got = crate::convert::type_name(controller);
            return Err(type_error(format!("controller must have compute(t, state) -> (thrust, moment) or be callable, got {got}")));
        }
        Ok(PyCallbackController { obj: controller.clone().unbind(), method, error: Mutex::new(None) })
    }

    fn keep(&self, e: PyErr) {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
    }

    fn take_error(&self) -> Option<PyErr> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).take()
    }

    fn call(&self, t: f64, s: &offsetquad::TautState) -> PyResult<(f64, Vector3<f64>)> {
        Python::attach(|py| {
            let (o, st) = (self.obj.bind(py), PyArray1::from_slice(py, &s.to_array()));
            let out = if self.method { o.call_method1("compute", (t, st))? } else { o.call1((t, st))? };
            let (f, m): (Any<'_>, Any<'_>) =
                out.extract().map_err(|_| type_error("controller.compute(t, state) must return (thrust, moment)"))?;
            Ok((float(&f, "thrust returned by the controller")?, Vector3::from(vec3(&m, "moment returned by the controller")?)))
        })
    }
}

impl Controller for PyCallbackController {
    fn law(&self, t: f64, s: &offsetquad::TautState, _mem: &Memory) -> Result<LawOutput> {
        match self.call(t, s) {
            Ok((f, m)) if f.is_finite() && m.iter().all(|x| x.is_finite()) => {
                Ok(LawOutput { thrust: f, moment: m, w2c: None, errors: TrackingErrors::default(), internals: Default::default() })
            }
            Ok((f, m)) => Err(Error::invalid("controller output", format!("thrust = {f}, moment = {m:?}"), "finite")),
            Err(e) => {
                self.keep(e.0);
                Err(Error::invalid("controller", "an exception", "no exception (re-raised)"))
            }
        }
    }

    fn memory(&self) -> Memory {
        Memory::default()
    }

    fn set_memory(&mut self, _mem: Memory, _errors: TrackingErrors) {}

    fn reset(&mut self) {
        let r = Python::attach(|py| match self.obj.bind(py).getattr("reset") {
            Ok(f) if self.method && f.is_callable() => f.call0().map(|_| ()),
            _ => Ok(()),
        });
        if let Err(e) = r {
            self.keep(e);
        }
    }
}

/// How a run ended early, for the Python wrapper: `(kind, message, time, step)` with kind
/// "diverged" or "interrupted".
type Failure = (&'static str, String, f64, usize);

fn failure_of(error: &Error) -> Option<Failure> {
    match error {
        Error::Diverged { time, step, .. } => Some(("diverged", error.to_string(), *time, *step)),
        Error::Interrupted { time, step } => Some(("interrupted", error.to_string(), *time, *step)),
        Error::Invalid { .. } | Error::TooBig { .. } => None,
    }
}

/// The run options shared by `simulate` and `simulate_many`, converted (no thrust limits).
fn run_options(
    duration: &Any<'_>,
    dt: &Any<'_>,
    record_every: Option<&Any<'_>>,
    envelope: Option<&Any<'_>>,
    cable: &str,
    restitution: Option<&Any<'_>>,
) -> PyResult<SimOptions<'static>> {
    let (duration, dt) = (float(duration, "duration")?, float(dt, "dt")?);
    let record_every = opt_int(record_every, "record_every", 1, i64::MAX, 1)? as usize;
    let envelope = opt_float(envelope, "envelope", 1e4)?;
    // Checked whatever the cable model: a bad value is refused, not ignored by a rigid run.
    let hybrid = HybridOptions { restitution: opt_float(restitution, "restitution", 0.0)?, ..Default::default() };
    hybrid.validate()?;
    let cable = choice("cable", cable, &[("taut", Cable::Taut), ("hybrid", Cable::Hybrid(hybrid))])?;
    let opts = SimOptions { duration, dt, record_every, envelope, cable, ..Default::default() };
    opts.steps()?;
    Ok(opts)
}

/// `thrust_limits`: None or `(min, max)`, N (infinite bounds allowed).
fn limits_arg(obj: Option<&Any<'_>>) -> PyResult<Option<(f64, f64)>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(None) };
    let a = crate::convert::array(obj, "thrust_limits")?;
    match a.data().as_ref() {
        [lo, hi] if a.shape == [2] => Ok(Some((*lo, *hi))),
        _ => Err(bad_shape("thrust_limits must be None or (min, max) in N", &a.shape)),
    }
}

fn events_list<'py>(py: Python<'py>, events: &[Event]) -> PyResult<Bound<'py, PyList>> {
    Ok(PyList::new(py, events.iter().map(|e| (e.time, e.kind.name(), e.impulse)))?)
}

fn thrust_stats_dict<'py>(py: Python<'py>, st: &ThrustStats) -> PyResult<Bound<'py, PyDict>> {
    let items = [
        ("samples", plain(py, st.samples)?),
        ("min", plain(py, st.min)?),
        ("max", plain(py, st.max)?),
        ("negative", plain(py, st.negative)?),
        ("first_negative", plain(py, st.first_negative)?),
        ("alternations", plain(py, st.alternations)?),
        ("first_alternation", plain(py, st.first_alternation)?),
    ];
    dict_of(py, items)
}

fn tension_stats_dict<'py>(py: Python<'py>, st: &TensionStats) -> PyResult<Bound<'py, PyDict>> {
    dict_of(py, [("samples", plain(py, st.samples)?), ("min", plain(py, st.min)?), ("min_time", plain(py, st.min_time)?)])
}

/// A NumPy array of shape `shape` (a trailing width of 1 dropped) holding `col`.
fn column_array<'py>(py: Python<'py>, col: ColumnBuf, shape: &[usize]) -> PyResult<Any<'py>> {
    let shape = if shape.last() == Some(&1) { &shape[..shape.len() - 1] } else { shape };
    let a = match col {
        Column::F64(v) => PyArray1::from_vec(py, v).into_any(),
        Column::U8(v) => PyArray1::from_vec(py, v).into_any(),
    };
    match shape.len() {
        1 => Ok(a),
        _ => Ok(a.call_method1("reshape", (shape.to_vec(),))?),
    }
}

fn record_dict<'py>(py: Python<'py>, mut rec: SimRecord) -> PyResult<Bound<'py, PyDict>> {
    let n = rec.len();
    let (events, thrust) = (events_list(py, &rec.events)?.into_any(), thrust_stats_dict(py, &rec.thrust_stats)?.into_any());
    let (saturated, first, tension) =
        (plain(py, rec.saturated_steps)?, plain(py, rec.first_saturation)?, tension_stats_dict(py, &rec.tension_stats)?);
    let d = PyDict::new(py);
    d.set_item("diagnostics", super::diagnostics::dict(py, rec.diagnostics.take())?)?;
    super::vehicle::rotor_items(&d, std::mem::take(&mut rec.rotor_thrust), &[n], rec.rotor_count, rec.rotor_stats.as_ref())?;
    for (name, w, col) in rec.into_columns() {
        d.set_item(name, column_array(py, col, &[n, w])?)?;
    }
    let tallies =
        [("saturated_steps", saturated), ("first_saturation", first), ("thrust_stats", thrust), ("tension_stats", tension.into_any())];
    d.update(dict_of(py, [("events", events)].into_iter().chain(tallies))?.as_mapping())?;
    Ok(d)
}

#[doc = pydoc!(simulate)]
#[pyfunction]
#[pyo3(
    signature = (params, controller, duration, dt, initial_state, record_every=None, envelope=None, cable="taut", initial_mode="taut", restitution=None, thrust_limits=None, diagnostics=false, rotors=None, wind=None, drag=None, sensing=None, disturbance=None),
    text_signature = "(params, controller, duration, dt, initial_state, record_every=1, envelope=10000.0, cable='taut', initial_mode='taut', restitution=0.0, thrust_limits=None, diagnostics=False, rotors=None, wind=None, drag=None, sensing=None, disturbance=None)"
)]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    params: &Par<'py>,
    controller: &Any<'py>,
    duration: &Any<'py>,
    dt: &Any<'py>,
    initial_state: &Any<'py>,
    record_every: Option<&Any<'py>>,
    envelope: Option<&Any<'py>>,
    cable: &str,
    initial_mode: &str,
    restitution: Option<&Any<'py>>,
    thrust_limits: Option<&Any<'py>>,
    diagnostics: bool,
    rotors: Option<&Any<'py>>,
    wind: Option<&Any<'py>>,
    drag: Option<&Any<'py>>,
    sensing: Option<&Any<'py>>,
    disturbance: Option<&Any<'py>>,
) -> PyResult<(Bound<'py, PyDict>, Option<Failure>)> {
    let opts = run_options(duration, dt, record_every, envelope, cable, restitution)?;
    let (vehicle, dist_fn) = super::vehicle::vehicle_and_callback((rotors, wind, drag, sensing), disturbance)?;
    let disturbance_fn = dist_fn.as_ref().map(|f| offsetquad::vehicle::DisturbanceCallback(f));
    let opts = SimOptions { thrust_limits: limits_arg(thrust_limits)?, diagnostics, vehicle, disturbance_fn, ..opts };
    let (x0, plant) = (initial_arg(py, initial_state, initial_mode)?, params.get().inner);
    let (outcome, py_err) = if let Ok(native) = controller.cast::<PyController>() {
        let mut c = native.try_borrow_mut()?;
        drop(c.take_callback_error());
        let ctrl: &mut AnyController = &mut c.inner;
        let (outcome, signal) =
            detach_interruptible(py, opts.steps()? as f64, |cancel| simulate_cancellable(&plant, ctrl, &x0, &opts, cancel));
        (outcome, dist_fn.and_then(|f| f.take_error()).or(c.take_callback_error()).or(signal))
    } else {
        let mut cb = PyCallbackController::new(controller)?;
        let outcome = simulate_cancellable(&plant, &mut cb, &x0, &opts, &offsetquad::cancel::NEVER);
        (outcome, dist_fn.and_then(|f| f.take_error()).or(cb.take_error()))
    };
    finish(py, outcome, py_err)
}

/// The initial state in the layout of `initial_mode` ("taut" or "slack"), checked.
fn initial_arg(py: Python<'_>, initial_state: &Any<'_>, initial_mode: &str) -> PyResult<HybridState> {
    // Value errors get the argument's name; type and memory errors already carry it.
    let named = |e: crate::errors::Fail| match e.0.is_instance_of::<PyValueError>(py) {
        true => value_error(format!("initial_state: {}", e.0.value(py))),
        false => e,
    };
    match choice("initial_mode", initial_mode, &[("taut", false), ("slack", true)])? {
        false => Ok(HybridState::Taut(read_taut_state(initial_state).map_err(named)?)),
        true => Ok(HybridState::Slack(SlackState::from_slice(&fixed(initial_state, "initial_state", &[STATE_DIM])?)?)),
    }
}

/// `simulate`'s return value from the run's outcome and the exception a Python callback or
/// the signal poll raised: the record with `None` or a [`Failure`], or the exception.
fn finish<'py>(
    py: Python<'py>,
    outcome: std::result::Result<SimRecord, SimFailure>,
    py_err: Option<PyErr>,
) -> PyResult<(Bound<'py, PyDict>, Option<Failure>)> {
    match (outcome, py_err) {
        (Ok(rec), None) => Ok((record_dict(py, rec)?, None)),
        // Ctrl-C, seen by the signal poll or raised inside a Python callback: the partial record.
        (outcome, Some(e)) if e.is_instance_of::<PyKeyboardInterrupt>(py) => {
            let rec = outcome.unwrap_or_else(|fail| fail.record);
            let t_end = rec.t.last().copied().unwrap_or(0.0);
            let info = ("interrupted", format!("interrupted at t = {t_end} s"), t_end, rec.len());
            Ok((record_dict(py, rec)?, Some(info)))
        }
        (_, Some(e)) => Err(e.into()),
        (Err(fail), None) => match failure_of(&fail.error) {
            Some(info) => Ok((record_dict(py, fail.record)?, Some(info))),
            None => Err(fail.error.into()),
        },
    }
}

/// One item (a `Params` or a controller) or a sequence of them.
fn one_or_many<'py>(obj: &Any<'py>) -> PyResult<Vec<Any<'py>>> {
    if obj.cast::<PyParams>().is_ok() || obj.cast::<PyController>().is_ok() {
        return Ok(vec![obj.clone()]);
    }
    Ok(obj.try_iter()?.collect::<std::result::Result<_, PyErr>>()?)
}

#[doc = pydoc!(simulate_many)]
#[pyfunction]
#[pyo3(
    signature = (params, controllers, initial_states, duration, dt, record_every=None, envelope=None, threads=None, cable="taut", restitution=None, rotors=None, wind=None, drag=None, sensing=None, disturbance=None, diagnostics=false),
    text_signature = "(params, controllers, initial_states, duration, dt, record_every=1, envelope=10000.0, threads=None, cable='taut', restitution=0.0, rotors=None, wind=None, drag=None, sensing=None, disturbance=None, diagnostics=False)"
)]
#[allow(clippy::too_many_arguments)]
pub fn simulate_many<'py>(
    py: Python<'py>,
    params: &Any<'py>,
    controllers: &Any<'py>,
    initial_states: &Any<'py>,
    duration: &Any<'py>,
    dt: &Any<'py>,
    record_every: Option<&Any<'py>>,
    envelope: Option<&Any<'py>>,
    threads: Option<&Any<'py>>,
    cable: &str,
    restitution: Option<&Any<'py>>,
    rotors: Option<&Any<'py>>,
    wind: Option<&Any<'py>>,
    drag: Option<&Any<'py>>,
    sensing: Option<&Any<'py>>,
    disturbance: Option<&Any<'py>>,
    diagnostics: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = run_options(duration, dt, record_every, envelope, cable, restitution)?;
    let opts = SimOptions { vehicle: super::vehicle::vehicle_arg(rotors, wind, drag, sensing, disturbance)?, diagnostics, ..opts };
    let (threads, plants, x0) = (crate::convert::threads(threads)?, params_list(params)?, initial_states_arg(initial_states)?);
    let ctl_objs = one_or_many(controllers)?;
    let ctrls = native_controllers(&ctl_objs)?;
    let n = [plants.len(), x0.len(), ctrls.len()].into_iter().max().unwrap_or(1);
    let size = (opts.steps()? as f64) * n as f64;
    let (outcomes, signal) =
        detach_interruptible(py, size, |cancel| offsetquad::many::simulate_many_stacked(&plants, &ctrls, &x0, &opts, threads, cancel));
    for c in &ctl_objs {
        if let Some(e) = c.cast::<PyController>().ok().and_then(|c| c.try_borrow().ok().and_then(|c| c.take_callback_error())) {
            return Err(e.into());
        }
    }
    let d = stacked_dict(py, outcomes?)?;
    // Ctrl-C: the Python wrapper raises SimulationInterrupted with this partial result.
    d.set_item("interrupted", signal.is_some())?;
    Ok(d)
}

/// `params`: one `Params` or a sequence of them.
pub fn params_list(params: &Any<'_>) -> PyResult<Vec<offsetquad::Params>> {
    let one = |p: &Any<'_>| {
        p.cast::<PyParams>().map(|p| p.get().inner).map_err(|_| type_error("params must be an offsetquad.Params or a list of them"))
    };
    one_or_many(params)?.iter().map(one).collect()
}

/// `initial_states`: one taut `(24,)` state (shared) or `(N, 24)`, each checked.
fn initial_states_arg(initial_states: &Any<'_>) -> PyResult<Vec<HybridState>> {
    let a = crate::convert::array(initial_states, "initial_states")?;
    let row = |i: usize| {
        offsetquad::batch::read_state(&a.data(), i, true).map(HybridState::Taut).map_err(|e| value_error(format!("initial_states: {e}")))
    };
    match a.shape.as_slice() {
        [STATE_DIM] => Ok(vec![HybridState::Taut(read_taut_state(initial_states)?)]),
        [n, STATE_DIM] => (0..*n).map(row).collect(),
        s => Err(bad_shape("initial_states must have shape (24,) or (N, 24)", s)),
    }
}

/// Copies of the native controllers `objs` (their callback slots cleared).
fn native_controllers(objs: &[Any<'_>]) -> PyResult<Vec<AnyController>> {
    let why = "simulate_many runs every loop in Rust and needs native controllers (OffsetController, ZeroOffsetController, ...); use simulate for Python controllers";
    let copy = |c: &Any<'_>| -> PyResult<AnyController> {
        let c = c.cast::<PyController>().map_err(|_| type_error(why))?.try_borrow()?;
        drop(c.take_callback_error());
        Ok(c.inner.clone())
    };
    objs.iter().map(copy).collect()
}

/// The dict `simulate_many` returns (without `interrupted`).
fn stacked_dict<'py>(py: Python<'py>, mut s: Stacked) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let rotor_stats = s.rotor_stats.iter().map(|st| super::vehicle::rotor_stats(py, st.as_ref())).collect::<PyResult<Vec<_>>>()?;
    super::vehicle::rotor_items(&d, std::mem::take(&mut s.rotor_thrust), &[s.runs, s.samples], s.rotor_count, None)?;
    d.set_item("rotor_stats", rotor_stats)?;
    let diag =
        (!s.diagnostics.is_empty()).then(|| super::diagnostics::columns(py, std::mem::take(&mut s.diagnostics), &[s.runs, s.samples]));
    d.set_item("diagnostics", diag.transpose()?)?;
    d.set_item("t", PyArray1::from_vec(py, s.t))?;
    for (name, w, col) in s.columns {
        d.set_item(name, column_array(py, col, &[s.runs, s.samples, w])?)?;
    }
    let events = s.events.iter().map(|e| events_list(py, e)).collect::<PyResult<Vec<_>>>()?;
    let thrust = s.thrust_stats.iter().map(|st| thrust_stats_dict(py, st)).collect::<PyResult<Vec<_>>>()?;
    let tension = s.tension_stats.iter().map(|st| tension_stats_dict(py, st)).collect::<PyResult<Vec<_>>>()?;
    let (sat, first): (Vec<usize>, Vec<Option<f64>>) = s.saturation.into_iter().unzip();
    let items = [
        ("events", plain(py, events)?),
        ("final_error", PyArray1::from_vec(py, s.final_error).into_any()),
        ("final_error_std", PyArray1::from_vec(py, s.final_error_std).into_any()),
        ("diverged", PyArray1::from_vec(py, s.diverged).into_any()),
        ("diverged_time", PyArray1::from_vec(py, s.diverged_time).into_any()),
        ("messages", plain(py, s.messages)?),
        ("thrust_stats", plain(py, thrust)?),
        ("tension_stats", plain(py, tension)?),
        ("saturated_steps", plain(py, sat)?),
        ("first_saturation", plain(py, first)?),
    ];
    d.update(dict_of(py, items)?.as_mapping())?;
    Ok(d)
}

//! `offsetquad._core.simulate`: the closed loop in Rust, results as NumPy arrays.

use super::control::{self, read_taut_state, PyController};
use super::convert::{float, opt_float, opt_int};
use super::params::PyParams;
use crate::errors::PyResult;
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::control::{Controller, LawOutput, Memory, TrackingErrors};
use offsetquad::dynamics::hybrid::HybridState;
use offsetquad::error::{Error, Result};
use offsetquad::sim::{simulate_cancellable, SimOptions, SimRecord};
use offsetquad::stack::{stack_records, Column, ColumnBuf};
use offsetquad::state::{TautState, STATE_DIM};
use pyo3::prelude::*;
use pyo3::types::PyDict;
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
    fn new(controller: &Bound<'_, PyAny>) -> PyResult<Self> {
        let method = controller.hasattr("compute")?;
        if !method && !controller.is_callable() {
            return Err(crate::errors::type_error(format!(
                "controller must have compute(t, state) -> (thrust, moment) or be callable, got {}",
                crate::convert::type_name(controller)
            )));
        }
        Ok(PyCallbackController { obj: controller.clone().unbind(), method, error: Mutex::new(None) })
    }

    fn keep(&self, e: PyErr) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        slot.get_or_insert(e);
    }

    fn take_error(&self) -> Option<PyErr> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).take()
    }
}

impl Controller for PyCallbackController {
    fn law(&self, t: f64, s: &TautState, _mem: &Memory) -> Result<LawOutput> {
        let r: PyResult<(f64, Vector3<f64>)> = Python::attach(|py| {
            let st = PyArray1::from_slice(py, &s.to_array());
            let o = self.obj.bind(py);
            let out = if self.method { o.call_method1("compute", (t, st))? } else { o.call1((t, st))? };
            let (f, m): (Bound<'_, PyAny>, Bound<'_, PyAny>) =
                out.extract().map_err(|_| crate::errors::type_error("controller.compute(t, state) must return (thrust, moment)"))?;
            let f = float(&f, "thrust returned by the controller")?;
            let m = Vector3::from(super::convert::vec3(&m, "moment returned by the controller")?);
            Ok((f, m))
        });
        match r {
            Ok((f, m)) if f.is_finite() && m.iter().all(|x| x.is_finite()) => {
                Ok(LawOutput { thrust: f, moment: m, w2c: None, errors: TrackingErrors::default() })
            }
            Ok((f, m)) => Err(Error::invalid("controller output", format!("f = {f}, M = {m:?}"), "finite")),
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
        let r = Python::attach(|py| {
            let o = self.obj.bind(py);
            match o.getattr("reset") {
                Ok(f) if self.method && f.is_callable() => f.call0().map(|_| ()),
                _ => Ok(()),
            }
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

fn events_list<'py>(py: Python<'py>, events: &[offsetquad::dynamics::hybrid::Event]) -> PyResult<Bound<'py, pyo3::types::PyList>> {
    let items: Vec<(f64, &'static str, f64)> = events.iter().map(|e| (e.time, e.kind.name(), e.impulse)).collect();
    Ok(pyo3::types::PyList::new(py, items)?)
}

/// The numeric run arguments shared by `simulate` and `simulate_many`, converted.
struct RunArgs {
    duration: f64,
    dt: f64,
    record_every: usize,
    envelope: f64,
    restitution: f64,
}

impl RunArgs {
    fn read(
        duration: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
        record_every: Option<&Bound<'_, PyAny>>,
        envelope: Option<&Bound<'_, PyAny>>,
        restitution: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        Ok(RunArgs {
            duration: float(duration, "duration")?,
            dt: float(dt, "dt")?,
            record_every: opt_int(record_every, "record_every", 1, i64::MAX, 1)? as usize,
            envelope: opt_float(envelope, "envelope", 1e4)?,
            restitution: opt_float(restitution, "restitution", 0.0)?,
        })
    }

    /// The options with a taut cable and no thrust limits.
    fn options(&self) -> SimOptions {
        SimOptions {
            duration: self.duration,
            dt: self.dt,
            record_every: self.record_every,
            envelope: self.envelope,
            cable: offsetquad::sim::Cable::Taut,
            thrust_limits: None,
            vehicle: Default::default(),
        }
    }
}

/// `thrust_limits`: None or `(min, max)`, N (infinite bounds allowed).
fn limits_arg(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<(f64, f64)>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(None) };
    let a = super::convert::array(obj, "thrust_limits")?;
    if a.shape != [2] {
        return Err(crate::errors::value_error(format!(
            "thrust_limits must be None or (min, max) in N, got shape {}",
            super::convert::shape_str(&a.shape)
        )));
    }
    let d = a.data();
    Ok(Some((d[0], d[1])))
}

/// The cable model from the Python arguments.
pub(crate) fn cable_arg(cable: &str, restitution: f64) -> PyResult<offsetquad::sim::Cable> {
    // Checked whatever the cable model: a bad value is refused, not ignored by a rigid run.
    let o = offsetquad::dynamics::hybrid::HybridOptions { restitution, ..Default::default() };
    o.validate()?;
    match cable {
        "taut" => Ok(offsetquad::sim::Cable::Taut),
        "hybrid" => Ok(offsetquad::sim::Cable::Hybrid(o)),
        other => Err(Error::invalid("cable", format!("'{other}'"), "'taut' or 'hybrid'").into()),
    }
}

fn record_dict<'py>(py: Python<'py>, mut rec: SimRecord) -> PyResult<Bound<'py, PyDict>> {
    let n = rec.len();
    let d = PyDict::new(py);
    super::vehicle::rotor_items(&d, std::mem::take(&mut rec.rotor_thrust), &[n], rec.rotor_count, rec.rotor_stats.as_ref())?;
    let events = events_list(py, &rec.events)?;
    let (saturated, first, stats) = (rec.saturated_steps, rec.first_saturation, thrust_stats_dict(py, &rec.thrust_stats)?);
    let tension = rec.tension_stats;
    for (name, w, col) in rec.into_columns() {
        d.set_item(name, column_array(py, col, &[n, w])?)?;
    }
    d.set_item("events", events)?;
    d.set_item("saturated_steps", saturated)?;
    d.set_item("first_saturation", first)?;
    d.set_item("thrust_stats", stats)?;
    d.set_item("tension_stats", tension_stats_dict(py, &tension)?)?;
    Ok(d)
}

fn tension_stats_dict<'py>(py: Python<'py>, st: &offsetquad::sim::TensionStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("samples", st.samples)?;
    d.set_item("min", st.min)?;
    d.set_item("min_time", st.min_time)?;
    Ok(d)
}

/// A NumPy array of shape `shape` (a trailing width of 1 dropped) holding `col`.
fn column_array<'py>(py: Python<'py>, col: ColumnBuf, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    let shape = if shape.last() == Some(&1) { &shape[..shape.len() - 1] } else { shape };
    match col {
        Column::F64(v) => shaped(py, v, shape),
        Column::U8(v) => shaped(py, v, shape),
    }
}

fn shaped<'py, T: numpy::Element>(py: Python<'py>, v: Vec<T>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    let a = PyArray1::from_vec(py, v);
    match shape.len() {
        1 => Ok(a.into_any()),
        _ => Ok(a.reshape(shape.to_vec())?.into_any()),
    }
}

fn thrust_stats_dict<'py>(py: Python<'py>, st: &offsetquad::sim::ThrustStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("samples", st.samples)?;
    d.set_item("min", st.min)?;
    d.set_item("max", st.max)?;
    d.set_item("negative", st.negative)?;
    d.set_item("first_negative", st.first_negative)?;
    d.set_item("alternations", st.alternations)?;
    d.set_item("first_alternation", st.first_alternation)?;
    Ok(d)
}

/// Runs the closed loop. Returns `(record_dict, failure)` where `failure` is `None` or
/// `(kind, message, time, step)`, kind "diverged" or "interrupted" (Ctrl-C); the Python
/// wrapper turns it into `DivergenceError` / `SimulationInterrupted` with the partial record.
#[pyfunction]
#[pyo3(
    signature = (p, controller, duration, dt, initial_state, record_every=None, envelope=None, cable="taut", initial_mode="taut", restitution=None, thrust_limits=None, rotors=None, wind=None, drag=None, sensing=None, disturbance=None),
    text_signature = "(p, controller, duration, dt, initial_state, record_every=1, envelope=10000.0, cable='taut', initial_mode='taut', restitution=0.0, thrust_limits=None, rotors=None, wind=None, drag=None, sensing=None, disturbance=None)"
)]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    controller: &Bound<'py, PyAny>,
    duration: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
    initial_state: &Bound<'py, PyAny>,
    record_every: Option<&Bound<'py, PyAny>>,
    envelope: Option<&Bound<'py, PyAny>>,
    cable: &str,
    initial_mode: &str,
    restitution: Option<&Bound<'py, PyAny>>,
    thrust_limits: Option<&Bound<'py, PyAny>>,
    rotors: Option<&Bound<'py, PyAny>>,
    wind: Option<&Bound<'py, PyAny>>,
    drag: Option<&Bound<'py, PyAny>>,
    sensing: Option<&Bound<'py, PyAny>>,
    disturbance: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyDict>, Option<Failure>)> {
    let run_args = RunArgs::read(duration, dt, record_every, envelope, restitution)?;
    let cable = cable_arg(cable, run_args.restitution)?;
    let thrust_limits = limits_arg(thrust_limits)?;
    let vehicle = super::vehicle::vehicle_arg(rotors, wind, drag, sensing, disturbance)?;
    let opts = SimOptions { cable, thrust_limits, vehicle, ..run_args.options() };
    let steps = opts.steps()?;
    let x0 = initial_arg(py, initial_state, initial_mode)?;
    let plant = p.get().inner;
    let (outcome, py_err) = if let Ok(native) = controller.cast::<PyController>() {
        let mut c = native.try_borrow_mut()?;
        drop(c.take_callback_error());
        let ctrl: &mut control::AnyController = &mut c.inner;
        let (outcome, signal) =
            super::interrupt::detach_interruptible(py, steps as f64, |cancel| simulate_cancellable(&plant, ctrl, &x0, &opts, cancel));
        (outcome, c.take_callback_error().or(signal))
    } else {
        let mut cb = PyCallbackController::new(controller)?;
        let outcome = simulate_cancellable(&plant, &mut cb, &x0, &opts, &offsetquad::cancel::NEVER);
        (outcome, cb.take_error())
    };
    finish(py, outcome, py_err)
}

/// The initial state in the layout of `initial_mode` ("taut" or "slack"), checked.
fn initial_arg(py: Python<'_>, initial_state: &Bound<'_, PyAny>, initial_mode: &str) -> PyResult<HybridState> {
    // Value errors get the argument's name; type and memory errors already carry it.
    let initial_err = |e: crate::errors::Fail| match e.0.is_instance_of::<pyo3::exceptions::PyValueError>(py) {
        true => crate::errors::value_error(format!("initial_state: {}", e.0.value(py))),
        false => e,
    };
    match initial_mode {
        "taut" => Ok(HybridState::Taut(read_taut_state(initial_state).map_err(initial_err)?)),
        "slack" => {
            let a = super::convert::array(initial_state, "initial_state")?;
            if a.shape != [STATE_DIM] {
                let got = super::convert::shape_str(&a.shape);
                return Err(crate::errors::value_error(format!("initial_state must have shape (24,), got shape {got}")));
            }
            Ok(HybridState::Slack(offsetquad::state::SlackState::from_slice(&a.data())?))
        }
        other => Err(Error::invalid("initial_mode", format!("'{other}'"), "'taut' or 'slack'").into()),
    }
}

/// `simulate`'s return value from the run's outcome and the exception a Python callback or
/// the signal poll raised: the record with `None` or a [`Failure`], or the exception.
fn finish<'py>(
    py: Python<'py>,
    outcome: std::result::Result<SimRecord, offsetquad::sim::SimFailure>,
    py_err: Option<PyErr>,
) -> PyResult<(Bound<'py, PyDict>, Option<Failure>)> {
    match (outcome, py_err) {
        (Ok(rec), None) => Ok((record_dict(py, rec)?, None)),
        // Ctrl-C, seen by the signal poll or raised inside a Python callback: the partial record.
        (outcome, Some(e)) if e.is_instance_of::<pyo3::exceptions::PyKeyboardInterrupt>(py) => {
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

/// One item or a sequence of them: `(items, was_sequence)`.
fn one_or_many<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Vec<Bound<'py, PyAny>>> {
    if obj.cast::<PyParams>().is_ok() || obj.cast::<PyController>().is_ok() {
        return Ok(vec![obj.clone()]);
    }
    Ok(obj.try_iter()?.collect::<std::result::Result<_, PyErr>>()?)
}

/// Runs N closed loops in parallel in Rust (GIL released). Returns a dict of stacked arrays
/// (leading axis N; runs that diverged are padded with NaN after their last sample) plus
/// `diverged (N,)`, `diverged_time (N,)` (NaN where not diverged) and `messages`.
#[pyfunction]
#[pyo3(
    signature = (params, controllers, initial_states, duration, dt, record_every=None, envelope=None, threads=None, cable="taut", restitution=None, rotors=None, wind=None, drag=None, sensing=None, disturbance=None),
    text_signature = "(params, controllers, initial_states, duration, dt, record_every=1, envelope=10000.0, threads=None, cable='taut', restitution=0.0, rotors=None, wind=None, drag=None, sensing=None, disturbance=None)"
)]
#[allow(clippy::too_many_arguments)]
pub fn simulate_many<'py>(
    py: Python<'py>,
    params: &Bound<'py, PyAny>,
    controllers: &Bound<'py, PyAny>,
    initial_states: &Bound<'py, PyAny>,
    duration: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
    record_every: Option<&Bound<'py, PyAny>>,
    envelope: Option<&Bound<'py, PyAny>>,
    threads: Option<&Bound<'py, PyAny>>,
    cable: &str,
    restitution: Option<&Bound<'py, PyAny>>,
    rotors: Option<&Bound<'py, PyAny>>,
    wind: Option<&Bound<'py, PyAny>>,
    drag: Option<&Bound<'py, PyAny>>,
    sensing: Option<&Bound<'py, PyAny>>,
    disturbance: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let run_args = RunArgs::read(duration, dt, record_every, envelope, restitution)?;
    let threads = super::convert::threads(threads)?;
    let cable = cable_arg(cable, run_args.restitution)?;
    let vehicle = super::vehicle::vehicle_arg(rotors, wind, drag, sensing, disturbance)?;
    let opts = SimOptions { cable, vehicle, ..run_args.options() };
    opts.steps()?;
    let plants = params_list(params)?;
    let x0 = initial_states_arg(initial_states)?;
    let ctl_objs = one_or_many(controllers)?;
    let ctrls = native_controllers(&ctl_objs)?;
    let n = [plants.len(), x0.len(), ctrls.len()].into_iter().max().unwrap_or(1);
    let size = (opts.steps()? as f64) * n as f64;
    let (outcomes, signal) = super::interrupt::detach_interruptible(py, size, |cancel| {
        offsetquad::sim::simulate_many(&plants, &ctrls, &x0, &opts, threads, cancel)
    });
    for c in &ctl_objs {
        if let Some(e) = c.cast::<PyController>().ok().and_then(|c| c.try_borrow().ok().and_then(|c| c.take_callback_error())) {
            return Err(e.into());
        }
    }
    let d = stacked_dict(py, stack_records(outcomes?)?)?;
    // Ctrl-C: the Python wrapper raises SimulationInterrupted with this partial result.
    d.set_item("interrupted", signal.is_some())?;
    Ok(d)
}

/// `params`: one `Params` or a sequence of them.
pub(crate) fn params_list(params: &Bound<'_, PyAny>) -> PyResult<Vec<offsetquad::Params>> {
    one_or_many(params)?
        .iter()
        .map(|p| {
            p.cast::<PyParams>()
                .map(|p| p.get().inner)
                .map_err(|_| crate::errors::type_error("params must be an offsetquad.Params or a list of them"))
        })
        .collect()
}

/// `initial_states`: one taut `(24,)` state (shared) or `(N, 24)`, each checked.
fn initial_states_arg(initial_states: &Bound<'_, PyAny>) -> PyResult<Vec<HybridState>> {
    let a = crate::convert::array(initial_states, "initial_states")?;
    match a.shape.as_slice() {
        [STATE_DIM] => Ok(vec![HybridState::Taut(read_taut_state(initial_states)?)]),
        [n, STATE_DIM] => (0..*n)
            .map(|i| {
                offsetquad::batch::read_state(&a.data(), i, true)
                    .map(HybridState::Taut)
                    .map_err(|e| crate::errors::value_error(format!("initial_states: {e}")))
            })
            .collect(),
        s => {
            let got = crate::convert::shape_str(s);
            Err(crate::errors::value_error(format!("initial_states must have shape (24,) or (N, 24), got shape {got}")))
        }
    }
}

/// Copies of the native controllers `objs` (their callback slots cleared).
fn native_controllers(objs: &[Bound<'_, PyAny>]) -> PyResult<Vec<control::AnyController>> {
    let mut ctrls = Vec::with_capacity(objs.len());
    for c in objs {
        let c = c.cast::<PyController>().map_err(|_| {
            crate::errors::type_error("simulate_many runs every loop in Rust and needs native controllers (OffsetController, ZeroOffsetController, ...); use simulate for Python controllers")
        })?;
        let c = c.try_borrow()?;
        drop(c.take_callback_error());
        ctrls.push(c.inner.clone());
    }
    Ok(ctrls)
}

/// The dict `simulate_many` returns (without `interrupted`).
fn stacked_dict<'py>(py: Python<'py>, mut s: offsetquad::stack::Stacked) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let rotor_stats = s.rotor_stats.iter().map(|st| super::vehicle::rotor_stats(py, st.as_ref())).collect::<PyResult<Vec<_>>>()?;
    super::vehicle::rotor_items(&d, std::mem::take(&mut s.rotor_thrust), &[s.runs, s.samples], s.rotor_count, None)?;
    d.set_item("rotor_stats", rotor_stats)?;
    d.set_item("t", PyArray1::from_vec(py, s.t))?;
    for (name, w, col) in s.columns {
        d.set_item(name, column_array(py, col, &[s.runs, s.samples, w])?)?;
    }
    d.set_item("events", s.events.iter().map(|e| events_list(py, e)).collect::<PyResult<Vec<_>>>()?)?;
    d.set_item("final_error", PyArray1::from_vec(py, s.final_error))?;
    d.set_item("final_error_std", PyArray1::from_vec(py, s.final_error_std))?;
    d.set_item("diverged", PyArray1::from_vec(py, s.diverged))?;
    d.set_item("diverged_time", PyArray1::from_vec(py, s.diverged_time))?;
    d.set_item("messages", s.messages)?;
    let stats = s.thrust_stats.iter().map(|st| thrust_stats_dict(py, st)).collect::<PyResult<Vec<_>>>()?;
    d.set_item("thrust_stats", stats)?;
    let tension = s.tension_stats.iter().map(|st| tension_stats_dict(py, st)).collect::<PyResult<Vec<_>>>()?;
    d.set_item("tension_stats", tension)?;
    d.set_item("saturated_steps", s.saturation.iter().map(|x| x.0).collect::<Vec<_>>())?;
    d.set_item("first_saturation", s.saturation.iter().map(|x| x.1).collect::<Vec<_>>())?;
    Ok(d)
}

//! `offsetquad._core.simulate` and `simulate_many`: the closed loop in Rust, results as
//! NumPy arrays; controllers written in Python.

use crate::args_sim::dict;
use crate::control::PyController;
use crate::convert::{array, fixed, float, vec3, Any, Opt};
use crate::convert::{given, opt_bool, opt_choice, opt_count, opt_real};
use crate::errors::{type_error, PyResult};
use crate::interrupt::detach_interruptible;
use crate::params::{Par, PyParams};
use crate::vehicle_disturbance::disturbance_error;
use nalgebra::Vector3;
use numpy::PyArray1;
use offsetquad::callback::{FnController, ObjectCall};
use offsetquad::control::AnyController;
use offsetquad::dynamics::hybrid::HybridState;
use offsetquad::run_spec::{self, Failure, RunSpec};
use offsetquad::sim::{simulate_cancellable, Cable, SimFailure, SimOptions, SimRecord};
use offsetquad::state::{TautState, STATE_DIM};
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// What a Python controller returned, for the error that refuses it: its type, and its shape
/// or length when it has one.
fn returned(out: &Any<'_>) -> String {
    let ty = crate::convert::type_name(out);
    match (out.getattr("shape"), out.len()) {
        (Ok(s), _) => format!("{ty} of shape {s}"),
        (_, Ok(n)) => format!("{ty} of length {n}"),
        _ => ty,
    }
}

/// A controller written in Python: an object with `compute(t, state)` or a callable
/// `f(t, state)`, returning `(thrust, moment)`. Its memory is its own: [`Controller::reset`]
/// calls the object's `reset()` if it has one. Its exception is kept and re-raised.
#[allow(clippy::type_complexity)]
fn py_controller(
    controller: &Any<'_>,
) -> PyResult<
    FnController<impl Fn(f64, &TautState) -> Result<(f64, Vector3<f64>), PyErr> + Send, impl FnMut() -> Result<(), PyErr> + Send, PyErr>,
> {
    let Some(how) = ObjectCall::of(controller.hasattr(ObjectCall::METHOD)?, controller.is_callable()) else {
        let got = crate::convert::type_name(controller);
        return Err(type_error(format!("controller must have compute(t, state) -> (thrust, moment) or be callable, got {got}")));
    };
    let (obj, own) = (controller.clone().unbind(), controller.clone().unbind());
    let law = move |t: f64, s: &TautState| {
        Python::attach(|py| {
            let (o, st) = (obj.bind(py), PyArray1::from_slice(py, &s.to_array()));
            let out = if how == ObjectCall::Method { o.call_method1(ObjectCall::METHOD, (t, st))? } else { o.call1((t, st))? };
            let (f, m): (Any<'_>, Any<'_>) = out
                .extract()
                .map_err(|_| type_error(format!("controller.compute(t, state) must return (thrust, moment), got {}", returned(&out))))?;
            Ok((float(&f, "thrust returned by the controller")?, Vector3::from(vec3(&m, "moment returned by the controller")?)))
        })
        .map_err(|e: crate::errors::Fail| e.0)
    };
    let reset = move || {
        Python::attach(|py| match own.bind(py).getattr("reset") {
            Ok(f) if how.resets() && f.is_callable() => f.call0().map(|_| ()),
            _ => Ok(()),
        })
    };
    Ok(FnController::new(law, reset))
}

/// The run options shared by `simulate` and `simulate_many`, converted (no thrust limits).
fn run_options(duration: &Any<'_>, dt: &Any<'_>, every: Opt, envelope: Opt, cable: Opt, restitution: Opt) -> PyResult<SimOptions<'static>> {
    let (duration, dt) = (float(duration, "duration")?, float(dt, "dt")?);
    let (record_every, envelope) = (opt_count(every, "record_every", 1, i64::MAX)?, opt_real(envelope, "envelope")?);
    let hybrid = RunSpec::hybrid_options(opt_real(restitution, "restitution")?)?;
    let cable = opt_choice(cable, "cable", &Cable::choices(hybrid), "taut")?;
    Ok(RunSpec { duration, dt, record_every, envelope, cable }.options()?)
}

/// `thrust_limits`: None or `(min, max)`, N (checked by the core).
fn limits_arg(obj: Opt) -> PyResult<Option<(f64, f64)>> {
    let a = given(obj).map(|o| array(o, "thrust_limits")).transpose()?;
    Ok(a.map(|a| run_spec::thrust_limits(&a.data(), &a.shape)).transpose()?)
}

#[doc = pydoc!(simulate)]
#[pyfunction]
#[pyo3(
    signature = (params, controller, duration, dt, initial_state, record_every=None, envelope=None, cable=None, initial_mode=None, restitution=None, thrust_limits=None, diagnostics=None, rotors=None, wind=None, drag=None, sensing=None, disturbance=None),
    text_signature = "(params, controller, duration, dt, initial_state, record_every=1, envelope=10000.0, cable='taut', initial_mode='taut', restitution=0.0, thrust_limits=None, diagnostics=False, rotors=None, wind=None, drag=None, sensing=None, disturbance=None)"
)]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    params: Par<'py>,
    controller: &Any<'py>,
    duration: &Any<'py>,
    dt: &Any<'py>,
    initial_state: &Any<'py>,
    record_every: Option<&Any<'py>>,
    envelope: Option<&Any<'py>>,
    cable: Opt,
    initial_mode: Opt,
    restitution: Option<&Any<'py>>,
    thrust_limits: Option<&Any<'py>>,
    diagnostics: Opt,
    rotors: Option<&Any<'py>>,
    wind: Option<&Any<'py>>,
    drag: Option<&Any<'py>>,
    sensing: Option<&Any<'py>>,
    disturbance: Option<&Any<'py>>,
) -> PyResult<(Bound<'py, PyDict>, Option<Failure>)> {
    let opts = run_options(duration, dt, record_every, envelope, cable, restitution)?;
    let (vehicle, dist_fn) = super::vehicle::vehicle_and_callback((rotors, wind, drag, sensing), disturbance)?;
    let disturbance_fn = dist_fn.as_ref().map(|f| offsetquad::vehicle::DisturbanceCallback(f));
    let (thrust_limits, diagnostics) = (limits_arg(thrust_limits)?, opt_bool(diagnostics, "diagnostics", false)?);
    let opts = SimOptions { thrust_limits, diagnostics, vehicle, disturbance_fn, ..opts };
    let (x0, plant) = (initial_arg(initial_state, initial_mode)?, params.get().inner);
    let (outcome, py_err) = if let Ok(native) = controller.cast::<PyController>() {
        let mut c = native.try_borrow_mut()?;
        drop(c.take_callback_error());
        let ctrl: &mut AnyController = &mut c.inner;
        let (outcome, signal) =
            detach_interruptible(py, opts.steps()? as f64, |cancel| simulate_cancellable(&plant, ctrl, &x0, &opts, cancel));
        (outcome, dist_fn.and_then(|f| disturbance_error(&f)).or(c.take_callback_error()).or(signal))
    } else {
        let mut cb = py_controller(controller)?;
        let outcome = simulate_cancellable(&plant, &mut cb, &x0, &opts, &offsetquad::cancel::NEVER);
        (outcome, dist_fn.and_then(|f| disturbance_error(&f)).or(cb.take_error()))
    };
    finish(py, outcome, py_err)
}

/// The initial state in the layout of `initial_mode` ("taut" or "slack"), checked by the core.
fn initial_arg(initial_state: &Any<'_>, initial_mode: Opt) -> PyResult<HybridState> {
    let slack = opt_choice(initial_mode, "initial_mode", &run_spec::INITIAL_MODES, "taut")?;
    Ok(run_spec::initial_state(&fixed(initial_state, "initial_state", &[STATE_DIM])?, slack)?)
}

/// `simulate`'s return value from the run's outcome and the exception a Python callback or
/// the signal poll raised: the record with `None` or a [`Failure`] (the core's
/// `run_spec::outcome`; Ctrl-C keeps the partial record), or the exception.
fn finish<'py>(
    py: Python<'py>,
    outcome: std::result::Result<SimRecord, SimFailure>,
    py_err: Option<PyErr>,
) -> PyResult<(Bound<'py, PyDict>, Option<Failure>)> {
    let ctrl_c = match py_err {
        Some(e) if !e.is_instance_of::<PyKeyboardInterrupt>(py) => return Err(with_partial(py, e, outcome)?.into()),
        e => e.is_some(),
    };
    let (rec, info) = run_spec::outcome(outcome, ctrl_c)?;
    Ok((dict(py, rec.into_value())?, info))
}

/// A Python callback's exception `e`, out of a run that it stopped after the first sample:
/// a note says when, and the record goes with it (`_offsetquad_record`, which the Python
/// wrapper turns into the exception's `result`, as `DivergenceError` carries it).
fn with_partial(py: Python<'_>, e: PyErr, outcome: std::result::Result<SimRecord, SimFailure>) -> PyResult<PyErr> {
    if let Err(SimFailure { error: offsetquad::Error::Diverged { time, step, .. }, record }) = outcome {
        let note = format!("the run stopped at t = {time} s (step {step}); the exception's `result` holds its samples until then");
        attach(py, &e, record.into_value(), note)?;
    }
    Ok(e)
}

/// `simulate_many`'s stacked record, or the exception a Python trajectory of `ctl_objs` raised
/// (with every system's samples attached), or the run's error.
fn many_outcome(
    py: Python<'_>,
    ctl_objs: &[Any<'_>],
    outcomes: offsetquad::Result<offsetquad::stack::Stacked>,
) -> PyResult<offsetquad::stack::Stacked> {
    let raised = ctl_objs.iter().find_map(|c| c.cast::<PyController>().ok().and_then(|c| c.try_borrow().ok()?.take_callback_error()));
    match (raised, outcomes) {
        (Some(e), Ok(rec)) => {
            let note = "the system that raised it stopped there (see `result.diverged_time`); the exception's `result` holds every system's samples";
            attach(py, &e, rec.into_value(), note.to_string())?;
            Err(e.into())
        }
        (Some(e), Err(_)) => Err(e.into()),
        (None, outcomes) => Ok(outcomes?),
    }
}

/// Adds `note` to the exception `e` and the record `value` as its `_offsetquad_record`.
fn attach(py: Python<'_>, e: &PyErr, value: offsetquad::fields::Value, note: String) -> PyResult<()> {
    let v = e.value(py);
    v.call_method1("add_note", (note,))?;
    v.setattr("_offsetquad_record", dict(py, value)?)?;
    Ok(())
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
    signature = (params, controllers, initial_states, duration, dt, record_every=None, envelope=None, threads=None, cable=None, restitution=None, rotors=None, wind=None, drag=None, sensing=None, disturbance=None, diagnostics=None),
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
    cable: Opt,
    restitution: Option<&Any<'py>>,
    rotors: Option<&Any<'py>>,
    wind: Option<&Any<'py>>,
    drag: Option<&Any<'py>>,
    sensing: Option<&Any<'py>>,
    disturbance: Option<&Any<'py>>,
    diagnostics: Opt,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = run_options(duration, dt, record_every, envelope, cable, restitution)?;
    let (vehicle, diagnostics) =
        (super::vehicle::vehicle_arg(rotors, wind, drag, sensing, disturbance)?, opt_bool(diagnostics, "diagnostics", false)?);
    let opts = SimOptions { vehicle, diagnostics, ..opts };
    let (threads, plants, x0) = (crate::convert::threads(threads)?, params_list(params)?, initial_states_arg(initial_states)?);
    let ctl_objs = one_or_many(controllers)?;
    let ctrls = native_controllers(&ctl_objs)?;
    let n = [plants.len(), x0.len(), ctrls.len()].into_iter().max().unwrap_or(1);
    let size = (opts.steps()? as f64) * n as f64;
    let (outcomes, signal) =
        detach_interruptible(py, size, |cancel| offsetquad::many::simulate_many_stacked(&plants, &ctrls, &x0, &opts, threads, cancel));
    let d = dict(py, many_outcome(py, &ctl_objs, outcomes)?.into_value())?;
    // Ctrl-C: the Python wrapper raises SimulationInterrupted with this partial result.
    d.set_item("interrupted", signal.is_some())?;
    Ok(d)
}

/// `params`: one `Params` or a sequence of them.
pub fn params_list(params: &Any<'_>) -> PyResult<Vec<offsetquad::Params>> {
    let one = |p: &Any<'_>| {
        p.cast::<PyParams>()
            .map(|p| p.get().inner)
            .map_err(|_| type_error(format!("params must be an offsetquad.Params or a list of them, got {}", crate::convert::type_name(p))))
    };
    one_or_many(params)?.iter().map(one).collect()
}

/// `initial_states`: one taut `(24,)` state (shared) or `(N, 24)`, each checked.
fn initial_states_arg(initial_states: &Any<'_>) -> PyResult<Vec<HybridState>> {
    let a = array(initial_states, "initial_states")?;
    offsetquad::state::Systems::of("initial_states", &a.shape)?;
    Ok(run_spec::initial_states(&a.data(), &a.shape)?)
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

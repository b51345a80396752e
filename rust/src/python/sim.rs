//! `offsetquad._core.simulate`: the closed loop in Rust, results as NumPy arrays.

use super::control::{self, read_taut_state, PyController};
use super::convert::float;
use super::params::PyParams;
use crate::control::Controller;
use crate::error::{Error, Result};
use crate::sim::{simulate as run, SimOptions, SimRecord};
use crate::state::{TautState, STATE_DIM};
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A controller written in Python: an object with `compute(t, state)` or a callable
/// `f(t, state)`, returning `(thrust, moment)`. Its exception is kept and re-raised.
struct PyCallbackController {
    obj: Py<PyAny>,
    method: bool,
    error: Option<PyErr>,
}

impl Controller for PyCallbackController {
    fn compute(&mut self, t: f64, s: &TautState) -> Result<(f64, Vector3<f64>)> {
        let r: PyResult<(f64, Vector3<f64>)> = Python::attach(|py| {
            let st = PyArray1::from_slice(py, &s.to_array());
            let o = self.obj.bind(py);
            let out = if self.method { o.call_method1("compute", (t, st))? } else { o.call1((t, st))? };
            let (f, m): (Bound<'_, PyAny>, Bound<'_, PyAny>) = out.extract().map_err(|_| {
                pyo3::exceptions::PyTypeError::new_err("controller.compute(t, state) must return (thrust, moment)")
            })?;
            let f = float(&f, "thrust returned by the controller")?;
            let m = Vector3::from(super::convert::vec3(&m, "moment returned by the controller")?);
            Ok((f, m))
        });
        match r {
            Ok((f, m)) if f.is_finite() && m.iter().all(|x| x.is_finite()) => Ok((f, m)),
            Ok((f, m)) => Err(Error::invalid("controller output", format!("f = {f}, M = {m:?}"), "finite")),
            Err(e) => {
                self.error = Some(e);
                Err(Error::invalid("controller", "an exception", "no exception (re-raised)"))
            }
        }
    }
}

fn record_dict<'py>(py: Python<'py>, rec: SimRecord) -> PyResult<Bound<'py, PyDict>> {
    let n = rec.len();
    let d = PyDict::new(py);
    d.set_item("t", PyArray1::from_vec(py, rec.t))?;
    d.set_item("states", PyArray1::from_vec(py, rec.states).reshape([n, STATE_DIM])?)?;
    d.set_item("thrust", PyArray1::from_vec(py, rec.thrust))?;
    d.set_item("moment", PyArray1::from_vec(py, rec.moment).reshape([n, 3])?)?;
    d.set_item("tension", PyArray1::from_vec(py, rec.tension))?;
    d.set_item("desired", PyArray1::from_vec(py, rec.desired).reshape([n, 3])?)?;
    d.set_item("load_error", PyArray1::from_vec(py, rec.load_error))?;
    d.set_item("mode", PyArray1::from_vec(py, vec![0i8; n]))?;
    d.set_item("events", pyo3::types::PyList::empty(py))?;
    Ok(d)
}

/// Runs the closed loop. Returns `(record_dict, failure)` where `failure` is `None` or
/// `(message, time, step)`; the Python wrapper turns a failure into `DivergenceError`.
#[pyfunction]
#[pyo3(signature = (p, controller, duration, dt, initial_state, record_every=1, envelope=1e4))]
pub fn simulate<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    controller: &Bound<'py, PyAny>,
    duration: f64,
    dt: f64,
    initial_state: &Bound<'py, PyAny>,
    record_every: i64,
    envelope: f64,
) -> PyResult<(Bound<'py, PyDict>, Option<(String, f64, usize)>)> {
    if record_every < 1 {
        return Err(Error::invalid("record_every", record_every, "an integer >= 1").into());
    }
    let opts = SimOptions { duration, dt, record_every: record_every as usize, envelope };
    opts.steps()?;
    let x0 = read_taut_state(initial_state).map_err(|e| pyo3::exceptions::PyValueError::new_err(format!("initial_state: {e}")))?;
    let plant = p.get().inner;

    let (outcome, py_err) = if let Ok(native) = controller.cast::<PyController>() {
        let mut c = native.try_borrow_mut()?;
        let ctrl: &mut control::AnyController = &mut c.inner;
        let outcome = py.detach(|| run(&plant, ctrl, &x0, &opts));
        (outcome, c.take_callback_error())
    } else {
        let method = controller.hasattr("compute")?;
        if !method && !controller.is_callable() {
            return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                "controller must have compute(t, state) -> (thrust, moment) or be callable, got {}",
                controller.get_type().name().map(|n| n.to_string()).unwrap_or_default()
            )));
        }
        let mut cb = PyCallbackController { obj: controller.clone().unbind(), method, error: None };
        let outcome = run(&plant, &mut cb, &x0, &opts);
        (outcome, cb.error.take())
    };
    if let Some(e) = py_err {
        return Err(e);
    }
    match outcome {
        Ok(rec) => Ok((record_dict(py, rec)?, None)),
        Err(fail) => {
            let info = match &fail.error {
                Error::Diverged { time, step, .. } => (fail.error.to_string(), *time, *step),
                other => return Err(other.clone().into()),
            };
            Ok((record_dict(py, fail.record)?, Some(info)))
        }
    }
}


//! `offsetquad.Disturbance.callback`: a Python function as a [`DisturbanceFn`] for
//! `simulate` (conversion only; the loop adds it in `offsetquad::sim`).

use crate::convert::vec3;
use nalgebra::Vector3;
use numpy::PyArray1;
use offsetquad::dynamics::hybrid::HybridState;
use offsetquad::error::{Error, Result};
use offsetquad::vehicle::{DisturbanceFn, External};
use pyo3::prelude::*;
use std::sync::Mutex;

/// `fn(t, state) -> (force_quad, moment, force_load)`, called with the GIL at each sample;
/// its exception is kept (with the time) and re-raised after the run.
pub struct PyDisturbanceFn {
    pub obj: Py<PyAny>,
    error: Mutex<Option<(PyErr, f64)>>,
}

impl PyDisturbanceFn {
    pub fn new(obj: Py<PyAny>) -> Self {
        PyDisturbanceFn { obj, error: Mutex::new(None) }
    }

    /// The exception the function raised, with a note saying when.
    pub fn take_error(&self) -> Option<PyErr> {
        let (e, t) = self.error.lock().unwrap_or_else(|p| p.into_inner()).take()?;
        Python::attach(|py| drop(e.value(py).call_method1("add_note", (format!("raised by the disturbance callback at t = {t} s"),))));
        Some(e)
    }
}

impl DisturbanceFn for PyDisturbanceFn {
    fn at(&self, t: f64, x: &HybridState) -> Result<External> {
        Python::attach(|py| {
            let out = match self.obj.bind(py).call1((t, PyArray1::from_slice(py, &x.to_array()))) {
                Ok(o) => o,
                Err(e) => {
                    self.error.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert((e, t));
                    return Err(Error::invalid("disturbance callback", "an exception", "no exception (re-raised)"));
                }
            };
            let expected = "(force_quad (3,) N, moment (3,) N m, force_load (3,) N)";
            let bad = |why: String| Error::invalid(format!("the disturbance callback's return at t = {t} s"), why, expected);
            let parts: (Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>) =
                out.extract().map_err(|_| bad(format!("a {}", crate::convert::type_name(&out))))?;
            let v = |o: &Bound<'_, PyAny>, name: &str| vec3(o, name).map(Vector3::from).map_err(|e| bad(e.0.to_string()));
            Ok(External { force_quad: v(&parts.0, "force_quad")?, moment: v(&parts.1, "moment")?, force_load: v(&parts.2, "force_load")? })
        })
    }
}

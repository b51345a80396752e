//! `offsetquad.Disturbance`, and its `callback`: a Python function as a `FnDisturbance`
//! for `simulate` (conversion only; the loop adds it in `offsetquad::sim`).

use crate::convert::given;
use crate::convert::{float, opt_float, type_name, vec3, Any};
use crate::errors::{type_error, value_error, PyResult};
use crate::trajectory::v3py;
use crate::vehicle::{Arr, Opt};
use numpy::PyArray1;
use offsetquad::callback::{FnDisturbance, Returned};
use offsetquad::vehicle::{Disturbance, External, Shape};
use pyo3::prelude::*;

/// The external forces of a disturbance term from its Python arguments (each None or (3,)).
fn external_arg(force_quad: Opt<'_, '_>, moment: Opt<'_, '_>, force_load: Opt<'_, '_>) -> PyResult<External> {
    let v = |o: Opt<'_, '_>, name| super::convert::opt_vec3(given(o), name, [0.0; 3]);
    Ok(External { force_quad: v(force_quad, "force_quad")?, moment: v(moment, "moment")?, force_load: v(force_load, "force_load")? })
}

#[doc = pydoc!(Disturbance)]
#[pyclass(frozen, name = "Disturbance", module = "offsetquad._core")]
pub struct PyDisturbance {
    pub inner: Disturbance,
    /// `Disturbance.callback`'s function (at most one per disturbance).
    pub callback: Option<Py<PyAny>>,
}

/// A one-term disturbance of `shape` with the given values.
fn term(shape: Shape, force_quad: Opt<'_, '_>, moment: Opt<'_, '_>, force_load: Opt<'_, '_>) -> PyResult<PyDisturbance> {
    Ok(PyDisturbance { inner: Disturbance::new(shape, external_arg(force_quad, moment, force_load)?)?, callback: None })
}

#[pymethods]
impl PyDisturbance {
    #[doc = pydoc!(Disturbance.constant)]
    #[staticmethod]
    #[pyo3(signature = (force_quad=None, moment=None, force_load=None))]
    fn constant(force_quad: Opt<'_, '_>, moment: Opt<'_, '_>, force_load: Opt<'_, '_>) -> PyResult<Self> {
        term(Shape::Constant, force_quad, moment, force_load)
    }

    #[doc = pydoc!(Disturbance.sinusoid)]
    #[staticmethod]
    #[pyo3(signature = (frequency, force_quad=None, moment=None, force_load=None, phase=None))]
    fn sinusoid(
        frequency: &Any<'_>,
        force_quad: Opt<'_, '_>,
        moment: Opt<'_, '_>,
        force_load: Opt<'_, '_>,
        phase: Opt<'_, '_>,
    ) -> PyResult<Self> {
        let shape = Shape::Sinusoid { frequency: float(frequency, "frequency")?, phase: opt_float(phase, "phase", 0.0)? };
        term(shape, force_quad, moment, force_load)
    }

    #[doc = pydoc!(Disturbance.pulse)]
    #[staticmethod]
    #[pyo3(signature = (start, duration, force_quad=None, moment=None, force_load=None))]
    fn pulse(start: &Any<'_>, duration: &Any<'_>, force_quad: Opt<'_, '_>, moment: Opt<'_, '_>, force_load: Opt<'_, '_>) -> PyResult<Self> {
        term(Shape::Pulse { start: float(start, "start")?, duration: float(duration, "duration")? }, force_quad, moment, force_load)
    }

    #[doc = pydoc!(Disturbance.callback)]
    #[staticmethod]
    #[pyo3(name = "callback")]
    fn from_callback(r#fn: &Any<'_>) -> PyResult<Self> {
        if !r#fn.is_callable() {
            return Err(type_error(format!("fn must be callable, got {}", type_name(r#fn))));
        }
        Ok(PyDisturbance { inner: Disturbance::zero(), callback: Some(r#fn.clone().unbind()) })
    }

    #[doc = pydoc!(Disturbance.has_callback)]
    #[getter]
    fn has_callback(&self) -> bool {
        self.callback.is_some()
    }

    #[doc = pydoc!(Disturbance.at)]
    #[allow(clippy::type_complexity)]
    fn at<'py>(&self, py: Python<'py>, t: &Any<'py>) -> PyResult<(Arr<'py>, Arr<'py>, Arr<'py>)> {
        let e = self.inner.at_checked(float(t, "t")?)?;
        Ok((v3py(py, &e.force_quad), v3py(py, &e.moment), v3py(py, &e.force_load)))
    }

    #[doc = pydoc!(Disturbance.__reduce__)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Any<'py>, Any<'py>)> {
        let (py, d) = (slf.py(), slf.get());
        match (d.inner.spec(), &d.callback) {
            (Some(spec), None) => return crate::vehicle::reduce(slf.as_any(), spec),
            (None, Some(c)) if d.inner.terms().is_empty() => {
                return Ok((slf.get_type().getattr("callback")?, pyo3::types::PyTuple::new(py, [c.clone_ref(py)])?.into_any()));
            }
            _ => {}
        }
        // The sum of its one-term parts, in order, then the callback (`sum` adds them up).
        let part = |inner, callback| Py::new(py, PyDisturbance { inner, callback }).map(Py::into_any);
        let mut parts = d.inner.split().into_iter().map(|t| part(t, None)).collect::<pyo3::PyResult<Vec<_>>>()?;
        if let Some(c) = &d.callback {
            parts.push(part(Disturbance::zero(), Some(c.clone_ref(py)))?);
        }
        let args = pyo3::types::PyTuple::new(py, [pyo3::types::PyList::new(py, parts)?])?.into_any();
        Ok((py.import("builtins")?.getattr("sum")?, args))
    }

    fn __add__(&self, other: &Any<'_>) -> PyResult<Self> {
        let o = other.cast::<PyDisturbance>().map_err(|_| type_error("a Disturbance can only be added to a Disturbance"))?;
        let callback = match (&self.callback, &o.get().callback) {
            (Some(_), Some(_)) => return Err(value_error("a Disturbance can hold at most one callback")),
            (a, b) => a.as_ref().or(b.as_ref()).map(|c| c.clone_ref(other.py())),
        };
        Ok(PyDisturbance { inner: self.inner.plus(&o.get().inner)?, callback })
    }

    /// `0 + d` is `d`, so that `sum([d1, d2])` works.
    fn __radd__(&self, other: &Any<'_>) -> PyResult<Self> {
        if other.extract::<i64>().is_ok_and(|v| v == 0) && !other.is_instance_of::<pyo3::types::PyBool>() {
            let callback = self.callback.as_ref().map(|c| c.clone_ref(other.py()));
            return Ok(PyDisturbance { inner: self.inner, callback });
        }
        self.__add__(other)
    }

    fn __repr__(&self) -> String {
        self.inner.describe(self.callback.is_some())
    }

    // Value equality of the terms (a pickled copy equals its original); a callback only
    // equals the same function object.
    fn __eq__(&self, other: &Any<'_>) -> bool {
        let same = |a: &Option<Py<PyAny>>, b: &Option<Py<PyAny>>| match (a, b) {
            (Some(a), Some(b)) => a.is(b),
            (a, b) => a.is_none() && b.is_none(),
        };
        other.cast::<Self>().is_ok_and(|o| o.get().inner == self.inner && same(&o.get().callback, &self.callback))
    }
}

/// `fn(t, state) -> (force_quad, moment, force_load)`, called with the GIL at each sample;
/// its exception is kept (with the time) and re-raised after the run.
pub type PyDisturbanceFn = FnDisturbance<PyErr>;

/// The [`PyDisturbanceFn`] of the Python function `obj`.
pub fn disturbance_fn(obj: Py<PyAny>) -> PyDisturbanceFn {
    FnDisturbance::new(Box::new(move |t, x| {
        Python::attach(|py| {
            let out = obj.bind(py).call1((t, PyArray1::from_slice(py, &x.to_array()))).map_err(Returned::Error)?;
            let parts: (Any<'_>, Any<'_>, Any<'_>) =
                out.extract().map_err(|_| Returned::Malformed(format!("a {}", crate::convert::type_name(&out))))?;
            let v = |o: &Any<'_>, name: &str| vec3(o, name).map_err(|e| Returned::Malformed(e.0.to_string()));
            Ok([v(&parts.0, "force_quad")?, v(&parts.1, "moment")?, v(&parts.2, "force_load")?])
        })
    }))
}

/// The exception the function of `f` raised, with a note saying when.
pub fn disturbance_error(f: &PyDisturbanceFn) -> Option<PyErr> {
    let (e, t) = f.take_error()?;
    Python::attach(|py| drop(e.value(py).call_method1("add_note", (format!("raised by the disturbance callback at t = {t} s"),))));
    Some(e)
}

//! `offsetquad.Params`: the validated physical parameters as an immutable Python class.

use crate::convert::{Any, Arr1, Opt};
use crate::errors::PyResult;
use crate::macros_control::{read_fields, value_class};
use numpy::PyArray1;
use offsetquad::params::Params;
use offsetquad::present::PARAMS_FIELDS;
use pyo3::prelude::*;
use pyo3::types::PyType;

/// A `Params` argument.
pub type Par<'py> = Bound<'py, PyParams>;

#[doc = pydoc!(Params)]
#[pyclass(frozen, subclass, name = "Params", module = "offsetquad._core")]
pub struct PyParams {
    pub inner: Params,
}

impl PyParams {
    pub fn wrap(inner: Params) -> Self {
        PyParams { inner }
    }
}

value_class! {
    PyParams(Params, PARAMS_FIELDS) {
        get quad_mass = quad_mass;
        get load_mass = load_mass;
        get inertia = inertia;
        get cable_length = cable_length;
        get offset = offset;
        get gravity = gravity;
    }

    #[new]
    #[pyo3(signature = (quad_mass=None, load_mass=None, inertia=None, cable_length=None, offset=None, gravity=None))]
    fn new(quad_mass: Opt, load_mass: Opt, inertia: Opt, cable_length: Opt, offset: Opt, gravity: Opt) -> PyResult<Self> {
        let f = read_fields([quad_mass, load_mass, inertia, cable_length, offset, gravity], &PARAMS_FIELDS)?;
        Ok(PyParams { inner: Params::from_fields(&f)? })
    }

    #[doc = pydoc!(Params.paper)]
    #[classmethod]
    fn paper<'py>(cls: &Bound<'py, PyType>) -> PyResult<Any<'py>> {
        Ok(cls.call0()?)
    }

    #[doc = pydoc!(Params.total_mass)]
    #[getter]
    fn total_mass(&self) -> f64 {
        self.inner.total_mass()
    }

    #[doc = pydoc!(Params.hover_input)]
    fn hover_input<'py>(&self, py: Python<'py>) -> (f64, Arr1<'py>) {
        let (f, m) = self.inner.hover_input();
        (f, PyArray1::from_slice(py, m.as_slice()))
    }

    fn __hash__(&self) -> u64 {
        self.inner.bits_hash()
    }
}

//! `offsetquad.Params`: the validated physical parameters as an immutable Python class.

use crate::convert::{type_name, Any, Arr1, Opt};
use crate::errors::{type_error, Fail, PyResult};
use crate::macros_control::{read_fields, value_class};
use numpy::PyArray1;
use offsetquad::params::Params;
use offsetquad::present::PARAMS_FIELDS;
use pyo3::prelude::*;
use pyo3::types::PyType;

/// A `params` argument: an `offsetquad.Params` (else the TypeError "params must be an
/// offsetquad.Params, got NoneType"; pyo3's own says neither the argument nor what it got).
pub struct Par<'py>(Bound<'py, PyParams>);

impl<'py> std::ops::Deref for Par<'py> {
    type Target = Bound<'py, PyParams>;
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl<'a, 'py> FromPyObject<'a, 'py> for Par<'py> {
    type Error = Fail;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        Ok(Par(params_of(&obj, "params")?))
    }
}

/// `obj` as a Params, else the TypeError "`name` must be an offsetquad.Params, got `type`".
pub fn params_of<'py>(obj: &Any<'py>, name: &str) -> PyResult<Bound<'py, PyParams>> {
    obj.cast::<PyParams>().cloned().map_err(|_| type_error(format!("{name} must be an offsetquad.Params, got {}", type_name(obj))))
}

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

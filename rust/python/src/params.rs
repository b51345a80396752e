//! `offsetquad.Params`: the validated physical parameters as an immutable Python class.

use crate::convert::{Any, Arr1, Opt};
use crate::errors::PyResult;
use crate::macros_control::{read_fields, value_class};
use nalgebra::Matrix3;
use numpy::PyArray1;
use offsetquad::params::Params;
use offsetquad::present::PARAMS_FIELDS;
use pyo3::prelude::*;
use pyo3::types::PyType;

/// A `Params` argument.
pub type Par<'py> = Bound<'py, PyParams>;

/// Physical parameters (SI units; frames as in the paper). Immutable.
///
/// ``Params(quad_mass=0.5, load_mass=0.087, inertia=(2.32e-3, 2.32e-3, 0.4e-3),
/// cable_length=1.0, offset=(0.05, 0.05, -0.05), gravity=9.81)``: masses in kg, inertia
/// (kg m², body frame, about the CoM) as three principal moments or a 3x3 symmetric
/// positive-definite matrix, cable length in m, offset r from the CoM to the suspension
/// point in m (body frame; zero is the plain slung-load model), gravity in m/s². Omitted
/// values are Table II's. Masses, L and g must be finite and > 0.
#[pyclass(frozen, subclass, name = "Params", module = "offsetquad._core")]
pub struct PyParams {
    pub inner: Params,
}

/// The rows of a 3x3 matrix.
pub fn rows3(m: &Matrix3<f64>) -> Vec<Vec<f64>> {
    (0..3).map(|i| (0..3).map(|j| m[(i, j)]).collect()).collect()
}

impl PyParams {
    pub fn wrap(inner: Params) -> Self {
        PyParams { inner }
    }
}

value_class! {
    PyParams(PARAMS_FIELDS) {
        to_dict:
        /// The parameters as a plain dict (floats and lists), the inverse of `from_dict`.
        /// A diagonal inertia is written as its 3 principal moments.
        ,
        from_dict:
        /// Builds parameters from a dict with the constructor's keys; unknown keys are refused.
        ,
        replace:
        /// A copy with some fields changed: `p.replace(offset=(0, 0, -0.05))`.
        ,
        reduce:
        /// Pickling (multiprocessing, Dask) and `copy` go through the constructor.
        ,
        /// Quadrotor mass m_Q, kg.
        get quad_mass = quad_mass;
        /// Load mass m_L, kg.
        get load_mass = load_mass;
        /// Quadrotor inertia J about its CoM, kg m², body frame, as a (3, 3) array.
        get inertia = inertia;
        /// Cable length L, m.
        get cable_length = cable_length;
        /// Offset r from the quadrotor CoM to the suspension point, m, body frame, (3,).
        get offset = offset;
        /// Gravitational acceleration g, m/s² (gravity is -g e3).
        get gravity = gravity;
    }

    #[new]
    #[pyo3(signature = (quad_mass=None, load_mass=None, inertia=None, cable_length=None, offset=None, gravity=None))]
    fn new(quad_mass: Opt, load_mass: Opt, inertia: Opt, cable_length: Opt, offset: Opt, gravity: Opt) -> PyResult<Self> {
        let f = read_fields([quad_mass, load_mass, inertia, cable_length, offset, gravity], &PARAMS_FIELDS)?;
        Ok(PyParams { inner: Params::from_fields(&f)? })
    }

    /// Table II of the paper: m_Q = 0.5 kg, m_L = 0.087 kg, J = diag(2.32, 2.32, 0.4)e-3 kg m²,
    /// L = 1 m, r = (0.05, 0.05, -0.05) m (body), g = 9.81 m/s².
    #[classmethod]
    fn paper<'py>(cls: &Bound<'py, PyType>) -> PyResult<Any<'py>> {
        Ok(cls.call0()?)
    }

    /// m_Q + m_L, kg.
    #[getter]
    fn total_mass(&self) -> f64 {
        self.inner.total_mass()
    }

    /// The hover input `(thrust, moment)`: (m_Q + m_L) g (N) and the trim moment
    /// m_L g (r × e3) (N m, body) that holds the level quadrotor with the load below S.
    fn hover_input<'py>(&self, py: Python<'py>) -> (f64, Arr1<'py>) {
        let (f, m) = self.inner.hover_input();
        (f, PyArray1::from_slice(py, m.as_slice()))
    }

    fn __hash__(&self) -> u64 {
        self.inner.bits_hash()
    }
}

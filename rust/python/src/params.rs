//! `offsetquad.Params`: the validated physical parameters as an immutable Python class.

use crate::convert::{self, array, float, opt_vec3, Any, Arr1, Arr2, Opt};
use crate::errors::PyResult;
use crate::value;
use nalgebra::{Matrix3, Vector3};
use numpy::{PyArray1, PyArray2};
use offsetquad::params::{Params, KEYS};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple, PyType};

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

fn is_diagonal(m: &Matrix3<f64>) -> bool {
    (0..3).all(|i| (0..3).all(|j| i == j || m[(i, j)] == 0.0))
}

fn inertia_arg(obj: Opt) -> PyResult<Matrix3<f64>> {
    let Some(obj) = obj else { return Ok(Params::paper().inertia) };
    let (a, what) = (array(obj, "inertia")?, "inertia must be 3 principal moments or a 3x3 symmetric positive-definite matrix");
    match a.shape.as_slice() {
        [3] => Ok(Matrix3::from_diagonal(&Vector3::from_row_slice(&a.data()))),
        [3, 3] => Ok(Matrix3::from_row_slice(&a.data())),
        s => Err(convert::bad_shape(what, s)),
    }
}

impl PyParams {
    pub fn wrap(inner: Params) -> Self {
        PyParams { inner }
    }
}

#[pymethods]
impl PyParams {
    #[new]
    #[pyo3(signature = (quad_mass=None, load_mass=None, inertia=None, cable_length=None, offset=None, gravity=None))]
    fn new(quad_mass: Opt, load_mass: Opt, inertia: Opt, cable_length: Opt, offset: Opt, gravity: Opt) -> PyResult<Self> {
        let d = Params::paper();
        let num = |o: Opt, name: &str, default: f64| o.map_or(Ok(default), |x| float(x, name));
        let (m_q, m_l) = (num(quad_mass, "quad_mass", d.quad_mass)?, num(load_mass, "load_mass", d.load_mass)?);
        let (inertia, l) = (inertia_arg(inertia)?, num(cable_length, "cable_length", d.cable_length)?);
        let r = opt_vec3(offset, "offset", d.offset.into())?;
        let inner = Params::new(m_q, m_l, inertia, l, r, num(gravity, "gravity", d.gravity)?)?;
        Ok(PyParams { inner })
    }

    /// Table II of the paper: m_Q = 0.5 kg, m_L = 0.087 kg, J = diag(2.32, 2.32, 0.4)e-3 kg m²,
    /// L = 1 m, r = (0.05, 0.05, -0.05) m (body), g = 9.81 m/s².
    #[classmethod]
    fn paper<'py>(cls: &Bound<'py, PyType>) -> PyResult<Any<'py>> {
        Ok(cls.call0()?)
    }

    /// Builds parameters from a dict with the constructor's keys; unknown keys are refused.
    #[classmethod]
    fn from_dict<'py>(cls: &Bound<'py, PyType>, d: &Any<'py>) -> PyResult<Any<'py>> {
        value::from_dict(cls, d, &KEYS)
    }

    /// The parameters as a plain dict (floats and lists), the inverse of `from_dict`.
    /// A diagonal inertia is written as its 3 principal moments.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = &self.inner;
        let j = match is_diagonal(&p.inertia) {
            true => value::plain(py, p.inertia.diagonal().as_slice().to_vec())?,
            false => value::plain(py, rows3(&p.inertia))?,
        };
        let (m_q, m_l, l, r, g) = (p.quad_mass, p.load_mass, p.cable_length, p.offset.as_slice().to_vec(), p.gravity);
        let values = [value::plain(py, m_q)?, value::plain(py, m_l)?, j, value::plain(py, l)?, value::plain(py, r)?, value::plain(py, g)?];
        value::dict_of(py, KEYS.into_iter().zip(values))
    }

    /// A copy with some fields changed: `p.replace(offset=(0, 0, -0.05))`.
    #[pyo3(signature = (**changes))]
    fn replace<'py>(slf: &Bound<'py, Self>, changes: Option<&Bound<'py, PyDict>>) -> PyResult<Any<'py>> {
        value::replace(slf.as_any(), slf.get().to_dict(slf.py())?, changes, &KEYS)
    }

    /// Quadrotor mass m_Q, kg.
    #[getter]
    fn quad_mass(&self) -> f64 {
        self.inner.quad_mass
    }
    /// Load mass m_L, kg.
    #[getter]
    fn load_mass(&self) -> f64 {
        self.inner.load_mass
    }
    /// Quadrotor inertia J about its CoM, kg m², body frame, as a (3, 3) array.
    #[getter]
    fn inertia<'py>(&self, py: Python<'py>) -> PyResult<Arr2<'py>> {
        Ok(PyArray2::from_vec2(py, &rows3(&self.inner.inertia))?)
    }
    /// Cable length L, m.
    #[getter]
    fn cable_length(&self) -> f64 {
        self.inner.cable_length
    }
    /// Offset r from the quadrotor CoM to the suspension point, m, body frame, (3,).
    #[getter]
    fn offset<'py>(&self, py: Python<'py>) -> Arr1<'py> {
        PyArray1::from_slice(py, self.inner.offset.as_slice())
    }
    /// Gravitational acceleration g, m/s² (gravity is -g e3).
    #[getter]
    fn gravity(&self) -> f64 {
        self.inner.gravity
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

    fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
        value::repr(slf.as_any(), &slf.get().to_dict(slf.py())?, &[])
    }

    fn __eq__(&self, other: &Any) -> bool {
        other.cast::<PyParams>().map(|o| o.get().inner == self.inner).unwrap_or(false)
    }

    fn __hash__(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        let p = &self.inner;
        for x in p.inertia.iter().chain(p.offset.iter()).chain(&[p.quad_mass, p.load_mass, p.cable_length, p.gravity]) {
            x.to_bits().hash(&mut h);
        }
        h.finish()
    }

    /// Pickling (multiprocessing, Dask) and `copy` go through the constructor.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyType>, Bound<'py, PyTuple>)> {
        value::reduce(slf.as_any(), &slf.get().to_dict(slf.py())?)
    }
}

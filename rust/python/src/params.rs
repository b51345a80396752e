//! `offsetquad.Params`: the validated physical parameters as an immutable Python class.

use super::convert::{self, array, float};
use crate::errors::PyResult;
use nalgebra::{Matrix3, Vector3};
use numpy::{PyArray1, PyArray2};
use offsetquad::params::Params;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple, PyType};

use offsetquad::params::KEYS as FIELDS;

/// Physical parameters (SI units; frames as in the paper).
#[pyclass(frozen, subclass, name = "Params", module = "offsetquad._core")]
pub struct PyParams {
    pub inner: Params,
    /// True when the inertia was given (and is) diagonal: `to_dict` then writes 3 moments.
    principal: bool,
}

fn inertia_arg(obj: Option<&Bound<'_, PyAny>>) -> PyResult<(Matrix3<f64>, bool)> {
    let Some(obj) = obj else {
        return Ok((Params::paper().inertia, true));
    };
    let a = array(obj, "inertia")?;
    let d = a.data();
    match a.shape.as_slice() {
        [3] => Ok((Matrix3::from_diagonal(&Vector3::new(d[0], d[1], d[2])), true)),
        [3, 3] => {
            let m = Matrix3::from_row_slice(&d);
            let diag = (0..3).all(|i| (0..3).all(|j| i == j || m[(i, j)] == 0.0));
            Ok((m, diag))
        }
        s => Err(crate::errors::value_error(format!(
            "inertia must be 3 principal moments or a 3x3 symmetric positive-definite matrix, got shape {}",
            convert::shape_str(s)
        ))),
    }
}

impl PyParams {
    pub fn wrap(inner: Params) -> Self {
        let m = inner.inertia;
        let principal = (0..3).all(|i| (0..3).all(|j| i == j || m[(i, j)] == 0.0));
        PyParams { inner, principal }
    }
}

#[pymethods]
impl PyParams {
    #[new]
    #[pyo3(signature = (quad_mass=None, load_mass=None, inertia=None, cable_length=None, offset=None, gravity=None))]
    fn new(
        quad_mass: Option<&Bound<'_, PyAny>>,
        load_mass: Option<&Bound<'_, PyAny>>,
        inertia: Option<&Bound<'_, PyAny>>,
        cable_length: Option<&Bound<'_, PyAny>>,
        offset: Option<&Bound<'_, PyAny>>,
        gravity: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let d = Params::paper();
        let num = |o: Option<&Bound<'_, PyAny>>, name: &str, default: f64| o.map_or(Ok(default), |x| float(x, name));
        let (j, principal) = inertia_arg(inertia)?;
        let r = match offset {
            None => d.offset,
            Some(o) => Vector3::from(super::convert::vec3(o, "offset")?),
        };
        let inner = Params::new(
            num(quad_mass, "quad_mass", d.quad_mass)?,
            num(load_mass, "load_mass", d.load_mass)?,
            j,
            num(cable_length, "cable_length", d.cable_length)?,
            r,
            num(gravity, "gravity", d.gravity)?,
        )?;
        Ok(PyParams { inner, principal })
    }

    /// Table II of the paper: m_Q = 0.5 kg, m_L = 0.087 kg, J = diag(2.32, 2.32, 0.4)e-3 kg m²,
    /// L = 1 m, r = (0.05, 0.05, -0.05) m (body), g = 9.81 m/s².
    #[classmethod]
    fn paper<'py>(cls: &Bound<'py, PyType>) -> PyResult<Bound<'py, PyAny>> {
        Ok(cls.call0()?)
    }

    /// Builds parameters from a dict with the constructor's keys; unknown keys are refused.
    #[classmethod]
    fn from_dict<'py>(cls: &Bound<'py, PyType>, d: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let d = d.cast::<PyDict>().map_err(|_| crate::errors::type_error("Params.from_dict expects a dict"))?;
        for k in d.keys() {
            let key: String = k.extract().map_err(|_| crate::errors::type_error(format!("Params keys must be strings, got {k}")))?;
            if !FIELDS.contains(&key.as_str()) {
                return Err(crate::errors::value_error(format!("unknown Params key '{key}'; expected one of {}", FIELDS.join(", "))));
            }
        }
        Ok(cls.call((), Some(d))?)
    }

    /// The parameters as a plain dict (floats and lists), the inverse of `from_dict`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = &self.inner;
        let d = PyDict::new(py);
        d.set_item("quad_mass", p.quad_mass)?;
        d.set_item("load_mass", p.load_mass)?;
        if self.principal {
            d.set_item("inertia", PyList::new(py, [p.inertia[(0, 0)], p.inertia[(1, 1)], p.inertia[(2, 2)]])?)?;
        } else {
            let rows: Vec<Vec<f64>> = (0..3).map(|i| (0..3).map(|j| p.inertia[(i, j)]).collect()).collect();
            d.set_item("inertia", rows)?;
        }
        d.set_item("cable_length", p.cable_length)?;
        d.set_item("offset", PyList::new(py, p.offset.iter().copied())?)?;
        d.set_item("gravity", p.gravity)?;
        Ok(d)
    }

    /// A copy with some fields changed: `p.replace(offset=(0, 0, -0.05))`.
    #[pyo3(signature = (**changes))]
    fn replace<'py>(slf: &Bound<'py, Self>, changes: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyAny>> {
        let d = slf.get().to_dict(slf.py())?;
        if let Some(c) = changes {
            d.update(c.as_mapping())?;
        }
        Self::from_dict(&slf.get_type(), d.as_any())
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
    fn inertia<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let m = self.inner.inertia;
        let rows: Vec<Vec<f64>> = (0..3).map(|i| (0..3).map(|j| m[(i, j)]).collect()).collect();
        PyArray2::from_vec2(py, &rows).expect("3x3")
    }
    /// Cable length L, m.
    #[getter]
    fn cable_length(&self) -> f64 {
        self.inner.cable_length
    }
    /// Offset r from the quadrotor CoM to the suspension point, m, body frame, (3,).
    #[getter]
    fn offset<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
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
    fn hover_input<'py>(&self, py: Python<'py>) -> (f64, Bound<'py, PyArray1<f64>>) {
        let (f, m) = self.inner.hover_input();
        (f, PyArray1::from_slice(py, m.as_slice()))
    }

    fn __repr__(&self) -> String {
        let p = &self.inner;
        let j = if self.principal {
            format!("({}, {}, {})", p.inertia[(0, 0)], p.inertia[(1, 1)], p.inertia[(2, 2)])
        } else {
            format!("{:?}", (0..3).map(|i| (0..3).map(|k| p.inertia[(i, k)]).collect::<Vec<_>>()).collect::<Vec<_>>())
        };
        format!(
            "Params(quad_mass={}, load_mass={}, inertia={j}, cable_length={}, offset=({}, {}, {}), gravity={})",
            p.quad_mass, p.load_mass, p.cable_length, p.offset.x, p.offset.y, p.offset.z, p.gravity
        )
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PyParams>().map(|o| o.get().inner == self.inner).unwrap_or(false)
    }

    fn __hash__(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        for x in self.inner.inertia.iter().chain(self.inner.offset.iter()) {
            x.to_bits().hash(&mut h);
        }
        for x in [self.inner.quad_mass, self.inner.load_mass, self.inner.cable_length, self.inner.gravity] {
            x.to_bits().hash(&mut h);
        }
        h.finish()
    }

    /// Pickling (multiprocessing, Dask) goes through `from_dict`.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let f = slf.get_type().getattr("from_dict")?;
        Ok((f, PyTuple::new(py, [slf.get().to_dict(py)?])?))
    }
}

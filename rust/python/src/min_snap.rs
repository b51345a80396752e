//! Python classes and methods for waypoint trajectories (`MinSnap`) and for starting on the
//! reference (`Controller.reference_state`): conversion only, the work is in the core
//! (`offsetquad::min_snap`, `GeometricController::reference_state`).

use super::convert::{float, rows3, vector, Any, Opt};
use super::trajectory::{shared_base, PyTrajectory};
use super::value::{plain, Ctor};
use crate::errors::PyResult;
use nalgebra::Vector3;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use offsetquad::min_snap::{MinSnap, ORDERS};
use pyo3::prelude::*;
use std::sync::Arc;

/// Reads the optional `order` (an int in the core's `ORDERS`; default 4).
/// Reads `points` as an (N, 3) array of waypoints (m, world); `(0,)` is left to the core.
fn points_arg(obj: &Any) -> PyResult<Vec<Vector3<f64>>> {
    rows3(obj, "points", 'N')
}

fn order_arg(obj: Opt) -> PyResult<usize> {
    let (lo, hi) = (*ORDERS.start() as i64, *ORDERS.end() as i64);
    obj.map_or(Ok(4), |o| Ok(super::convert::int(o, "order", lo, hi)? as usize))
}

#[doc = pydoc!(MinSnap)]
#[pyclass(frozen, extends = PyTrajectory, name = "MinSnap", module = "offsetquad._core")]
pub struct PyMinSnap {
    inner: Arc<MinSnap>,
}

impl PyMinSnap {
    /// The class instance; it pickles as `MinSnap(points, times, rest, order)` (also when made by `through`).
    fn init(py: Python<'_>, m: MinSnap) -> PyResult<PyClassInitializer<Self>> {
        let points: Vec<[f64; 3]> = m.points().iter().map(|p| [p.x, p.y, p.z]).collect();
        let (times, rest, order) = (m.times().to_vec(), m.rest(), m.order());
        let args = [("points", plain(py, points)?), ("times", plain(py, times)?), ("rest", plain(py, rest)?), ("order", plain(py, order)?)];
        let ctor = Ctor::new(py, args)?;
        let inner = Arc::new(m);
        Ok(shared_base(inner.clone(), ctor).add_subclass(PyMinSnap { inner }))
    }

    fn wrap(py: Python<'_>, m: MinSnap) -> PyResult<Py<PyMinSnap>> {
        Ok(Py::new(py, Self::init(py, m)?)?)
    }
}

#[pymethods]
impl PyMinSnap {
    #[new]
    #[pyo3(signature = (points, times, rest=None, order=None), text_signature = "(points, times, rest=True, order=None)")]
    fn new(py: Python<'_>, points: &Any, times: &Any, rest: Opt, order: Opt) -> PyResult<PyClassInitializer<Self>> {
        let rest = rest.map_or(Ok(true), |r| super::convert::boolean(r, "rest"))?;
        Self::init(py, MinSnap::with_order(points_arg(points)?, vector(times, "times")?, rest, order_arg(order)?)?)
    }

    #[doc = pydoc!(MinSnap.through)]
    #[staticmethod]
    #[pyo3(signature = (points, max_speed, max_acceleration, order=None))]
    fn through(py: Python<'_>, points: &Any, max_speed: &Any, max_acceleration: &Any, order: Opt) -> PyResult<Py<PyMinSnap>> {
        let (v, a) = (float(max_speed, "max_speed")?, float(max_acceleration, "max_acceleration")?);
        Self::wrap(py, MinSnap::through_order(points_arg(points)?, v, a, order_arg(order)?)?)
    }

    #[doc = pydoc!(MinSnap.bound)]
    fn bound(&self, order: &Any) -> PyResult<f64> {
        let k = super::convert::int(order, "order", 1, 2 * self.inner.order() as i64 - 1)?;
        Ok(self.inner.bound(k as usize))
    }

    #[doc = pydoc!(MinSnap.order)]
    #[getter]
    fn order(&self) -> usize {
        self.inner.order()
    }

    #[doc = pydoc!(MinSnap.duration)]
    #[getter]
    fn duration(&self) -> f64 {
        self.inner.duration()
    }

    #[doc = pydoc!(MinSnap.times)]
    #[getter]
    fn times<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.times())
    }

    #[doc = pydoc!(MinSnap.points)]
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let flat: Vec<f64> = self.inner.points().iter().flat_map(|p| p.iter().copied()).collect();
        Ok(PyArray1::from_vec(py, flat).reshape([self.inner.points().len(), 3])?)
    }

    #[doc = pydoc!(MinSnap.rest)]
    #[getter]
    fn rest(&self) -> bool {
        self.inner.rest()
    }

    fn __repr__(&self) -> String {
        self.inner.describe()
    }
}

//! Python classes of the desired load trajectories (eq. 41 and the others), and Python
//! objects used as trajectories.

use crate::convert::{array, float, opt_vec3, rows3, vec3, Any, Arr1, Arr2, Opt};
use crate::errors::{type_error, PyResult};
use crate::value::{plain, Ctor};
use nalgebra::Vector3;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use offsetquad::callback::{self, Callback, ErrorSlot};
use offsetquad::fourier::Fourier;
use offsetquad::present::{self, LISSAJOUS_FIELDS};
use offsetquad::trajectory::{Circle, Hover, Trajectory};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyTuple, PyType};
use pyo3::{PyTraverseError, PyVisit};
use std::sync::{Arc, Mutex};

/// Where a Python callback leaves the exception it raised inside a Rust call.
pub type Slot = ErrorSlot<PyErr>;

/// A Python object that core code calls back (a trajectory, a reference), in a cell that
/// the owning controller's garbage-collector support visits and empties (`__traverse__`,
/// `__clear__`), so that a cycle through it (an object holding its own controller) is freed.
#[derive(Clone)]
pub struct Held(Arc<Mutex<Option<Py<PyAny>>>>);

impl Held {
    pub fn new(obj: &Any) -> Self {
        Held(Arc::new(Mutex::new(Some(obj.clone().unbind()))))
    }

    /// The object (a RuntimeError once the garbage collector has cleared it).
    pub fn get<'py>(&self, py: Python<'py>) -> PyResult<Any<'py>> {
        let obj = self.0.lock().unwrap_or_else(|p| p.into_inner()).as_ref().map(|o| o.clone_ref(py));
        obj.map(|o| o.into_bound(py))
            .ok_or_else(|| crate::errors::Fail(PyRuntimeError::new_err("the callback was cleared (garbage collection)")))
    }

    /// Visits the object for the garbage collector (skipped while another thread holds the cell).
    pub fn visit(&self, visit: &PyVisit<'_>) -> Result<(), PyTraverseError> {
        match self.0.try_lock().ok().as_deref() {
            Some(Some(obj)) => visit.call(obj),
            _ => Ok(()),
        }
    }

    /// Drops the object (`__clear__`).
    pub fn clear(&self) {
        drop(self.0.lock().unwrap_or_else(|p| p.into_inner()).take());
    }
}

pub fn v3py<'py>(py: Python<'py>, v: &Vector3<f64>) -> Arr1<'py> {
    crate::convert::small_array(py, &[v.x, v.y, v.z])
}

/// Reads a time `t` (s): a real number (the conversion layer), finite.
pub fn finite_time(t: &Any) -> PyResult<f64> {
    Ok(callback::check_time(float(t, "t")?)?)
}

#[doc = pydoc!(Trajectory)]
#[pyclass(frozen, subclass, name = "Trajectory", module = "offsetquad._core")]
pub struct PyTrajectory {
    pub inner: Arc<dyn Trajectory>,
    ctor: Ctor,
}

/// The base part of a native trajectory built from the arguments `ctor`.
fn base(inner: impl Trajectory + 'static, ctor: Ctor) -> PyClassInitializer<PyTrajectory> {
    shared_base(Arc::new(inner), ctor)
}

/// The base part of a native trajectory whose subclass keeps the same `Arc`.
pub(crate) fn shared_base(inner: Arc<dyn Trajectory>, ctor: Ctor) -> PyClassInitializer<PyTrajectory> {
    PyClassInitializer::from(PyTrajectory { inner, ctor })
}

#[pymethods]
impl PyTrajectory {
    #[doc = pydoc!(Trajectory.derivatives)]
    fn derivatives<'py>(&self, py: Python<'py>, t: &Any) -> PyResult<Arr2<'py>> {
        let d = callback::derivatives(&*self.inner, float(t, "t")?)?;
        Ok(PyArray2::from_vec2(py, &d.iter().map(|v| v.as_slice().to_vec()).collect::<Vec<_>>())?)
    }

    #[doc = pydoc!(Trajectory.position)]
    fn position<'py>(&self, py: Python<'py>, t: &Any) -> PyResult<Any<'py>> {
        if !crate::convert::is_array_like(t) {
            return Ok(v3py(py, &callback::position(&*self.inner, float(t, "t")?)?).into_any());
        }
        // One position per time, in the times' shape: `t.shape + (3,)`.
        let t = array(t, "t")?;
        let shape = [t.shape.as_slice(), &[3]].concat();
        Ok(PyArray1::from_vec(py, callback::positions(&*self.inner, &t.data())?).reshape(shape)?.into_any())
    }

    #[doc = pydoc!(Trajectory.period)]
    #[getter]
    fn period(&self) -> Option<f64> {
        self.inner.period()
    }

    #[doc = pydoc!(Trajectory.yaw_direction)]
    fn yaw_direction<'py>(&self, py: Python<'py>, t: &Any) -> PyResult<Arr1<'py>> {
        Ok(v3py(py, &self.inner.yaw_direction(finite_time(t)?)))
    }

    fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
        slf.get().ctor.repr(slf.as_any())
    }

    /// Equal: the same class built from equal arguments.
    fn __eq__(slf: &Bound<'_, Self>, other: &Any) -> PyResult<bool> {
        match other.cast::<PyTrajectory>() {
            Ok(o) if o.get_type().is(slf.get_type()) => Ok(slf.get().ctor.args(slf.py()).eq(o.get().ctor.args(slf.py()))?),
            _ => Ok(false),
        }
    }

    /// The hash of the arguments' repr (equal trajectories hash equal).
    fn __hash__(slf: &Bound<'_, Self>) -> PyResult<isize> {
        Ok(slf.get().ctor.args(slf.py()).repr()?.hash()?)
    }

    #[doc = pydoc!(Trajectory.__reduce__)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyType>, Bound<'py, PyTuple>)> {
        slf.get().ctor.reduce(slf.as_any())
    }
}

#[doc = pydoc!(Circle)]
#[pyclass(frozen, get_all, extends = PyTrajectory, name = "Circle", module = "offsetquad._core")]
pub struct PyCircle {
    #[doc = pydoc!(Circle.radius)]
    radius: f64,
    #[doc = pydoc!(Circle.frequency)]
    frequency: f64,
    #[doc = pydoc!(Circle.height)]
    height: f64,
}

#[pymethods]
impl PyCircle {
    #[new]
    #[pyo3(signature = (radius=None, frequency=None, height=None))]
    fn new(py: Python<'_>, radius: Opt, frequency: Opt, height: Opt) -> PyResult<PyClassInitializer<Self>> {
        let mut given = [None; 3];
        for (g, (o, (name, _))) in given.iter_mut().zip([radius, frequency, height].into_iter().zip(Circle::FIELDS)) {
            *g = o.map(|x| float(x, name)).transpose()?;
        }
        let c = Circle::given(given)?;
        let (radius, frequency, height) = (c.radius, c.frequency, c.center.z);
        let ctor = Ctor::new(py, [("radius", plain(py, radius)?), ("frequency", plain(py, frequency)?), ("height", plain(py, height)?)])?;
        Ok(base(c, ctor).add_subclass(PyCircle { radius, frequency, height }))
    }
}

#[doc = pydoc!(Hover)]
#[pyclass(frozen, extends = PyTrajectory, name = "Hover", module = "offsetquad._core")]
pub struct PyHover {
    point: Vector3<f64>,
}

#[pymethods]
impl PyHover {
    #[new]
    #[pyo3(signature = (point=None))]
    fn new(py: Python<'_>, point: Opt) -> PyResult<PyClassInitializer<Self>> {
        let h = Hover::checked(opt_vec3(point, "point", [0.0; 3])?)?;
        let ctor = Ctor::new(py, [("point", plain(py, h.point.as_slice().to_vec())?)])?;
        Ok(base(h, ctor).add_subclass(PyHover { point: h.point }))
    }

    #[doc = pydoc!(Hover.point)]
    #[getter]
    fn point<'py>(&self, py: Python<'py>) -> Arr1<'py> {
        v3py(py, &self.point)
    }
}

#[doc = pydoc!(Lissajous)]
#[pyclass(frozen, extends = PyTrajectory, name = "Lissajous", module = "offsetquad._core")]
pub struct PyLissajous {}

#[pymethods]
impl PyLissajous {
    #[new]
    #[pyo3(signature = (center=None, amplitude=None, frequency=None, phase=None))]
    fn new(py: Python<'_>, center: Opt, amplitude: Opt, frequency: Opt, phase: Opt) -> PyResult<PyClassInitializer<Self>> {
        let mut given = [None; 4];
        for (g, (o, (name, _))) in given.iter_mut().zip([center, amplitude, frequency, phase].into_iter().zip(LISSAJOUS_FIELDS)) {
            *g = crate::convert::given(o).map(|x| vec3(x, name).map(Vector3::from)).transpose()?;
        }
        let l = present::lissajous(given)?;
        let v = |x: &Vector3<f64>| plain(py, x.as_slice().to_vec());
        let ctor = Ctor::new(
            py,
            [("center", v(&l.center)?), ("amplitude", v(&l.amplitude)?), ("frequency", v(&l.frequency)?), ("phase", v(&l.phase)?)],
        )?;
        Ok(base(l, ctor).add_subclass(PyLissajous {}))
    }
}

#[doc = pydoc!(Fourier)]
#[pyclass(frozen, extends = PyTrajectory, name = "Fourier", module = "offsetquad._core")]
pub struct PyFourier {
    #[doc = pydoc!(Fourier.harmonics)]
    #[pyo3(get)]
    harmonics: usize,
}

#[pymethods]
impl PyFourier {
    #[new]
    fn new(py: Python<'_>, period: &Any, mean: &Any, cos: &Any, sin: &Any) -> PyResult<PyClassInitializer<Self>> {
        let (period, mean) = (float(period, "period")?, Vector3::from(vec3(mean, "mean")?));
        let (c, s) = (rows3(cos, "cos", 'K')?, rows3(sin, "sin", 'K')?);
        let rows = |r: &[Vector3<f64>]| plain(py, r.iter().map(|v| v.as_slice().to_vec()).collect::<Vec<_>>());
        let args = [("period", plain(py, period)?), ("mean", plain(py, mean.as_slice().to_vec())?), ("cos", rows(&c)?), ("sin", rows(&s)?)];
        let f = Fourier::new(period, mean, c, s)?;
        let harmonics = f.harmonics();
        let ctor = Ctor::new(py, args)?.show(py, &["period"], [("harmonics", plain(py, harmonics)?)])?;
        Ok(base(f, ctor).add_subclass(PyFourier { harmonics }))
    }
}

/// A trajectory defined in Python: any object with `derivatives(t)` returning a (7, 3)
/// array (x_L^d and its derivatives to order 6), or a callable `f(t)` doing the same, called
/// at `t`. Wrapped in the core's [`Callback`] with its `period` and rest interval as read once
/// (`crate::finite`); a Python exception inside is kept in its slot and re-raised once the
/// Rust caller returns.
fn call_back(o: &Any, t: f64) -> PyResult<[Vector3<f64>; 7]> {
    let r = if o.hasattr("derivatives")? { o.call_method1("derivatives", (t,))? } else { o.call1((t,))? };
    let a = array(&r, "trajectory.derivatives(t)")?;
    Ok(callback::derivative_rows(&a.shape, &a.data())?)
}

/// A trajectory argument: a native one, or a Python one with the slot of its exceptions and
/// its object's cell.
pub fn trajectory_arg(obj: &Any) -> PyResult<(Arc<dyn Trajectory>, Option<(Slot, Held)>)> {
    if let Ok(t) = obj.cast::<PyTrajectory>() {
        return Ok((t.get().inner.clone(), None));
    }
    if obj.hasattr("derivatives")? && !obj.getattr("derivatives")?.is_callable() {
        let d = obj.getattr("derivatives")?;
        return Err(type_error(format!(
            "trajectory.derivatives must be a method derivatives(t) -> (7, 3), got {} {}",
            crate::convert::type_name(&d),
            d.repr().map_or_else(|_| "?".to_string(), |r| r.to_string())
        )));
    }
    if obj.hasattr("derivatives")? || obj.is_callable() {
        let ((period, rest), held) = (crate::finite::claims(obj)?, Held::new(obj));
        let cell = held.clone();
        let eval = Box::new(move |t| Python::attach(|py| call_back(&cell.get(py)?, t)).map_err(|e| e.0));
        let (traj, error) = Callback::new(eval, period, rest);
        return Ok((Arc::new(traj), Some((error, held))));
    }
    Err(type_error(format!(
        "trajectory must be an offsetquad trajectory (Circle, Hover, Lissajous, Fourier, MinSnap) or an object with derivatives(t) -> (7, 3), got {}",
        crate::convert::type_name(obj)
    )))
}

/// The trajectory classes.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    add_classes!(m, PyTrajectory, PyCircle, PyHover, PyLissajous, PyFourier);
    Ok(())
}

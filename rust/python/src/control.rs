//! Python classes for gains, trajectories and controllers (Section IV of the paper).

use super::convert::{array, float, shape_str, vec3};
use super::params::PyParams;
use crate::errors::PyResult;
use nalgebra::{Matrix3, Vector3};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
pub use offsetquad::control::AnyController;
use offsetquad::control::{
    AttitudeReference, Controller, Gains, GeometricController, LoadAttitudeController, LoadAttitudeReference, QuadAttitudeController,
    TrackingErrors, W2,
};
use offsetquad::error::Error;
use offsetquad::flatness::FlatReference;
use offsetquad::state::{TautState, STATE_DIM};
use offsetquad::trajectory::{Circle, Hover, Lissajous, Trajectory};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple, PyType};
use std::sync::{Arc, Mutex};

pub(crate) fn v3py<'py>(py: Python<'py>, v: &Vector3<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

pub(crate) fn m3py<'py>(py: Python<'py>, m: &Matrix3<f64>) -> Bound<'py, PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = (0..3).map(|i| (0..3).map(|j| m[(i, j)]).collect()).collect();
    PyArray2::from_vec2(py, &rows).expect("3x3")
}

// ---------------------------------------------------------------- gains

/// Controller gains (control.md §5). All acceleration-level.
#[pyclass(frozen, name = "Gains", module = "offsetquad._core")]
pub struct PyGains {
    pub inner: Gains,
}

#[pymethods]
impl PyGains {
    #[new]
    #[pyo3(signature = (kx=None, kv=None, kq=None, kw=None, kR=None, kOmega=None, eps=None))]
    #[allow(non_snake_case)]
    fn new(
        kx: Option<&Bound<'_, PyAny>>,
        kv: Option<&Bound<'_, PyAny>>,
        kq: Option<&Bound<'_, PyAny>>,
        kw: Option<&Bound<'_, PyAny>>,
        kR: Option<&Bound<'_, PyAny>>,
        kOmega: Option<&Bound<'_, PyAny>>,
        eps: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let d = Gains::default();
        let num = |o: Option<&Bound<'_, PyAny>>, name: &str, dv: f64| o.map_or(Ok(dv), |x| float(x, name));
        let diag = |o: Option<&Bound<'_, PyAny>>, name: &str, dv: Vector3<f64>| -> PyResult<Vector3<f64>> {
            match o {
                None => Ok(dv),
                Some(x) if super::convert::is_array_like(x) => Ok(Vector3::from(vec3(x, name)?)),
                Some(x) => Ok(Vector3::repeat(float(x, name)?)),
            }
        };
        let g = Gains {
            kx: diag(kx, "kx", d.kx)?,
            kv: diag(kv, "kv", d.kv)?,
            kq: num(kq, "kq", d.kq)?,
            kw: num(kw, "kw", d.kw)?,
            k_r: num(kR, "kR", d.k_r)?,
            k_omega: num(kOmega, "kOmega", d.k_omega)?,
            eps: num(eps, "eps", d.eps)?,
        };
        Ok(PyGains { inner: g.validate()? })
    }

    /// Gains C1 of control.md §7 (4) for the exact variant: kq = 25, kw = 8, eps = 0.07.
    #[staticmethod]
    fn exact() -> Self {
        PyGains { inner: Gains::exact() }
    }

    /// The gains as a dict of plain floats and lists (the constructor's keywords).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let g = &self.inner;
        let d = PyDict::new(py);
        d.set_item("kx", g.kx.iter().copied().collect::<Vec<_>>())?;
        d.set_item("kv", g.kv.iter().copied().collect::<Vec<_>>())?;
        d.set_item("kq", g.kq)?;
        d.set_item("kw", g.kw)?;
        d.set_item("kR", g.k_r)?;
        d.set_item("kOmega", g.k_omega)?;
        d.set_item("eps", g.eps)?;
        Ok(d)
    }

    /// Builds gains from a dict with the constructor's keys; unknown keys are refused.
    #[classmethod]
    fn from_dict<'py>(cls: &Bound<'py, PyType>, d: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyAny>> {
        const KEYS: [&str; 7] = ["kx", "kv", "kq", "kw", "kR", "kOmega", "eps"];
        for k in d.keys() {
            let key: String = k.extract()?;
            if !KEYS.contains(&key.as_str()) {
                return Err(crate::errors::value_error(format!("unknown Gains key '{key}'; expected one of {}", KEYS.join(", "))));
            }
        }
        Ok(cls.call((), Some(d))?)
    }

    /// A copy with some gains changed.
    #[pyo3(signature = (**changes))]
    fn replace<'py>(slf: &Bound<'py, Self>, changes: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyAny>> {
        let d = slf.get().to_dict(slf.py())?;
        if let Some(c) = changes {
            d.update(c.as_mapping())?;
        }
        Self::from_dict(&slf.get_type(), &d)
    }

    #[getter]
    fn kx<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        v3py(py, &self.inner.kx)
    }
    #[getter]
    fn kv<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        v3py(py, &self.inner.kv)
    }
    #[getter]
    fn kq(&self) -> f64 {
        self.inner.kq
    }
    #[getter]
    fn kw(&self) -> f64 {
        self.inner.kw
    }
    #[getter]
    #[allow(non_snake_case)]
    fn kR(&self) -> f64 {
        self.inner.k_r
    }
    #[getter]
    #[allow(non_snake_case)]
    fn kOmega(&self) -> f64 {
        self.inner.k_omega
    }
    #[getter]
    fn eps(&self) -> f64 {
        self.inner.eps
    }

    fn __repr__(&self) -> String {
        let g = &self.inner;
        format!(
            "Gains(kx=({}, {}, {}), kv=({}, {}, {}), kq={}, kw={}, kR={}, kOmega={}, eps={})",
            g.kx.x, g.kx.y, g.kx.z, g.kv.x, g.kv.y, g.kv.z, g.kq, g.kw, g.k_r, g.k_omega, g.eps
        )
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PyGains>().map(|o| o.get().inner == self.inner).unwrap_or(false)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        Ok((slf.get_type().getattr("from_dict")?, PyTuple::new(py, [slf.get().to_dict(py)?])?))
    }
}

pub(crate) fn gains_arg(g: Option<&Bound<'_, PyAny>>) -> PyResult<Gains> {
    match g {
        None => Ok(Gains::default()),
        Some(g) if g.is_none() => Ok(Gains::default()),
        Some(g) => g.cast::<PyGains>().map(|g| g.get().inner).map_err(|_| {
            crate::errors::type_error(format!(
                "gains must be an offsetquad.Gains, got {}",
                g.get_type().name().map(|n| n.to_string()).unwrap_or_default()
            ))
        }),
    }
}

/// Reads a time `t` (s): a real number (the conversion layer), finite.
pub(crate) fn finite_time(t: &Bound<'_, PyAny>) -> PyResult<f64> {
    let t = float(t, "t")?;
    if t.is_finite() {
        Ok(t)
    } else {
        Err(Error::invalid("t", t, "finite (s)").into())
    }
}

/// Refuses a trajectory value that is not finite (a time so large that `ω t` overflows).
fn finite_trajectory(t: f64, d: &[Vector3<f64>]) -> PyResult<()> {
    if d.iter().all(|v| v.iter().all(|x| x.is_finite())) {
        Ok(())
    } else {
        Err(Error::invalid("t", t, "a time at which the trajectory is finite (|t| too large?)").into())
    }
}

// ---------------------------------------------------------------- trajectories

/// A desired load trajectory x_L^d(t) (world frame, m) with its derivatives up to order 6.
#[pyclass(frozen, subclass, name = "Trajectory", module = "offsetquad._core")]
pub struct PyTrajectory {
    pub inner: Arc<dyn Trajectory>,
}

#[pymethods]
impl PyTrajectory {
    /// The derivatives of x_L^d at t (s) as a (7, 3) array: row k is d^k x / dt^k (m/s^k).
    fn derivatives<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let t = finite_time(t)?;
        let d = self.inner.derivatives(t);
        finite_trajectory(t, &d)?;
        let rows: Vec<Vec<f64>> = d.iter().map(|v| v.iter().copied().collect()).collect();
        Ok(PyArray2::from_vec2(py, &rows)?)
    }

    /// x_L^d(t), m, world. Also accepts an array of times and returns (n, 3).
    fn position<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        if !super::convert::is_array_like(t) {
            let t = finite_time(t)?;
            let d = self.inner.derivatives(t);
            finite_trajectory(t, &d[..1])?;
            return Ok(v3py(py, &d[0]).into_any());
        }
        let ts = array(t, "t")?;
        let ts = ts.data();
        offsetquad::error::check_finite("t", &ts)?;
        let mut out = offsetquad::alloc::try_with_capacity(&format!("the output for t of shape ({}, 3)", ts.len()), 3 * ts.len())?;
        for &ti in ts.iter() {
            let d = self.inner.derivatives(ti);
            finite_trajectory(ti, &d[..1])?;
            out.extend_from_slice(d[0].as_slice());
        }
        let n = out.len() / 3;
        Ok(PyArray1::from_vec(py, out).reshape([n, 3])?.into_any())
    }

    /// The period (s) if the trajectory is periodic, else None.
    #[getter]
    fn period(&self) -> Option<f64> {
        self.inner.period()
    }

    /// The heading b1d(t) (world, unit) used for the quadrotor yaw; e1 by default.
    fn yaw_direction<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(v3py(py, &self.inner.yaw_direction(finite_time(t)?)))
    }
}

/// The circle of eq. 41: x = [A(1 - cos 2πft), A sin 2πft, height] (starts at (0, 0, height)).
#[pyclass(frozen, extends = PyTrajectory, name = "Circle", module = "offsetquad._core")]
pub struct PyCircle {
    radius: f64,
    frequency: f64,
    height: f64,
}

#[pymethods]
impl PyCircle {
    #[new]
    #[pyo3(signature = (radius=None, frequency=None, height=None))]
    fn new(
        radius: Option<&Bound<'_, PyAny>>,
        frequency: Option<&Bound<'_, PyAny>>,
        height: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let num = |o: Option<&Bound<'_, PyAny>>, name: &str, d: f64| o.map_or(Ok(d), |x| float(x, name));
        let radius = num(radius, "radius", 3.0)?;
        let frequency = num(frequency, "frequency", 0.3)?;
        let height = num(height, "height", 0.0)?;
        let c = Circle::checked(radius, frequency, height)?;
        Ok(PyClassInitializer::from(PyTrajectory { inner: Arc::new(c) }).add_subclass(PyCircle { radius, frequency, height }))
    }
    #[getter]
    fn radius(&self) -> f64 {
        self.radius
    }
    #[getter]
    fn frequency(&self) -> f64 {
        self.frequency
    }
    #[getter]
    fn height(&self) -> f64 {
        self.height
    }
    fn __repr__(&self) -> String {
        format!("Circle(radius={}, frequency={}, height={})", self.radius, self.frequency, self.height)
    }
}

/// Holding the load still at `point` (m, world).
#[pyclass(frozen, extends = PyTrajectory, name = "Hover", module = "offsetquad._core")]
pub struct PyHover {
    point: Vector3<f64>,
}

#[pymethods]
impl PyHover {
    #[new]
    #[pyo3(signature = (point=None))]
    fn new(point: Option<&Bound<'_, PyAny>>) -> PyResult<PyClassInitializer<Self>> {
        let point = match point {
            Some(p) => Vector3::from(vec3(p, "point")?),
            None => Vector3::zeros(),
        };
        offsetquad::error::check_finite("point", point.as_slice())?;
        Ok(PyClassInitializer::from(PyTrajectory { inner: Arc::new(Hover { point }) }).add_subclass(PyHover { point }))
    }
    #[getter]
    fn point<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        v3py(py, &self.point)
    }
    fn __repr__(&self) -> String {
        format!("Hover(({}, {}, {}))", self.point.x, self.point.y, self.point.z)
    }
}

/// x = center + amplitude ∘ sin(2π frequency t + phase), per axis (m, Hz, rad).
#[pyclass(frozen, extends = PyTrajectory, name = "Lissajous", module = "offsetquad._core")]
pub struct PyLissajous {}

#[pymethods]
impl PyLissajous {
    #[new]
    #[pyo3(signature = (center=None, amplitude=None, frequency=None, phase=None))]
    fn new(
        center: Option<&Bound<'_, PyAny>>,
        amplitude: Option<&Bound<'_, PyAny>>,
        frequency: Option<&Bound<'_, PyAny>>,
        phase: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let get = |o: Option<&Bound<'_, PyAny>>, name: &str, d: [f64; 3]| -> PyResult<Vector3<f64>> {
            let v = Vector3::from(o.map_or(Ok(d), |x| vec3(x, name))?);
            offsetquad::error::check_finite(name, v.as_slice())?;
            Ok(v)
        };
        let l = Lissajous {
            center: get(center, "center", [0.0; 3])?,
            amplitude: get(amplitude, "amplitude", [2.0, 1.0, 0.0])?,
            frequency: get(frequency, "frequency", [0.2, 0.4, 0.0])?,
            phase: get(phase, "phase", [0.0; 3])?,
        };
        Ok(PyClassInitializer::from(PyTrajectory { inner: Arc::new(l) }).add_subclass(PyLissajous {}))
    }
}

/// A periodic trajectory from its Fourier series: x = mean + Σ_k cos[k-1] cos(kωt) +
/// sin[k-1] sin(kωt), ω = 2π/period (m, s). Exact derivatives; works with the exact variant.
#[pyclass(frozen, extends = PyTrajectory, name = "Fourier", module = "offsetquad._core")]
pub struct PyFourier {
    harmonics: usize,
    period: f64,
}

#[pymethods]
impl PyFourier {
    #[new]
    #[pyo3(signature = (period, mean, cos, sin))]
    fn new(
        period: &Bound<'_, PyAny>,
        mean: &Bound<'_, PyAny>,
        cos: &Bound<'_, PyAny>,
        sin: &Bound<'_, PyAny>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let period = float(period, "period")?;
        let rows = |obj: &Bound<'_, PyAny>, name: &str| -> PyResult<Vec<Vector3<f64>>> {
            let a = array(obj, name)?;
            match a.shape.as_slice() {
                [_, 3] | [0] => Ok(a.data().chunks(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect()),
                s => Err(crate::errors::value_error(format!("{name} must have shape (K, 3), got shape {}", shape_str(s)))),
            }
        };
        let f = offsetquad::fourier::Fourier::new(period, Vector3::from(vec3(mean, "mean")?), rows(cos, "cos")?, rows(sin, "sin")?)?;
        let harmonics = f.harmonics();
        Ok(PyClassInitializer::from(PyTrajectory { inner: Arc::new(f) }).add_subclass(PyFourier { harmonics, period }))
    }
    /// Number of harmonics K.
    #[getter]
    fn harmonics(&self) -> usize {
        self.harmonics
    }
    fn __repr__(&self) -> String {
        format!("Fourier(period={}, harmonics={})", self.period, self.harmonics)
    }
}

/// A trajectory defined in Python: any object with `derivatives(t)` returning a (7, 3)
/// array (x_L^d and its derivatives to order 6), or a callable `f(t)` doing the same.
/// A Python exception inside is kept and re-raised once the Rust caller returns.
pub struct PyCallbackTrajectory {
    obj: Py<PyAny>,
    pub error: Arc<Mutex<Option<PyErr>>>,
}

impl PyCallbackTrajectory {
    fn call(&self, t: f64) -> PyResult<[Vector3<f64>; 7]> {
        Python::attach(|py| {
            let o = self.obj.bind(py);
            let r = if o.hasattr("derivatives")? { o.call_method1("derivatives", (t,))? } else { o.call1((t,))? };
            let a = array(&r, "trajectory.derivatives(t)")?;
            if a.shape != [7, 3] {
                return Err(crate::errors::value_error(format!(
                    "trajectory.derivatives(t) must return shape (7, 3) (x_L^d and its derivatives to order 6), got shape {}",
                    shape_str(&a.shape)
                )));
            }
            let d = a.data();
            Ok(core::array::from_fn(|k| Vector3::new(d[3 * k], d[3 * k + 1], d[3 * k + 2])))
        })
    }
}

impl Trajectory for PyCallbackTrajectory {
    /// A Python trajectory is evaluated on the caller's thread only (never tabulated on
    /// worker threads while the caller may hold the GIL).
    fn parallel_safe(&self) -> bool {
        false
    }

    /// The object's `period` attribute (s), if it has one: needed by the exact variant.
    fn period(&self) -> Option<f64> {
        Python::attach(|py| {
            let o = self.obj.bind(py);
            let v = o.getattr("period").ok()?;
            let v = if v.is_callable() { v.call0().ok()? } else { v };
            float(&v, "trajectory.period").ok().filter(|p| p.is_finite() && *p > 0.0)
        })
    }

    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        match self.call(t) {
            Ok(d) => d,
            Err(e) => {
                let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
                if slot.is_none() {
                    *slot = Some(e.0);
                }
                [Vector3::repeat(f64::NAN); 7]
            }
        }
    }
}

pub(crate) fn trajectory_arg(obj: &Bound<'_, PyAny>) -> PyResult<(Arc<dyn Trajectory>, Option<Arc<Mutex<Option<PyErr>>>>)> {
    if let Ok(t) = obj.cast::<PyTrajectory>() {
        return Ok((t.get().inner.clone(), None));
    }
    if obj.hasattr("derivatives")? || obj.is_callable() {
        let error = Arc::new(Mutex::new(None));
        let cb = PyCallbackTrajectory { obj: obj.clone().unbind(), error: error.clone() };
        return Ok((Arc::new(cb), Some(error)));
    }
    Err(crate::errors::type_error(format!(
        "trajectory must be an offsetquad trajectory (Circle, Hover, Lissajous) or an object with derivatives(t) -> (7, 3), got {}",
        obj.get_type().name().map(|n| n.to_string()).unwrap_or_default()
    )))
}

// ---------------------------------------------------------------- controllers

/// Base class of the native controllers: `compute(t, state, dt=None) -> (thrust, moment)`; see `memory`, `reset`.
#[pyclass(subclass, name = "Controller", module = "offsetquad._core")]
pub struct PyController {
    pub inner: AnyController,
    pub plant: offsetquad::params::Params,
    pub traj_error: Option<Arc<Mutex<Option<PyErr>>>>,
}

impl PyController {
    /// Takes the exception a Python trajectory or reference raised during a Rust call.
    pub fn take_callback_error(&self) -> Option<PyErr> {
        take_slot(&self.traj_error)
    }

    /// Runs `f` with a clean callback slot: an exception a Python callback raises inside
    /// is returned instead of `f`'s own error, and none outlives the call.
    pub fn with_callbacks<R>(&self, f: impl FnOnce() -> offsetquad::Result<R>) -> PyResult<R> {
        with_slot(&self.traj_error, f)
    }

    pub(crate) fn geometric(&self) -> PyResult<&GeometricController> {
        self.inner.geometric().ok_or_else(|| {
            crate::errors::Fail(pyo3::exceptions::PyAttributeError::new_err(
                "only OffsetController and ZeroOffsetController have a flat reference, gains and a variant",
            ))
        })
    }
}

/// Empties the callback slot `slot`, returning the exception a Python callback left there.
fn take_slot(slot: &Option<Arc<Mutex<Option<PyErr>>>>) -> Option<PyErr> {
    slot.as_ref().and_then(|e| e.lock().unwrap_or_else(|p| p.into_inner()).take())
}

/// Runs `f` with the callback slot `slot` emptied first: an exception that a Python
/// callback raises inside is returned instead of `f`'s own error, and none outlives the call.
pub(crate) fn with_slot<R>(slot: &Option<Arc<Mutex<Option<PyErr>>>>, f: impl FnOnce() -> offsetquad::Result<R>) -> PyResult<R> {
    drop(take_slot(slot));
    let out = f();
    match take_slot(slot) {
        Some(e) => Err(e.into()),
        None => Ok(out?),
    }
}

fn errors_dict<'py>(py: Python<'py>, e: &TrackingErrors) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("e_x", v3py(py, &e.e_x))?;
    d.set_item("e_v", v3py(py, &e.e_v))?;
    d.set_item("e_q", v3py(py, &e.e_q))?;
    d.set_item("e_qdot", v3py(py, &e.e_qdot))?;
    d.set_item("e_R", v3py(py, &e.e_r))?;
    d.set_item("e_Omega", v3py(py, &e.e_omega))?;
    Ok(d)
}

fn reference_dict<'py>(py: Python<'py>, r: &FlatReference) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("x_load", v3py(py, &r.x_l))?;
    d.set_item("v_load", v3py(py, &r.v_l))?;
    d.set_item("a_load", v3py(py, &r.a_l))?;
    d.set_item("q", v3py(py, &r.q_d))?;
    d.set_item("q_dot", v3py(py, &r.q_d_dot))?;
    d.set_item("q_ddot", v3py(py, &r.q_d_ddot))?;
    d.set_item("x_quad", v3py(py, &r.x_q))?;
    d.set_item("R", m3py(py, &r.rot_d))?;
    d.set_item("Omega", v3py(py, &r.omega_d))?;
    d.set_item("Omega_dot", v3py(py, &r.omega_d_dot))?;
    d.set_item("thrust", r.thrust_d)?;
    Ok(d)
}

pub(crate) fn read_taut_state(s: &Bound<'_, PyAny>) -> PyResult<TautState> {
    let a = array(s, "state")?;
    if a.shape != [STATE_DIM] {
        return Err(crate::errors::value_error(format!("state must have shape (24,), got shape {}", shape_str(&a.shape))));
    }
    let x = TautState::from_slice(&a.data())?;
    x.check_manifold(offsetquad::state::MANIFOLD_TOL)?;
    Ok(x)
}

#[pymethods]
impl PyController {
    /// The input to hold from time `t` (s) at the taut `state` (24,): `(thrust N, moment (3,) N m body)`.
    /// `dt` (s): the input will be held that long, and the hold compensation (if on) is applied
    /// as in `simulate`; `None`: no hold compensation. `advance=False` evaluates without
    /// advancing the memory.
    #[pyo3(signature = (t, state, dt=None, advance=true))]
    fn compute<'py>(
        &mut self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        state: &Bound<'py, PyAny>,
        dt: Option<&Bound<'py, PyAny>>,
        advance: bool,
    ) -> PyResult<(f64, Bound<'py, PyArray1<f64>>)> {
        let t = finite_time(t)?;
        let hold = match dt {
            Some(d) if !d.is_none() => Some(offsetquad::error::check_positive("dt", float(d, "dt")?)?),
            _ => None,
        };
        let s = read_taut_state(state)?;
        let inner = &mut self.inner;
        let (f, m) = with_slot(&self.traj_error, || if advance { inner.compute(t, &s, hold) } else { inner.evaluate(t, &s, hold) })?;
        Ok((f, v3py(py, &m)))
    }

    /// What the controller carries to its next sample: `{"W2c": (3,) or None, "input":
    /// (thrust, moment (3,)) or None}` (rad/s² body; N, N m body). Read-only.
    #[getter]
    fn memory<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let mem = self.inner.memory();
        let d = PyDict::new(py);
        d.set_item("W2c", mem.w2c.map(|w| v3py(py, &w)))?;
        d.set_item("input", mem.input.map(|(f, m)| (f, v3py(py, &m))))?;
        Ok(d)
    }

    /// Tracking errors of the last `compute` (e_x, e_v, e_q, e_qdot, e_R, e_Omega; e_R and
    /// e_Omega against the commanded R_c, Omega_c, e_q against q_c).
    #[getter]
    fn errors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        errors_dict(py, &self.inner.errors())
    }

    /// Restores the initial memory (no previous W2c, no previous input) and clears `errors`.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The flat feed-forward at time t: x_load, v_load, a_load, q, q_dot, q_ddot, x_quad, R,
    /// Omega, Omega_dot, thrust (world frame except Omega, Omega_dot: body).
    fn reference<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let t = finite_time(t)?;
        let g = self.geometric()?;
        let r = self.with_callbacks(|| Ok(g.reference(t)))?;
        reference_dict(py, &r)
    }

    /// The (24,) taut state on the flat reference at t (x_L^d, v_L^d, q_d, omega_d, R_d, Omega_d).
    fn reference_state<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        super::min_snap::reference_state(py, self, t)
    }

    /// The gains.
    #[getter]
    fn gains(&self) -> PyResult<PyGains> {
        Ok(PyGains { inner: *self.geometric()?.gains() })
    }

    /// "paper" or "exact".
    #[getter]
    fn variant(&self) -> PyResult<&'static str> {
        Ok(match self.geometric()?.variant() {
            offsetquad::control::Variant::Paper => "paper",
            offsetquad::control::Variant::Exact => "exact",
        })
    }

    /// Step 1's W2 of C_O / C_Z: "previous" (the previous sample's W2c, control.md §3) or
    /// "estimate" (the feedback-free estimate of §7 (2)).
    #[getter]
    fn w2(&self) -> PyResult<&'static str> {
        Ok(match self.geometric()?.w2() {
            W2::Previous => "previous",
            W2::Estimate => "estimate",
        })
    }

    /// Whether the zero-order-hold compensation of control.md §7 (3) is on (it acts when
    /// `compute` is given `dt`, and in every simulation).
    #[getter]
    fn hold_compensation(&self) -> bool {
        Controller::hold_compensation(&self.inner)
    }

    /// The controller's own model of the plant (its offset is zero for C_Z).
    #[getter]
    fn model(&self) -> PyResult<PyParams> {
        Controller::model(&self.inner)
            .map(|m| PyParams::wrap(*m))
            .ok_or_else(|| crate::errors::Fail(pyo3::exceptions::PyAttributeError::new_err("this controller has no model")))
    }

    /// The plant parameters the controller was built for.
    #[getter]
    fn params(&self) -> PyParams {
        PyParams::wrap(self.plant)
    }

    /// The desired load position at t (m, world); None for the attitude-only controllers.
    fn desired_position<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        let t = finite_time(t)?;
        let x = self.with_callbacks(|| Ok(self.inner.desired_load_position(t)))?;
        Ok(x.map(|v| v3py(py, &v)))
    }

    /// Same as `compute(t, state, dt)`.
    #[pyo3(signature = (t, state, dt=None))]
    fn __call__<'py>(
        &mut self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        state: &Bound<'py, PyAny>,
        dt: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(f64, Bound<'py, PyArray1<f64>>)> {
        self.compute(py, t, state, dt, true)
    }
}

/// Step 1's W2 from its name.
fn w2_arg(w: &str) -> PyResult<W2> {
    match w {
        "previous" => Ok(W2::Previous),
        "estimate" => Ok(W2::Estimate),
        other => Err(Error::invalid("w2", format!("'{other}'"), "'previous' or 'estimate'").into()),
    }
}

/// The exact variant; an exception the user's trajectory raised during the solve is kept,
/// chained under a ValueError that says where it happened.
fn exact_arg(
    m: offsetquad::params::Params,
    traj: Arc<dyn Trajectory>,
    g: Gains,
    slot: &Option<Arc<Mutex<Option<PyErr>>>>,
) -> PyResult<GeometricController> {
    drop(take_slot(slot));
    let out = super::exact_controller(m, traj, g);
    match (out, take_slot(slot)) {
        (Ok(c), None) => Ok(c),
        (Err(e), None) => Err(e.into()),
        (_, Some(user)) if Python::attach(|py| user.is_instance_of::<pyo3::exceptions::PyKeyboardInterrupt>(py)) => Err(user.into()),
        (out, Some(user)) => Python::attach(|py| {
            let why = out.err().map(|e| format!(" ({e})")).unwrap_or_default();
            let outer =
                crate::errors::value_error(format!("variant='exact': the trajectory raised while the exact flat map was solved{why}"));
            outer.0.set_cause(py, Some(user));
            Err(outer)
        }),
    }
}

/// The base-class part of a native controller: the controller, the plant it was built for
/// and the slot where its Python callbacks leave their exceptions.
fn base(p: &Bound<'_, PyParams>, inner: AnyController, traj_error: Option<Arc<Mutex<Option<PyErr>>>>) -> PyClassInitializer<PyController> {
    PyClassInitializer::from(PyController { inner, plant: p.get().inner, traj_error })
}

fn model_arg(p: &Bound<'_, PyParams>, model: Option<&Bound<'_, PyAny>>) -> PyResult<offsetquad::params::Params> {
    match model {
        None => Ok(p.get().inner),
        Some(m) if m.is_none() => Ok(p.get().inner),
        Some(m) => Ok(m.cast::<PyParams>().map_err(|_| crate::errors::type_error("model must be an offsetquad.Params"))?.get().inner),
    }
}

/// C_O, the offset controller of the paper (control.md §3), or its exact variant (§7).
#[pyclass(extends = PyController, name = "OffsetController", module = "offsetquad._core")]
pub struct PyOffsetController {}

#[pymethods]
impl PyOffsetController {
    #[new]
    #[pyo3(signature = (p, trajectory, gains=None, variant="paper", hold_compensation=None, model=None, w2=None))]
    fn new(
        p: &Bound<'_, PyParams>,
        trajectory: &Bound<'_, PyAny>,
        gains: Option<&Bound<'_, PyAny>>,
        variant: &str,
        hold_compensation: Option<bool>,
        model: Option<&Bound<'_, PyAny>>,
        w2: Option<&str>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let (traj, traj_error) = trajectory_arg(trajectory)?;
        let g = gains_arg(gains)?;
        let m = model_arg(p, model)?;
        let mut inner = match variant {
            "paper" => GeometricController::paper(m, traj, g)?,
            "exact" => exact_arg(m, traj, g, &traj_error)?,
            other => return Err(Error::invalid("variant", format!("'{other}'"), "'paper' or 'exact'").into()),
        };
        if let Some(h) = hold_compensation {
            inner.set_hold_compensation(h);
        }
        if let Some(w) = w2 {
            inner.set_w2(w2_arg(w)?)?;
        }
        Ok(base(p, AnyController::Geometric(inner), traj_error).add_subclass(PyOffsetController {}))
    }
}

/// C_Z, the zero-offset controller (control.md §4): the same design with r = 0 inside.
#[pyclass(extends = PyController, name = "ZeroOffsetController", module = "offsetquad._core")]
pub struct PyZeroOffsetController {}

#[pymethods]
impl PyZeroOffsetController {
    #[new]
    #[pyo3(signature = (p, trajectory, gains=None, hold_compensation=false, model=None, w2="previous"))]
    fn new(
        p: &Bound<'_, PyParams>,
        trajectory: &Bound<'_, PyAny>,
        gains: Option<&Bound<'_, PyAny>>,
        hold_compensation: bool,
        model: Option<&Bound<'_, PyAny>>,
        w2: &str,
    ) -> PyResult<PyClassInitializer<Self>> {
        let (traj, traj_error) = trajectory_arg(trajectory)?;
        let mut inner = GeometricController::zero_offset(model_arg(p, model)?, traj, gains_arg(gains)?)?;
        inner.set_hold_compensation(hold_compensation);
        inner.set_w2(w2_arg(w2)?)?;
        Ok(base(p, AnyController::Geometric(inner), traj_error).add_subclass(PyZeroOffsetController {}))
    }
}

/// A Python callable as a reference for the attitude-only controllers; its exception is
/// kept and re-raised once the Rust caller returns.
struct PyCallbackReference {
    obj: Py<PyAny>,
    error: Arc<Mutex<Option<PyErr>>>,
}

impl PyCallbackReference {
    fn keep(&self, e: PyErr) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(e);
        }
    }
}

fn vec3_of(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vector3<f64>> {
    Ok(Vector3::from(vec3(obj, name)?))
}

impl LoadAttitudeReference for PyCallbackReference {
    fn at(&self, t: f64) -> [Vector3<f64>; 3] {
        let r: PyResult<[Vector3<f64>; 3]> = Python::attach(|py| {
            let out = self.obj.bind(py).call1((t,))?;
            let (a, b, c): (Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>) =
                out.extract().map_err(|_| crate::errors::type_error("the load-attitude reference must return (q_d, q_d_dot, q_d_ddot)"))?;
            Ok([vec3_of(&a, "q_d")?, vec3_of(&b, "q_d_dot")?, vec3_of(&c, "q_d_ddot")?])
        });
        r.unwrap_or_else(|e| {
            self.keep(e.0);
            [Vector3::repeat(f64::NAN); 3]
        })
    }
}

impl AttitudeReference for PyCallbackReference {
    fn at(&self, t: f64) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64) {
        let r: PyResult<(Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64)> = Python::attach(|py| {
            let out = self.obj.bind(py).call1((t,))?;
            let (a, b, c, f): (Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>) = out
                .extract()
                .map_err(|_| crate::errors::type_error("the attitude reference must return (R_d, Omega_d, Omega_d_dot, thrust)"))?;
            let m = array(&a, "R_d")?;
            if m.shape != [3, 3] {
                return Err(crate::errors::value_error(format!("R_d must have shape (3, 3), got shape {}", shape_str(&m.shape))));
            }
            Ok((Matrix3::from_row_slice(&m.data()), vec3_of(&b, "Omega_d")?, vec3_of(&c, "Omega_d_dot")?, float(&f, "thrust")?))
        });
        r.unwrap_or_else(|e| {
            self.keep(e.0);
            (Matrix3::repeat(f64::NAN), Vector3::repeat(f64::NAN), Vector3::repeat(f64::NAN), f64::NAN)
        })
    }
}

fn callback_arg(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Arc<PyCallbackReference>, Arc<Mutex<Option<PyErr>>>)> {
    if !obj.is_callable() {
        return Err(crate::errors::type_error(format!("reference must be a callable t -> {what}")));
    }
    let error = Arc::new(Mutex::new(None));
    Ok((Arc::new(PyCallbackReference { obj: obj.clone().unbind(), error: error.clone() }), error))
}

/// Tracks a load attitude q_d(t) (goal (b) of the paper): Steps 2-5 of C_O with the
/// commanded cable direction q_c = q_d(t); no load-position loop (W1 = g e3).
/// `reference(t) -> (q_d, q_d_dot, q_d_ddot)` (world frame, unit / 1/s / 1/s²).
#[pyclass(extends = PyController, name = "LoadAttitudeController", module = "offsetquad._core")]
pub struct PyLoadAttitudeController {}

#[pymethods]
impl PyLoadAttitudeController {
    #[new]
    #[pyo3(signature = (p, reference, gains=None, model=None, hold_compensation=false))]
    fn new(
        p: &Bound<'_, PyParams>,
        reference: &Bound<'_, PyAny>,
        gains: Option<&Bound<'_, PyAny>>,
        model: Option<&Bound<'_, PyAny>>,
        hold_compensation: bool,
    ) -> PyResult<PyClassInitializer<Self>> {
        let (cb, error) = callback_arg(reference, "(q_d, q_d_dot, q_d_ddot)")?;
        let mut inner = LoadAttitudeController::new(model_arg(p, model)?, cb, gains_arg(gains)?)?;
        inner.set_hold_compensation(hold_compensation);
        Ok(base(p, AnyController::LoadAttitude(inner), Some(error)).add_subclass(PyLoadAttitudeController {}))
    }
}

/// Tracks a quadrotor attitude R_d(t) with a given thrust (goal (a), Prop. 1), cancelling
/// the cable's moment on the body. `reference(t) -> (R_d, Omega_d, Omega_d_dot, thrust)`
/// (body to world; rad/s and rad/s² in the body frame; N).
#[pyclass(extends = PyController, name = "QuadAttitudeController", module = "offsetquad._core")]
pub struct PyQuadAttitudeController {}

#[pymethods]
impl PyQuadAttitudeController {
    #[new]
    #[pyo3(signature = (p, reference, gains=None, model=None, hold_compensation=false))]
    fn new(
        p: &Bound<'_, PyParams>,
        reference: &Bound<'_, PyAny>,
        gains: Option<&Bound<'_, PyAny>>,
        model: Option<&Bound<'_, PyAny>>,
        hold_compensation: bool,
    ) -> PyResult<PyClassInitializer<Self>> {
        let (cb, error) = callback_arg(reference, "(R_d, Omega_d, Omega_d_dot, thrust)")?;
        let mut inner = QuadAttitudeController::new(model_arg(p, model)?, cb, gains_arg(gains)?)?;
        inner.set_hold_compensation(hold_compensation);
        Ok(base(p, AnyController::QuadAttitude(inner), Some(error)).add_subclass(PyQuadAttitudeController {}))
    }
}

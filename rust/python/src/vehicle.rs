//! `offsetquad.Rotors` and the vehicle arguments of `simulate`/`simulate_many` (issue 16):
//! conversion only, the physics is `offsetquad::vehicle`.

use super::convert::{array, bad_shape, float, opt_float, type_name, vec3, Any};
use crate::convert::{given, opt_real};
use crate::errors::{type_error, value_error, PyResult};
use crate::trajectory::v3py;
use nalgebra::Vector3;
use numpy::PyArray1;
use offsetquad::fields::Value;
use offsetquad::vehicle::{Drag, Dryden, Noise, Rotors, Sensing, Spec, Vehicle, Wind};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub(crate) use super::vehicle_disturbance::PyDisturbance;

pub(crate) use crate::convert::{Arr1 as Arr, Opt};

/// `#[pymethods]` of a class wrapping `inner`, its `repr` the `Display` of `inner`: getters
/// written `/// doc` `name: Type = |s| expr;` (`s` is `&self.inner`), then getters of a core
/// [`Value`] (NumPy arrays, dicts, None) written `/// doc` `name => |s| expr;`, then the
/// other methods.
macro_rules! methods {
    ($ty:ty; $($(#[$m:meta])* $name:ident: $t:ty = |$s:ident| $e:expr;)* ;
     $($(#[$vm:meta])* $vname:ident => |$vs:ident| $ve:expr;)* ; $($rest:tt)*) => {
        #[pymethods]
        impl $ty {
            $($(#[$m])* #[getter] fn $name(&self) -> $t { let $s = &self.inner; $e })*
            $($(#[$vm])* #[getter] fn $vname<'py>(&self, py: Python<'py>) -> PyResult<Any<'py>> {
                let $vs = &self.inner;
                crate::args_sim::to_py(py, $ve)
            })*
            fn __repr__(&self) -> String {
                self.inner.to_string()
            }
            // Value equality: a pickled copy equals its original.
            fn __eq__(&self, other: &Any<'_>) -> bool {
                other.cast::<Self>().is_ok_and(|o| o.get().inner == self.inner)
            }
            $($rest)*
        }
    };
}

/// `__reduce__` of a vehicle object from the core's [`Spec`]: `(type(obj).factory, args)`,
/// or for the constructor `(copyreg.__newobj_ex__, (type(obj), args, kwargs))`.
pub(crate) fn reduce<'py>(obj: &Any<'py>, spec: Spec) -> PyResult<(Any<'py>, Any<'py>)> {
    let py = obj.py();
    let args = crate::args_sim::to_py(py, Value::Tuple(spec.args))?;
    if spec.factory != "__new__" {
        return Ok((obj.get_type().getattr(spec.factory)?, args));
    }
    let kwargs = crate::args_sim::to_py(py, Value::Dict(spec.kwargs))?;
    let newobj = py.import("copyreg")?.getattr("__newobj_ex__")?;
    Ok((newobj, pyo3::types::PyTuple::new(py, [obj.get_type().into_any(), args, kwargs])?.into_any()))
}

#[doc = pydoc!(Rotors)]
#[pyclass(frozen, name = "Rotors", module = "offsetquad._core")]
pub struct PyRotors {
    pub inner: Rotors,
}

/// A `(k, 3)` array of positions.
fn positions_arg(obj: &Any<'_>) -> PyResult<Vec<Vector3<f64>>> {
    let a = array(obj, "positions")?;
    match a.shape.as_slice() {
        [_, 3] => Ok(a.data().chunks(3).map(Vector3::from_column_slice).collect()),
        s => Err(bad_shape("positions must have shape (k, 3) in m (body frame)", s)),
    }
}

/// `(f, M)` arguments: a thrust (N) and a moment (3,) N m (finite: checked by the core).
fn wrench_arg(thrust: &Any<'_>, moment: &Any<'_>) -> PyResult<(f64, Vector3<f64>)> {
    Ok(Rotors::check_command(float(thrust, "thrust")?, vec3(moment, "moment")?)?)
}

methods! { PyRotors;
    #[doc = pydoc!(Rotors.count)]
    count: usize = |r| r.count();
    #[doc = pydoc!(Rotors.thrust_max)]
    thrust_max: f64 = |r| r.thrust_max();
    #[doc = pydoc!(Rotors.thrust_min)]
    thrust_min: f64 = |r| r.thrust_min();
    #[doc = pydoc!(Rotors.yaw_coeff)]
    yaw_coeff: f64 = |r| r.yaw_coeff();
    #[doc = pydoc!(Rotors.time_constant)]
    time_constant: f64 = |r| r.time_constant();
    ;
    #[doc = pydoc!(Rotors.positions)]
    positions => |r| Value::array(r.positions_flat(), &[r.count(), 3]);
    #[doc = pydoc!(Rotors.spin)]
    spin => |r| Value::array1(r.spin().to_vec());
    #[doc = pydoc!(Rotors.allocation_matrix)]
    allocation_matrix => |r| Value::array(r.allocation_matrix(), &[4, r.count()]);
    #[doc = pydoc!(Rotors.mixer)]
    mixer => |r| Value::array(r.mixer_matrix(), &[r.count(), 4]);
    ;
    #[doc = pydoc!(Rotors.__reduce__)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Any<'py>, Any<'py>)> {
        reduce(slf.as_any(), slf.get().inner.spec())
    }

    #[new]
    #[pyo3(signature = (positions, spin, thrust_max, thrust_min=None, *, yaw_coeff, time_constant=None))]
    fn new(positions: &Any<'_>, spin: &Any<'_>, thrust_max: &Any<'_>, thrust_min: Opt<'_, '_>, yaw_coeff: &Any<'_>, time_constant: Opt<'_, '_>) -> PyResult<Self> {
        let s = array(spin, "spin")?;
        if s.shape.len() != 1 {
            return Err(bad_shape("spin must have shape (k,) with entries +1 or -1", &s.shape));
        }
        let (hi, lo) = (float(thrust_max, "thrust_max")?, opt_float(thrust_min, "thrust_min", 0.0)?);
        let (c, tau) = (float(yaw_coeff, "yaw_coeff")?, opt_float(time_constant, "time_constant", 0.0)?);
        Ok(PyRotors { inner: Rotors::new(&positions_arg(positions)?, &s.data(), hi, lo, c, tau)? })
    }

    #[doc = pydoc!(Rotors.quad_x)]
    #[staticmethod]
    #[pyo3(signature = (arm_length, thrust_max, yaw_coeff, time_constant=None))]
    fn quad_x(arm_length: &Any<'_>, thrust_max: &Any<'_>, yaw_coeff: &Any<'_>, time_constant: Opt<'_, '_>) -> PyResult<Self> {
        let (a, hi, c) = (float(arm_length, "arm_length")?, float(thrust_max, "thrust_max")?, float(yaw_coeff, "yaw_coeff")?);
        Ok(PyRotors { inner: Rotors::quad_x(a, hi, c, opt_float(time_constant, "time_constant", 0.0)?)? })
    }

    #[doc = pydoc!(Rotors.mix)]
    fn mix<'py>(&self, py: Python<'py>, thrust: &Any<'py>, moment: &Any<'py>) -> PyResult<Arr<'py>> {
        let (f, m) = wrench_arg(thrust, moment)?;
        Ok(PyArray1::from_slice(py, &self.inner.mix_checked(f, &m)?[..self.inner.count()]))
    }

    #[doc = pydoc!(Rotors.allocate)]
    fn allocate<'py>(&self, py: Python<'py>, thrust: &Any<'py>, moment: &Any<'py>) -> PyResult<(Arr<'py>, bool)> {
        let (f, m) = wrench_arg(thrust, moment)?;
        let a = self.inner.allocate(f, &m);
        Ok((PyArray1::from_slice(py, &a.thrusts[..self.inner.count()]), a.saturated))
    }

    #[doc = pydoc!(Rotors.wrench)]
    fn wrench<'py>(&self, py: Python<'py>, thrusts: &Any<'py>) -> PyResult<(f64, Arr<'py>)> {
        let (f, m) = self.inner.wrench_checked(&array(thrusts, "thrusts")?.data())?;
        Ok((f, v3py(py, &m)))
    }
}

/// The vehicle stage of `simulate` and the function of a `Disturbance.callback`.
pub(crate) fn vehicle_and_callback(
    (rotors, wind, drag, sensing): (Opt<'_, '_>, Opt<'_, '_>, Opt<'_, '_>, Opt<'_, '_>),
    disturbance: Opt<'_, '_>,
) -> PyResult<(Vehicle, Option<super::vehicle_disturbance::PyDisturbanceFn>)> {
    let d = disturbance.and_then(|d| d.cast::<PyDisturbance>().ok()).filter(|d| d.get().callback.is_some());
    let mut v = vehicle_arg(rotors, wind, drag, sensing, disturbance.filter(|_| d.is_none()))?;
    let Some(d) = d else { return Ok((v, None)) };
    v.disturbance = Some(d.get().inner);
    Ok((v, d.get().callback.as_ref().map(|c| super::vehicle_disturbance::disturbance_fn(c.clone_ref(d.py())))))
}

/// One vehicle argument: None or an instance of the class `C` (`offsetquad.{class}`).
fn get<T, C>(o: Opt<'_, '_>, name: &str, class: &str, f: impl Fn(&C) -> T) -> PyResult<Option<T>>
where
    C: pyo3::PyClass<Frozen = pyo3::pyclass::boolean_struct::True> + Sync,
{
    let Some(r) = given(o) else { return Ok(None) };
    let c = r.cast::<C>().map_err(|_| type_error(format!("{name} must be None or an offsetquad.{class}, got {}", type_name(r))))?;
    Ok(Some(f(c.get())))
}

/// The vehicle stage of a run from the `rotors`, `wind`, `drag`, `sensing` and `disturbance`
/// arguments (each None or its class; a `Disturbance.callback` is refused: it runs in
/// `simulate` only).
pub(crate) fn vehicle_arg(
    rotors: Opt<'_, '_>,
    wind: Opt<'_, '_>,
    drag: Opt<'_, '_>,
    sensing: Opt<'_, '_>,
    disturbance: Opt<'_, '_>,
) -> PyResult<Vehicle> {
    let disturbance = get(disturbance, "disturbance", "Disturbance", |d: &PyDisturbance| (d.inner, d.callback.is_some()))?;
    if disturbance.is_some_and(|d| d.1) {
        return Err(value_error("disturbance: a Disturbance.callback runs in simulate only (it calls Python at every step); simulate_many and Batch run without Python: use Disturbance.constant, sinusoid or pulse"));
    }
    Ok(Vehicle {
        rotors: get(rotors, "rotors", "Rotors", |r: &PyRotors| r.inner)?,
        wind: get(wind, "wind", "Wind", |w: &PyWind| w.inner)?,
        drag: get(drag, "drag", "Drag", |d: &PyDrag| d.inner)?,
        sensing: get(sensing, "sensing", "Sensing", |s: &PySensing| s.inner)?,
        disturbance: disturbance.map(|d| d.0),
    })
}

/// A 3-vector argument that may also be one number (the same on every axis): the core's
/// `Kind::NumOrVec3`, read as the gains' `kx` is.
fn vec3_or_scalar(obj: &Any<'_>, name: &str) -> PyResult<Vector3<f64>> {
    Ok(crate::macros_control::read(obj, name, offsetquad::present::Kind::NumOrVec3)?.vec3())
}

/// An optional [`vec3_or_scalar`].
fn opt_vec3_or_scalar(obj: Opt<'_, '_>, name: &str) -> PyResult<Option<Vector3<f64>>> {
    given(obj).map(|o| vec3_or_scalar(o, name)).transpose()
}

#[doc = pydoc!(Wind)]
#[pyclass(frozen, name = "Wind", module = "offsetquad._core")]
pub struct PyWind {
    pub inner: Wind,
}

methods! { PyWind;
    #[doc = pydoc!(Wind.seed)]
    seed: Option<u64> = |w| if let Wind::Dryden(d) = w { Some(d.seed) } else { None };
    ;
    #[doc = pydoc!(Wind.mean)]
    mean => |w| Value::vec3(&w.mean());
    #[doc = pydoc!(Wind.intensity)]
    intensity => |w| if let Wind::Dryden(d) = w { Value::vec3(&d.intensity) } else { Value::None };
    #[doc = pydoc!(Wind.axes)]
    axes => |w| match w {
        Wind::Dryden(d) => Value::matrix(&nalgebra::DMatrix::from_column_slice(3, 3, d.axes().as_slice())),
        _ => Value::None,
    };
    ;
    #[doc = pydoc!(Wind.__reduce__)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Any<'py>, Any<'py>)> {
        reduce(slf.as_any(), slf.get().inner.spec())
    }

    #[doc = pydoc!(Wind.constant)]
    #[staticmethod]
    fn constant(v: &Any<'_>) -> PyResult<Self> {
        Ok(PyWind { inner: Wind::constant(Vector3::from(vec3(v, "v")?))? })
    }

    #[doc = pydoc!(Wind.sinusoid)]
    #[staticmethod]
    #[pyo3(signature = (mean, amplitude, frequency, phase=None))]
    fn sinusoid(mean: &Any<'_>, amplitude: &Any<'_>, frequency: &Any<'_>, phase: Opt<'_, '_>) -> PyResult<Self> {
        let (m, a, f) = (vec3_or_scalar(mean, "mean")?, vec3_or_scalar(amplitude, "amplitude")?, vec3_or_scalar(frequency, "frequency")?);
        Ok(PyWind { inner: Wind::sinusoid(m, a, f, opt_vec3_or_scalar(phase, "phase")?.unwrap_or_else(Vector3::zeros))? })
    }

    #[doc = pydoc!(Wind.dryden)]
    #[staticmethod]
    #[pyo3(signature = (mean, intensity, length_scale, seed=None))]
    fn dryden(mean: &Any<'_>, intensity: &Any<'_>, length_scale: &Any<'_>, seed: Opt<'_, '_>) -> PyResult<Self> {
        let seed = super::convert::opt_int(seed, "seed", 0, i64::MAX, 0)? as u64;
        let (m, s, l) =
            (Vector3::from(vec3(mean, "mean")?), vec3_or_scalar(intensity, "intensity")?, vec3_or_scalar(length_scale, "length_scale")?);
        Ok(PyWind { inner: Wind::Dryden(Dryden::new(m, s, l, seed)?) })
    }

    #[doc = pydoc!(Wind.sample)]
    fn sample<'py>(&self, py: Python<'py>, dt: &Any<'py>, n: &Any<'py>) -> PyResult<Any<'py>> {
        let n = super::convert::int(n, "n", 1, 100_000_000)? as usize;
        crate::args_sim::to_py(py, Value::array(self.inner.sample(float(dt, "dt")?, n)?, &[n, 3]))
    }

    #[doc = pydoc!(Wind.psd)]
    fn psd(&self, axis: &Any<'_>, omega: &Any<'_>) -> PyResult<f64> {
        let axis = super::convert::int(axis, "axis", 0, 2)? as usize;
        Ok(self.inner.psd_checked(axis, float(omega, "omega")?)?)
    }

    #[doc = pydoc!(Wind.replace)]
    #[pyo3(signature = (mean=None, intensity=None, seed=None))]
    fn replace(&self, mean: Opt<'_, '_>, intensity: Opt<'_, '_>, seed: Opt<'_, '_>) -> PyResult<Self> {
        let mean = mean.map(|m| vec3(m, "mean").map(Vector3::from)).transpose()?;
        let seed = seed.map(|s| super::convert::int(s, "seed", 0, i64::MAX).map(|v| v as u64)).transpose()?;
        Ok(PyWind { inner: self.inner.replace(mean, opt_vec3_or_scalar(intensity, "intensity")?, seed)? })
    }
}

#[doc = pydoc!(Drag)]
#[pyclass(frozen, name = "Drag", module = "offsetquad._core")]
pub struct PyDrag {
    pub inner: Drag,
}

methods! { PyDrag; ; ;
    #[doc = pydoc!(Drag.__reduce__)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Any<'py>, Any<'py>)> {
        reduce(slf.as_any(), slf.get().inner.spec())
    }

    #[new]
    #[pyo3(signature = (quad_linear=None, quad_quadratic=None, load_cd_area=None, air_density=None))]
    fn new(quad_linear: Opt<'_, '_>, quad_quadratic: Opt<'_, '_>, load_cd_area: Opt<'_, '_>, air_density: Opt<'_, '_>) -> PyResult<Self> {
        let v = |o, name| opt_vec3_or_scalar(o, name).map(|x| x.unwrap_or_else(Vector3::zeros));
        let (l, q) = (v(quad_linear, "quad_linear")?, v(quad_quadratic, "quad_quadratic")?);
        Ok(PyDrag { inner: Drag::new(l, q, opt_float(load_cd_area, "load_cd_area", 0.0)?, opt_float(air_density, "air_density", Drag::SEA_LEVEL_DENSITY)?)? })
    }

    #[doc = pydoc!(Drag.forces)]
    fn forces<'py>(
        &self,
        py: Python<'py>,
        p: &Any<'py>,
        state: &Any<'py>,
        wind: &Any<'py>,
    ) -> PyResult<(Arr<'py>, Arr<'py>)> {
        let p = super::params::params_of(p, "p")?;
        let s = super::control::read_taut_state(state)?;
        let e = self.inner.forces_checked(&p.get().inner, &s, vec3(wind, "wind")?)?;
        Ok((v3py(py, &e.force_quad), v3py(py, &e.force_load)))
    }
}

/// The noise standard deviations by state part: a dict with keys among x_load (m), v_load
/// (m/s), q (rad), omega (rad/s), R (rad), Omega (rad/s); missing ones are 0.
fn noise_arg(obj: Opt<'_, '_>) -> PyResult<Noise> {
    let mut n = Noise::default();
    let Some(obj) = given(obj) else { return Ok(n) };
    let d = obj
        .cast::<PyDict>()
        .map_err(|_| type_error(format!("noise must be a dict of standard deviations by state part, got {}", type_name(obj))))?;
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| type_error("noise keys must be str"))?;
        n.set(&key, float(&v, &format!("noise.{key}"))?)?;
    }
    Ok(n)
}

#[doc = pydoc!(Sensing)]
#[pyclass(frozen, name = "Sensing", module = "offsetquad._core")]
pub struct PySensing {
    pub inner: Sensing,
}

methods! { PySensing;
    #[doc = pydoc!(Sensing.delay)]
    delay: f64 = |s| s.delay;
    #[doc = pydoc!(Sensing.rate)]
    rate: Option<f64> = |s| s.rate;
    #[doc = pydoc!(Sensing.seed)]
    seed: u64 = |s| s.seed;
    ;
    #[doc = pydoc!(Sensing.noise)]
    noise => |s| Value::Dict(s.noise.items().map(|(k, v)| (k, Value::F64(v))).to_vec());
    ;
    #[doc = pydoc!(Sensing.__reduce__)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Any<'py>, Any<'py>)> {
        reduce(slf.as_any(), slf.get().inner.spec())
    }

    #[new]
    #[pyo3(signature = (noise=None, delay=None, rate=None, seed=None))]
    fn new(noise: Opt<'_, '_>, delay: Opt<'_, '_>, rate: Opt<'_, '_>, seed: Opt<'_, '_>) -> PyResult<Self> {
        let rate = opt_real(rate, "rate")?;
        let seed = super::convert::opt_int(seed, "seed", 0, i64::MAX, 0)? as u64;
        Ok(PySensing { inner: Sensing::new(noise_arg(noise)?, opt_float(delay, "delay", 0.0)?, rate, seed)? })
    }

    #[doc = pydoc!(Sensing.measure)]
    fn measure<'py>(&self, py: Python<'py>, state: &Any<'py>, n: &Any<'py>) -> PyResult<Any<'py>> {
        let s = super::control::read_taut_state(state)?;
        let n = super::convert::int(n, "n", 1, 10_000_000)? as usize;
        crate::args_sim::to_py(py, Value::array(self.inner.measure_many(&s, n)?, &[n, 24]))
    }
}

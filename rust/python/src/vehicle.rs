//! `offsetquad.Rotors` and the vehicle arguments of `simulate`/`simulate_many` (issue 16):
//! conversion only, the physics is `offsetquad::vehicle`.

use super::convert::{array, float, opt_float, shape_str, type_name, vec3, Any};
use crate::args_sim::{given, opt_real};
use crate::errors::{type_error, value_error, PyResult};
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::fields::Value;
use offsetquad::vehicle::{Drag, Dryden, Noise, Rotors, Sensing, Vehicle, Wind};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub(crate) use super::vehicle_disturbance::PyDisturbance;

/// An optional argument.
pub(crate) type Opt<'a, 'py> = Option<&'a Any<'py>>;
/// A float64 NumPy array.
pub(crate) type Arr<'py> = Bound<'py, PyArray1<f64>>;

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
            $($rest)*
        }
    };
}

/// Rotors: positions (m, body), spins (±1), per-rotor thrust limits (N), yaw coefficient
/// (m) and first-order lag (s); the mixer between `(f, M)` and the rotor thrusts.
#[pyclass(frozen, name = "Rotors", module = "offsetquad._core")]
pub struct PyRotors {
    pub inner: Rotors,
}

/// A `(k, 3)` array of positions.
fn positions_arg(obj: &Any<'_>) -> PyResult<Vec<Vector3<f64>>> {
    let a = array(obj, "positions")?;
    match a.shape.as_slice() {
        [_, 3] => Ok(a.data().chunks(3).map(Vector3::from_column_slice).collect()),
        s => Err(value_error(format!("positions must have shape (k, 3) in m (body frame), got shape {}", shape_str(s)))),
    }
}

/// A float array as a NumPy array of `shape`.
pub(crate) fn shaped<'py>(py: Python<'py>, v: Vec<f64>, shape: &[usize]) -> PyResult<Any<'py>> {
    Ok(PyArray1::from_vec(py, v).reshape(shape.to_vec())?.into_any())
}

/// A 3-vector as a NumPy array.
pub(crate) fn out3<'py>(py: Python<'py>, v: &Vector3<f64>) -> Arr<'py> {
    PyArray1::from_slice(py, v.as_slice())
}

/// `(f, M)` arguments: a thrust (N) and a moment (3,) N m (finite: checked by the core).
fn wrench_arg(thrust: &Any<'_>, moment: &Any<'_>) -> PyResult<(f64, Vector3<f64>)> {
    Ok(Rotors::check_command(float(thrust, "thrust")?, vec3(moment, "moment")?)?)
}

methods! { PyRotors;
    /// Number of rotors k.
    count: usize = |r| r.count();
    /// Per-rotor upper thrust limit, N.
    thrust_max: f64 = |r| r.thrust_max();
    /// Per-rotor lower thrust limit, N.
    thrust_min: f64 = |r| r.thrust_min();
    /// Reaction torque per thrust, m.
    yaw_coeff: f64 = |r| r.yaw_coeff();
    /// First-order lag time constant, s (0: none).
    time_constant: f64 = |r| r.time_constant();
    ;
    /// Rotor positions (k, 3), m, body frame.
    positions => |r| Value::array(r.positions_flat(), &[r.count(), 3]);
    /// Reaction-torque signs (k,): +1 puts the rotor's drag torque about +b3.
    spin => |r| Value::array1(r.spin().to_vec());
    /// The allocation matrix B (4, k): (f, M_x, M_y, M_z) = B @ thrusts.
    allocation_matrix => |r| Value::array(r.allocation_matrix(), &[4, r.count()]);
    /// The mixer B⁺ (k, 4): the unconstrained thrusts of (f, M_x, M_y, M_z).
    mixer => |r| Value::array(r.mixer_matrix(), &[r.count(), 4]);
    ;
    #[new]
    #[pyo3(signature = (positions, spin, thrust_max, thrust_min=None, *, yaw_coeff, time_constant=None))]
    fn new(positions: &Any<'_>, spin: &Any<'_>, thrust_max: &Any<'_>, thrust_min: Opt<'_, '_>, yaw_coeff: &Any<'_>, time_constant: Opt<'_, '_>) -> PyResult<Self> {
        let s = array(spin, "spin")?;
        if s.shape.len() != 1 {
            return Err(value_error(format!("spin must have shape (k,) with entries +1 or -1, got shape {}", shape_str(&s.shape))));
        }
        let (hi, lo) = (float(thrust_max, "thrust_max")?, opt_float(thrust_min, "thrust_min", 0.0)?);
        let (c, tau) = (float(yaw_coeff, "yaw_coeff")?, opt_float(time_constant, "time_constant", 0.0)?);
        Ok(PyRotors { inner: Rotors::new(&positions_arg(positions)?, &s.data(), hi, lo, c, tau)? })
    }

    /// The X layout: four rotors at `arm_length` (m) on the diagonals (front-left, rear-left,
    /// rear-right, front-right; spins +1, -1, +1, -1), thrust in [0, thrust_max] N.
    #[staticmethod]
    #[pyo3(signature = (arm_length, thrust_max, yaw_coeff, time_constant=None))]
    fn quad_x(arm_length: &Any<'_>, thrust_max: &Any<'_>, yaw_coeff: &Any<'_>, time_constant: Opt<'_, '_>) -> PyResult<Self> {
        let (a, hi, c) = (float(arm_length, "arm_length")?, float(thrust_max, "thrust_max")?, float(yaw_coeff, "yaw_coeff")?);
        Ok(PyRotors { inner: Rotors::quad_x(a, hi, c, opt_float(time_constant, "time_constant", 0.0)?)? })
    }

    /// The unconstrained rotor thrusts (k,) N for thrust (N) and moment (3,) N m body.
    fn mix<'py>(&self, py: Python<'py>, thrust: &Any<'py>, moment: &Any<'py>) -> PyResult<Arr<'py>> {
        let (f, m) = wrench_arg(thrust, moment)?;
        Ok(PyArray1::from_slice(py, &self.inner.mix_checked(f, &m)?[..self.inner.count()]))
    }

    /// `(thrusts (k,), saturated)`: the rotor thrusts within the limits by the priority
    /// collective thrust, then roll/pitch, then yaw.
    fn allocate<'py>(&self, py: Python<'py>, thrust: &Any<'py>, moment: &Any<'py>) -> PyResult<(Arr<'py>, bool)> {
        let (f, m) = wrench_arg(thrust, moment)?;
        let a = self.inner.allocate(f, &m);
        Ok((PyArray1::from_slice(py, &a.thrusts[..self.inner.count()]), a.saturated))
    }

    /// `(thrust, moment)`: the body wrench (N; (3,) N m body) of rotor thrusts (k,) N.
    fn wrench<'py>(&self, py: Python<'py>, thrusts: &Any<'py>) -> PyResult<(f64, Arr<'py>)> {
        let (f, m) = self.inner.wrench_checked(&array(thrusts, "thrusts")?.data())?;
        Ok((f, out3(py, &m)))
    }

    fn __eq__(&self, other: &Any<'_>) -> bool {
        other.cast::<PyRotors>().is_ok_and(|o| o.get().inner == self.inner)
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

/// A 3-vector argument that may also be one number (the same on every axis).
fn vec3_or_scalar(obj: &Any<'_>, name: &str) -> PyResult<Vector3<f64>> {
    match super::convert::is_array_like(obj) {
        true => Ok(Vector3::from(vec3(obj, name)?)),
        false => Ok(Vector3::repeat(float(obj, name)?)),
    }
}

/// An optional [`vec3_or_scalar`].
fn opt_vec3_or_scalar(obj: Opt<'_, '_>, name: &str) -> PyResult<Option<Vector3<f64>>> {
    given(obj).map(|o| vec3_or_scalar(o, name)).transpose()
}

/// The air velocity as a function of time (m/s, world): constant, sinusoid or Dryden.
#[pyclass(frozen, name = "Wind", module = "offsetquad._core")]
pub struct PyWind {
    pub inner: Wind,
}

methods! { PyWind;
    /// Dryden only: the seed of the gust stream (None otherwise).
    seed: Option<u64> = |w| if let Wind::Dryden(d) = w { Some(d.seed) } else { None };
    ;
    /// The mean air velocity (3,) m/s, world.
    mean => |w| Value::vec3(&w.mean());
    /// Dryden only: the turbulence intensities (sigma_u, v, w) (3,) m/s (None otherwise).
    intensity => |w| if let Wind::Dryden(d) = w { Value::vec3(&d.intensity) } else { Value::None };
    /// Dryden only: the gust axes e_u, e_v, e_w as the columns of a (3, 3) array (world).
    axes => |w| match w {
        Wind::Dryden(d) => Value::matrix(&nalgebra::DMatrix::from_column_slice(3, 3, d.axes().as_slice())),
        _ => Value::None,
    };
    ;
    /// A constant air velocity `v` (3,) m/s, world.
    #[staticmethod]
    fn constant(v: &Any<'_>) -> PyResult<Self> {
        Ok(PyWind { inner: Wind::constant(Vector3::from(vec3(v, "v")?))? })
    }

    /// `mean + amplitude * sin(2 pi frequency t + phase)` per world axis (m/s, Hz, rad).
    #[staticmethod]
    #[pyo3(signature = (mean, amplitude, frequency, phase=None))]
    fn sinusoid(mean: &Any<'_>, amplitude: &Any<'_>, frequency: &Any<'_>, phase: Opt<'_, '_>) -> PyResult<Self> {
        let (m, a, f) = (vec3_or_scalar(mean, "mean")?, vec3_or_scalar(amplitude, "amplitude")?, vec3_or_scalar(frequency, "frequency")?);
        Ok(PyWind { inner: Wind::sinusoid(m, a, f, opt_vec3_or_scalar(phase, "phase")?.unwrap_or_else(Vector3::zeros))? })
    }

    /// The mean wind (3,) m/s plus Dryden turbulence of `intensity` (sigma_u, v, w) m/s and
    /// `length_scale` (L_u, v, w) m (each a number or 3), from the random stream `seed`.
    #[staticmethod]
    #[pyo3(signature = (mean, intensity, length_scale, seed=None))]
    fn dryden(mean: &Any<'_>, intensity: &Any<'_>, length_scale: &Any<'_>, seed: Opt<'_, '_>) -> PyResult<Self> {
        let seed = super::convert::opt_int(seed, "seed", 0, i64::MAX, 0)? as u64;
        let (m, s, l) =
            (Vector3::from(vec3(mean, "mean")?), vec3_or_scalar(intensity, "intensity")?, vec3_or_scalar(length_scale, "length_scale")?);
        Ok(PyWind { inner: Wind::Dryden(Dryden::new(m, s, l, seed)?) })
    }

    /// The air velocities (n, 3) m/s at t = 0, dt, ..., (n-1) dt: what a run with step `dt`
    /// holds over its steps.
    fn sample<'py>(&self, py: Python<'py>, dt: &Any<'py>, n: &Any<'py>) -> PyResult<Any<'py>> {
        let n = super::convert::int(n, "n", 1, 100_000_000)? as usize;
        shaped(py, self.inner.sample(float(dt, "dt")?, n)?, &[n, 3])
    }

    /// Dryden only: the one-sided PSD of gust axis `axis` (0 u, 1 v, 2 w) at `omega` rad/s,
    /// (m/s)^2 / (rad/s) (MIL-F-8785C).
    fn psd(&self, axis: usize, omega: &Any<'_>) -> PyResult<f64> {
        Ok(self.inner.psd_checked(axis, float(omega, "omega")?)?)
    }

    /// The same wind with `mean` (3,) m/s, and for Dryden `intensity` (a number or 3) m/s
    /// and `seed`, replaced where given.
    #[pyo3(signature = (mean=None, intensity=None, seed=None))]
    fn replace(&self, mean: Opt<'_, '_>, intensity: Opt<'_, '_>, seed: Opt<'_, '_>) -> PyResult<Self> {
        let mean = mean.map(|m| vec3(m, "mean").map(Vector3::from)).transpose()?;
        let seed = seed.map(|s| super::convert::int(s, "seed", 0, i64::MAX).map(|v| v as u64)).transpose()?;
        Ok(PyWind { inner: self.inner.replace(mean, opt_vec3_or_scalar(intensity, "intensity")?, seed)? })
    }
}

/// Drag: linear (N s/m) and quadratic (N s^2/m^2) on the quadrotor per body axis, the load's
/// C_d A (m^2), the air density (kg/m^3).
#[pyclass(frozen, name = "Drag", module = "offsetquad._core")]
pub struct PyDrag {
    pub inner: Drag,
}

methods! { PyDrag; ; ;
    #[new]
    #[pyo3(signature = (quad_linear=None, quad_quadratic=None, load_cd_area=None, air_density=None))]
    fn new(quad_linear: Opt<'_, '_>, quad_quadratic: Opt<'_, '_>, load_cd_area: Opt<'_, '_>, air_density: Opt<'_, '_>) -> PyResult<Self> {
        let v = |o, name| opt_vec3_or_scalar(o, name).map(|x| x.unwrap_or_else(Vector3::zeros));
        let (l, q) = (v(quad_linear, "quad_linear")?, v(quad_quadratic, "quad_quadratic")?);
        Ok(PyDrag { inner: Drag::new(l, q, opt_float(load_cd_area, "load_cd_area", 0.0)?, opt_float(air_density, "air_density", 1.225)?)? })
    }

    /// `(force_quad (3,) N world, force_load (3,) N world)` at the taut state `state` in the
    /// air velocity `wind` (3,) m/s.
    fn forces<'py>(
        &self,
        py: Python<'py>,
        p: &Bound<'py, super::params::PyParams>,
        state: &Any<'py>,
        wind: &Any<'py>,
    ) -> PyResult<(Arr<'py>, Arr<'py>)> {
        let s = super::control::read_taut_state(state)?;
        let e = self.inner.forces(&p.get().inner, &s, &Vector3::from(vec3(wind, "wind")?));
        Ok((out3(py, &e.force_quad), out3(py, &e.force_load)))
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

/// Sensing: the controller sees a noisy (standard deviations `noise` by state part), delayed
/// (`delay` s), possibly slower-sampled (`rate` Hz) state; noise stream `seed`.
#[pyclass(frozen, name = "Sensing", module = "offsetquad._core")]
pub struct PySensing {
    pub inner: Sensing,
}

methods! { PySensing;
    /// Delay, s.
    delay: f64 = |s| s.delay;
    /// Measurement rate, Hz (None: every step).
    rate: Option<f64> = |s| s.rate;
    /// Seed of the noise stream.
    seed: u64 = |s| s.seed;
    ;
    /// The noise standard deviations by state part.
    noise => |s| Value::Dict(s.noise.items().map(|(k, v)| (k, Value::F64(v))).to_vec());
    ;
    #[new]
    #[pyo3(signature = (noise=None, delay=None, rate=None, seed=None))]
    fn new(noise: Opt<'_, '_>, delay: Opt<'_, '_>, rate: Opt<'_, '_>, seed: Opt<'_, '_>) -> PyResult<Self> {
        let rate = opt_real(rate, "rate")?;
        let seed = super::convert::opt_int(seed, "seed", 0, i64::MAX, 0)? as u64;
        Ok(PySensing { inner: Sensing::new(noise_arg(noise)?, opt_float(delay, "delay", 0.0)?, rate, seed)? })
    }

    /// `n` noisy measurements (n, 24) of the taut `state` (no delay; for checking the noise).
    fn measure<'py>(&self, py: Python<'py>, state: &Any<'py>, n: &Any<'py>) -> PyResult<Any<'py>> {
        let s = super::control::read_taut_state(state)?;
        let n = super::convert::int(n, "n", 1, 10_000_000)? as usize;
        shaped(py, self.inner.measure_many(&s, n)?, &[n, 24])
    }
}

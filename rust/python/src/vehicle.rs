//! `offsetquad.Rotors` and the vehicle arguments of `simulate`/`simulate_many` (issue 16):
//! conversion only, the physics is `offsetquad::vehicle`.

use super::convert::{array, float, opt_float, shape_str};
use crate::errors::{value_error, PyResult};
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::vehicle::{Disturbance, Drag, Dryden, External, Noise, RotorStats, Rotors, Sensing, Shape, Vehicle, Wind, WindState};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Rotors: positions (m, body), spins (±1), per-rotor thrust limits (N), yaw coefficient
/// (m) and first-order lag (s); the mixer between `(f, M)` and the rotor thrusts.
#[pyclass(frozen, name = "Rotors", module = "offsetquad._core")]
pub struct PyRotors {
    pub inner: Rotors,
}

/// A `(k, 3)` array of positions.
fn positions_arg(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Vector3<f64>>> {
    let a = array(obj, "positions")?;
    match a.shape.as_slice() {
        [_, 3] => Ok(a.data().chunks(3).map(Vector3::from_column_slice).collect()),
        s => Err(value_error(format!("positions must have shape (k, 3) in m (body frame), got shape {}", shape_str(s)))),
    }
}

/// A float array as a NumPy array of `shape`.
fn shaped<'py>(py: Python<'py>, v: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v).reshape(shape.to_vec())?.into_any())
}

#[pymethods]
impl PyRotors {
    #[new]
    #[pyo3(signature = (positions, spin, thrust_max, thrust_min=None, *, yaw_coeff, time_constant=None))]
    fn new(
        positions: &Bound<'_, PyAny>,
        spin: &Bound<'_, PyAny>,
        thrust_max: &Bound<'_, PyAny>,
        thrust_min: Option<&Bound<'_, PyAny>>,
        yaw_coeff: &Bound<'_, PyAny>,
        time_constant: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let pos = positions_arg(positions)?;
        let s = array(spin, "spin")?;
        if s.shape.len() != 1 {
            return Err(value_error(format!("spin must have shape (k,) with entries +1 or -1, got shape {}", shape_str(&s.shape))));
        }
        let inner = Rotors::new(
            &pos,
            &s.data(),
            float(thrust_max, "thrust_max")?,
            opt_float(thrust_min, "thrust_min", 0.0)?,
            float(yaw_coeff, "yaw_coeff")?,
            opt_float(time_constant, "time_constant", 0.0)?,
        )?;
        Ok(PyRotors { inner })
    }

    /// The X layout: four rotors at `arm_length` (m) on the diagonals (front-left, rear-left,
    /// rear-right, front-right; spins +1, -1, +1, -1), thrust in [0, thrust_max] N.
    #[staticmethod]
    #[pyo3(signature = (arm_length, thrust_max, yaw_coeff, time_constant=None))]
    fn quad_x(
        arm_length: &Bound<'_, PyAny>,
        thrust_max: &Bound<'_, PyAny>,
        yaw_coeff: &Bound<'_, PyAny>,
        time_constant: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let inner = Rotors::quad_x(
            float(arm_length, "arm_length")?,
            float(thrust_max, "thrust_max")?,
            float(yaw_coeff, "yaw_coeff")?,
            opt_float(time_constant, "time_constant", 0.0)?,
        )?;
        Ok(PyRotors { inner })
    }

    /// Number of rotors k.
    #[getter]
    fn count(&self) -> usize {
        self.inner.count()
    }
    /// Rotor positions (k, 3), m, body frame.
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = self.inner.positions().iter().flat_map(|p| p.iter().copied()).collect();
        shaped(py, v, &[self.inner.count(), 3])
    }
    /// Reaction-torque signs (k,): +1 puts the rotor's drag torque about +b3.
    #[getter]
    fn spin<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.spin())
    }
    /// Per-rotor upper thrust limit, N.
    #[getter]
    fn thrust_max(&self) -> f64 {
        self.inner.thrust_max()
    }
    /// Per-rotor lower thrust limit, N.
    #[getter]
    fn thrust_min(&self) -> f64 {
        self.inner.thrust_min()
    }
    /// Reaction torque per thrust, m.
    #[getter]
    fn yaw_coeff(&self) -> f64 {
        self.inner.yaw_coeff()
    }
    /// First-order lag time constant, s (0: none).
    #[getter]
    fn time_constant(&self) -> f64 {
        self.inner.time_constant()
    }
    /// The allocation matrix B (4, k): (f, M_x, M_y, M_z) = B @ thrusts.
    #[getter]
    fn allocation_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let k = self.inner.count();
        let v = (0..4).flat_map(|r| (0..k).map(move |i| (r, i))).map(|(r, i)| self.inner.allocation_column(i)[r]).collect();
        shaped(py, v, &[4, k])
    }
    /// The mixer B⁺ (k, 4): the unconstrained thrusts of (f, M_x, M_y, M_z).
    #[getter]
    fn mixer<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let k = self.inner.count();
        let v = (0..k).flat_map(|i| self.inner.mixer_row(i).iter().copied().collect::<Vec<_>>()).collect();
        shaped(py, v, &[k, 4])
    }

    /// The unconstrained rotor thrusts (k,) N for thrust (N) and moment (3,) N m body.
    fn mix<'py>(&self, py: Python<'py>, thrust: &Bound<'py, PyAny>, moment: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (f, m) = (float(thrust, "thrust")?, Vector3::from(super::convert::vec3(moment, "moment")?));
        Ok(PyArray1::from_slice(py, &self.inner.mix(f, &m)[..self.inner.count()]))
    }

    /// `(thrusts (k,), saturated)`: the rotor thrusts within the limits by the priority
    /// collective thrust, then roll/pitch, then yaw.
    fn allocate<'py>(
        &self,
        py: Python<'py>,
        thrust: &Bound<'py, PyAny>,
        moment: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, bool)> {
        let (f, m) = (float(thrust, "thrust")?, Vector3::from(super::convert::vec3(moment, "moment")?));
        let a = self.inner.allocate(f, &m);
        Ok((PyArray1::from_slice(py, &a.thrusts[..self.inner.count()]), a.saturated))
    }

    /// `(thrust, moment)`: the body wrench (N; (3,) N m body) of rotor thrusts (k,) N.
    fn wrench<'py>(&self, py: Python<'py>, thrusts: &Bound<'py, PyAny>) -> PyResult<(f64, Bound<'py, PyArray1<f64>>)> {
        let t = array(thrusts, "thrusts")?;
        if t.shape != [self.inner.count()] {
            return Err(value_error(format!("thrusts must have shape ({},), got shape {}", self.inner.count(), shape_str(&t.shape))));
        }
        offsetquad::error::check_finite("thrusts", &t.data())?;
        let (f, m) = self.inner.wrench(&t.data());
        Ok((f, PyArray1::from_slice(py, m.as_slice())))
    }

    fn __repr__(&self) -> String {
        let r = &self.inner;
        format!(
            "Rotors(count={}, thrust_min={}, thrust_max={}, yaw_coeff={}, time_constant={})",
            r.count(),
            r.thrust_min(),
            r.thrust_max(),
            r.yaw_coeff(),
            r.time_constant()
        )
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PyRotors>().is_ok_and(|o| o.get().inner == self.inner)
    }
}

/// The vehicle stage of `simulate` and the function of a `Disturbance.callback`.
pub(crate) fn vehicle_and_callback(
    rotors: Option<&Bound<'_, PyAny>>,
    wind: Option<&Bound<'_, PyAny>>,
    drag: Option<&Bound<'_, PyAny>>,
    sensing: Option<&Bound<'_, PyAny>>,
    disturbance: Option<&Bound<'_, PyAny>>,
) -> PyResult<(Vehicle, Option<super::vehicle_callback::PyDisturbanceFn>)> {
    let callback =
        disturbance.and_then(|d| d.cast::<PyDisturbance>().ok()).and_then(|d| d.get().callback.as_ref().map(|c| c.clone_ref(d.py())));
    let plain = disturbance.filter(|_| callback.is_none());
    let mut v = vehicle_arg(rotors, wind, drag, sensing, plain)?;
    if callback.is_some() {
        v.disturbance = disturbance.and_then(|d| d.cast::<PyDisturbance>().ok()).map(|d| d.get().inner);
    }
    Ok((v, callback.map(super::vehicle_callback::PyDisturbanceFn::new)))
}

/// The vehicle stage of a run from the `rotors`, `wind`, `drag`, `sensing` and `disturbance`
/// arguments (each None or its class; a `Disturbance.callback` is refused: it runs in
/// `simulate` only).
pub(crate) fn vehicle_arg(
    rotors: Option<&Bound<'_, PyAny>>,
    wind: Option<&Bound<'_, PyAny>>,
    drag: Option<&Bound<'_, PyAny>>,
    sensing: Option<&Bound<'_, PyAny>>,
    disturbance: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vehicle> {
    fn get<T: Copy, C>(o: Option<&Bound<'_, PyAny>>, name: &str, class: &str, f: impl Fn(&C) -> T) -> PyResult<Option<T>>
    where
        C: pyo3::PyClass<Frozen = pyo3::pyclass::boolean_struct::True> + Sync,
    {
        match o.filter(|r| !r.is_none()) {
            None => Ok(None),
            Some(r) => Ok(Some(f(r
                .cast::<C>()
                .map_err(|_| {
                    crate::errors::type_error(format!("{name} must be None or an offsetquad.{class}, got {}", super::convert::type_name(r)))
                })?
                .get()))),
        }
    }
    Ok(Vehicle {
        rotors: get(rotors, "rotors", "Rotors", |r: &PyRotors| r.inner)?,
        wind: get(wind, "wind", "Wind", |w: &PyWind| w.inner)?,
        drag: get(drag, "drag", "Drag", |d: &PyDrag| d.inner)?,
        sensing: get(sensing, "sensing", "Sensing", |s: &PySensing| s.inner)?,
        disturbance: match disturbance.and_then(|d| d.cast::<PyDisturbance>().ok()).filter(|d| d.get().callback.is_some()) {
            Some(_) => return Err(value_error("disturbance: a Disturbance.callback runs in simulate only (it calls Python at every step); simulate_many and Batch run without Python: use Disturbance.constant, sinusoid or pulse")),
            None => get(disturbance, "disturbance", "Disturbance", |d: &PyDisturbance| d.inner)?,
        },
    })
}

/// A 3-vector argument that may also be one number (the same on every axis).
fn vec3_or_scalar(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vector3<f64>> {
    match super::convert::is_array_like(obj) {
        true => Ok(Vector3::from(super::convert::vec3(obj, name)?)),
        false => Ok(Vector3::repeat(float(obj, name)?)),
    }
}

/// The air velocity as a function of time (m/s, world): constant, sinusoid or Dryden.
#[pyclass(frozen, name = "Wind", module = "offsetquad._core")]
pub struct PyWind {
    pub inner: Wind,
}

#[pymethods]
impl PyWind {
    /// A constant air velocity `v` (3,) m/s, world.
    #[staticmethod]
    fn constant(v: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyWind { inner: Wind::constant(Vector3::from(super::convert::vec3(v, "v")?))? })
    }

    /// `mean + amplitude * sin(2 pi frequency t + phase)` per world axis (m/s, Hz, rad).
    #[staticmethod]
    #[pyo3(signature = (mean, amplitude, frequency, phase=None))]
    fn sinusoid(
        mean: &Bound<'_, PyAny>,
        amplitude: &Bound<'_, PyAny>,
        frequency: &Bound<'_, PyAny>,
        phase: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let phase = phase.map(|p| vec3_or_scalar(p, "phase")).transpose()?.unwrap_or_else(Vector3::zeros);
        let inner = Wind::sinusoid(
            vec3_or_scalar(mean, "mean")?,
            vec3_or_scalar(amplitude, "amplitude")?,
            vec3_or_scalar(frequency, "frequency")?,
            phase,
        )?;
        Ok(PyWind { inner })
    }

    /// The mean wind (3,) m/s plus Dryden turbulence of `intensity` (sigma_u, v, w) m/s and
    /// `length_scale` (L_u, v, w) m (each a number or 3), from the random stream `seed`.
    #[staticmethod]
    #[pyo3(signature = (mean, intensity, length_scale, seed=None))]
    fn dryden(
        mean: &Bound<'_, PyAny>,
        intensity: &Bound<'_, PyAny>,
        length_scale: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let seed = super::convert::opt_int(seed, "seed", 0, i64::MAX, 0)? as u64;
        let d = Dryden::new(
            Vector3::from(super::convert::vec3(mean, "mean")?),
            vec3_or_scalar(intensity, "intensity")?,
            vec3_or_scalar(length_scale, "length_scale")?,
            seed,
        )?;
        Ok(PyWind { inner: Wind::Dryden(d) })
    }

    /// The air velocities (n, 3) m/s at t = 0, dt, ..., (n-1) dt: what a run with step `dt`
    /// holds over its steps.
    fn sample<'py>(&self, py: Python<'py>, dt: &Bound<'py, PyAny>, n: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let dt = offsetquad::error::check_positive("dt", float(dt, "dt")?)?;
        let n = super::convert::int(n, "n", 1, 100_000_000)? as usize;
        let mut st = WindState::new(&self.inner);
        let mut out = offsetquad::alloc::try_with_capacity("n", 3 * n)?;
        for _ in 0..n {
            out.extend_from_slice(st.velocity().as_slice());
            st.advance(dt);
        }
        shaped(py, out, &[n, 3])
    }

    /// Dryden only: the one-sided PSD of gust axis `axis` (0 u, 1 v, 2 w) at `omega` rad/s,
    /// (m/s)^2 / (rad/s) (MIL-F-8785C).
    fn psd(&self, axis: usize, omega: &Bound<'_, PyAny>) -> PyResult<f64> {
        match (&self.inner, axis) {
            (Wind::Dryden(d), 0..=2) => Ok(d.psd(axis, float(omega, "omega")?)),
            (Wind::Dryden(_), _) => Err(value_error(format!("axis must be 0, 1 or 2, got {axis}"))),
            _ => Err(value_error("psd is defined for Wind.dryden only")),
        }
    }

    /// The mean air velocity (3,) m/s, world.
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.mean().as_slice())
    }
    /// Dryden only: the turbulence intensities (sigma_u, v, w) (3,) m/s (None otherwise).
    #[getter]
    fn intensity<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        let Wind::Dryden(d) = &self.inner else { return None };
        Some(PyArray1::from_slice(py, d.intensity.as_slice()))
    }

    /// The same wind with `mean` (3,) m/s, and for Dryden `intensity` (a number or 3) m/s
    /// and `seed`, replaced where given.
    #[pyo3(signature = (mean=None, intensity=None, seed=None))]
    fn replace(
        &self,
        mean: Option<&Bound<'_, PyAny>>,
        intensity: Option<&Bound<'_, PyAny>>,
        seed: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let mean = mean.map(|m| super::convert::vec3(m, "mean").map(Vector3::from)).transpose()?;
        let intensity = intensity.map(|i| vec3_or_scalar(i, "intensity")).transpose()?;
        let seed = seed.map(|s| super::convert::int(s, "seed", 0, i64::MAX).map(|v| v as u64)).transpose()?;
        Ok(PyWind { inner: self.inner.replace(mean, intensity, seed)? })
    }

    /// Dryden only: the gust axes e_u, e_v, e_w as the columns of a (3, 3) array (world).
    #[getter]
    fn axes<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Wind::Dryden(d) = &self.inner else { return Ok(None) };
        let a = d.axes();
        Ok(Some(shaped(py, (0..9).map(|k| a[(k / 3, k % 3)]).collect(), &[3, 3])?))
    }

    fn __repr__(&self) -> String {
        match &self.inner {
            Wind::Constant(v) => format!("Wind.constant({:?})", v.as_slice()),
            Wind::Sinusoid { mean, .. } => format!("Wind.sinusoid(mean={:?}, ...)", mean.as_slice()),
            Wind::Dryden(d) => format!(
                "Wind.dryden(mean={:?}, intensity={:?}, length_scale={:?}, seed={})",
                d.mean.as_slice(),
                d.intensity.as_slice(),
                d.length_scale.as_slice(),
                d.seed
            ),
        }
    }
}

/// Drag: linear (N s/m) and quadratic (N s^2/m^2) on the quadrotor per body axis, the load's
/// C_d A (m^2), the air density (kg/m^3).
#[pyclass(frozen, name = "Drag", module = "offsetquad._core")]
pub struct PyDrag {
    pub inner: Drag,
}

#[pymethods]
impl PyDrag {
    #[new]
    #[pyo3(signature = (quad_linear=None, quad_quadratic=None, load_cd_area=None, air_density=None))]
    fn new(
        quad_linear: Option<&Bound<'_, PyAny>>,
        quad_quadratic: Option<&Bound<'_, PyAny>>,
        load_cd_area: Option<&Bound<'_, PyAny>>,
        air_density: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let v = |o: Option<&Bound<'_, PyAny>>, name: &str| {
            o.map(|x| vec3_or_scalar(x, name)).transpose().map(|x| x.unwrap_or_else(Vector3::zeros))
        };
        let inner = Drag::new(
            v(quad_linear, "quad_linear")?,
            v(quad_quadratic, "quad_quadratic")?,
            opt_float(load_cd_area, "load_cd_area", 0.0)?,
            opt_float(air_density, "air_density", 1.225)?,
        )?;
        Ok(PyDrag { inner })
    }

    /// `(force_quad (3,) N world, force_load (3,) N world)` at the taut state `state` in the
    /// air velocity `wind` (3,) m/s.
    fn forces<'py>(
        &self,
        py: Python<'py>,
        p: &Bound<'py, super::params::PyParams>,
        state: &Bound<'py, PyAny>,
        wind: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        let s = super::control::read_taut_state(state)?;
        let e = self.inner.forces(&p.get().inner, &s, &Vector3::from(super::convert::vec3(wind, "wind")?));
        Ok((PyArray1::from_slice(py, e.force_quad.as_slice()), PyArray1::from_slice(py, e.force_load.as_slice())))
    }

    fn __repr__(&self) -> String {
        let d = &self.inner;
        format!(
            "Drag(quad_linear={:?}, quad_quadratic={:?}, load_cd_area={}, air_density={})",
            d.quad_linear.as_slice(),
            d.quad_quadratic.as_slice(),
            d.load_cd_area,
            d.air_density
        )
    }
}

/// The noise standard deviations by state part: a dict with keys among x_load (m), v_load
/// (m/s), q (rad), omega (rad/s), R (rad), Omega (rad/s); missing ones are 0.
fn noise_arg(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Noise> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(Noise::default()) };
    let d = obj.cast::<PyDict>().map_err(|_| {
        crate::errors::type_error(format!(
            "noise must be a dict of standard deviations by state part, got {}",
            super::convert::type_name(obj)
        ))
    })?;
    let mut n = Noise::default();
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| crate::errors::type_error("noise keys must be str"))?;
        let slot = match key.as_str() {
            "x_load" => &mut n.x_load,
            "v_load" => &mut n.v_load,
            "q" => &mut n.q,
            "omega" => &mut n.omega,
            "R" => &mut n.rot,
            "Omega" => &mut n.big_omega,
            other => return Err(value_error(format!("noise has no key {other:?}; expected x_load, v_load, q, omega, R, Omega"))),
        };
        *slot = float(&v, &format!("noise.{key}"))?;
    }
    Ok(n)
}

/// Sensing: the controller sees a noisy (standard deviations `noise` by state part), delayed
/// (`delay` s), possibly slower-sampled (`rate` Hz) state; noise stream `seed`.
#[pyclass(frozen, name = "Sensing", module = "offsetquad._core")]
pub struct PySensing {
    pub inner: Sensing,
}

#[pymethods]
impl PySensing {
    #[new]
    #[pyo3(signature = (noise=None, delay=None, rate=None, seed=None))]
    fn new(
        noise: Option<&Bound<'_, PyAny>>,
        delay: Option<&Bound<'_, PyAny>>,
        rate: Option<&Bound<'_, PyAny>>,
        seed: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let rate = rate.filter(|r| !r.is_none()).map(|r| float(r, "rate")).transpose()?;
        let seed = super::convert::opt_int(seed, "seed", 0, i64::MAX, 0)? as u64;
        Ok(PySensing { inner: Sensing::new(noise_arg(noise)?, opt_float(delay, "delay", 0.0)?, rate, seed)? })
    }

    /// The noise standard deviations by state part.
    #[getter]
    fn noise<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let n = &self.inner.noise;
        let d = PyDict::new(py);
        for (k, v) in [("x_load", n.x_load), ("v_load", n.v_load), ("q", n.q), ("omega", n.omega), ("R", n.rot), ("Omega", n.big_omega)] {
            d.set_item(k, v)?;
        }
        Ok(d)
    }
    /// Delay, s.
    #[getter]
    fn delay(&self) -> f64 {
        self.inner.delay
    }
    /// Measurement rate, Hz (None: every step).
    #[getter]
    fn rate(&self) -> Option<f64> {
        self.inner.rate
    }
    /// Seed of the noise stream.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed
    }

    /// `n` noisy measurements (n, 24) of the taut `state` (no delay; for checking the noise).
    fn measure<'py>(&self, py: Python<'py>, state: &Bound<'py, PyAny>, n: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let s = super::control::read_taut_state(state)?;
        let n = super::convert::int(n, "n", 1, 10_000_000)? as usize;
        let plain = Sensing { delay: 0.0, rate: None, ..self.inner };
        let mut st = offsetquad::vehicle::SensorState::new(&plain, 1.0)?;
        let mut out = offsetquad::alloc::try_with_capacity("n", 24 * n)?;
        for _ in 0..n {
            out.extend_from_slice(&st.measure(&s).to_array());
        }
        shaped(py, out, &[n, 24])
    }

    fn __repr__(&self) -> String {
        format!("Sensing(delay={}, rate={:?}, seed={})", self.inner.delay, self.inner.rate, self.inner.seed)
    }
}

/// The external forces of a disturbance term from its Python arguments (each None or (3,)).
fn external_arg(
    force_quad: Option<&Bound<'_, PyAny>>,
    moment: Option<&Bound<'_, PyAny>>,
    force_load: Option<&Bound<'_, PyAny>>,
) -> PyResult<External> {
    let v = |o: Option<&Bound<'_, PyAny>>, name: &str| -> PyResult<Vector3<f64>> {
        Ok(o.filter(|x| !x.is_none()).map(|x| super::convert::vec3(x, name)).transpose()?.map_or_else(Vector3::zeros, Vector3::from))
    };
    Ok(External { force_quad: v(force_quad, "force_quad")?, moment: v(moment, "moment")?, force_load: v(force_load, "force_load")? })
}

/// External forces as functions of time: a sum of terms (constant, sinusoid, pulse), each a
/// force on the quadrotor (N, world), a moment on it (N m, body) and a force on the load (N,
/// world); `a + b` adds two.
#[pyclass(frozen, name = "Disturbance", module = "offsetquad._core")]
pub struct PyDisturbance {
    pub inner: Disturbance,
    /// `Disturbance.callback`'s function (at most one per disturbance).
    pub callback: Option<Py<PyAny>>,
}

impl From<Disturbance> for PyDisturbance {
    fn from(inner: Disturbance) -> Self {
        PyDisturbance { inner, callback: None }
    }
}

#[pymethods]
impl PyDisturbance {
    /// Constant forces and moment.
    #[staticmethod]
    #[pyo3(signature = (force_quad=None, moment=None, force_load=None))]
    fn constant(
        force_quad: Option<&Bound<'_, PyAny>>,
        moment: Option<&Bound<'_, PyAny>>,
        force_load: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        Ok(Disturbance::new(Shape::Constant, external_arg(force_quad, moment, force_load)?)?.into())
    }

    /// The given amplitudes times sin(2 pi frequency t + phase): Hz, rad.
    #[staticmethod]
    #[pyo3(signature = (frequency, force_quad=None, moment=None, force_load=None, phase=None))]
    fn sinusoid(
        frequency: &Bound<'_, PyAny>,
        force_quad: Option<&Bound<'_, PyAny>>,
        moment: Option<&Bound<'_, PyAny>>,
        force_load: Option<&Bound<'_, PyAny>>,
        phase: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let shape = Shape::Sinusoid { frequency: float(frequency, "frequency")?, phase: opt_float(phase, "phase", 0.0)? };
        Ok(Disturbance::new(shape, external_arg(force_quad, moment, force_load)?)?.into())
    }

    /// The given values on start <= t < start + duration (s), zero elsewhere.
    #[staticmethod]
    #[pyo3(signature = (start, duration, force_quad=None, moment=None, force_load=None))]
    fn pulse(
        start: &Bound<'_, PyAny>,
        duration: &Bound<'_, PyAny>,
        force_quad: Option<&Bound<'_, PyAny>>,
        moment: Option<&Bound<'_, PyAny>>,
        force_load: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let shape = Shape::Pulse { start: float(start, "start")?, duration: float(duration, "duration")? };
        Ok(Disturbance::new(shape, external_arg(force_quad, moment, force_load)?)?.into())
    }

    /// `fn(t, state) -> (force_quad (3,) N world, moment (3,) N m body, force_load (3,) N
    /// world)`, called at each sample with the true state (24,) (slack layout while slack) and
    /// held over the step; `simulate` only (it calls Python at every step).
    #[staticmethod]
    #[pyo3(name = "callback")]
    fn from_callback(r#fn: &Bound<'_, PyAny>) -> PyResult<Self> {
        if !r#fn.is_callable() {
            return Err(crate::errors::type_error(format!("fn must be callable, got {}", super::convert::type_name(r#fn))));
        }
        Ok(PyDisturbance { inner: Disturbance::zero(), callback: Some(r#fn.clone().unbind()) })
    }

    /// True for a `Disturbance.callback` (or a sum holding one).
    #[getter]
    fn has_callback(&self) -> bool {
        self.callback.is_some()
    }

    /// `(force_quad, moment, force_load)` at `t` (s), each (3,) (native terms only).
    fn at<'py>(
        &self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        let e = self.inner.at(float(t, "t")?);
        Ok((
            PyArray1::from_slice(py, e.force_quad.as_slice()),
            PyArray1::from_slice(py, e.moment.as_slice()),
            PyArray1::from_slice(py, e.force_load.as_slice()),
        ))
    }

    fn __add__(&self, other: &Bound<'_, PyAny>) -> PyResult<Self> {
        let o = other.cast::<PyDisturbance>().map_err(|_| crate::errors::type_error("a Disturbance can only be added to a Disturbance"))?;
        let callback = match (&self.callback, &o.get().callback) {
            (Some(_), Some(_)) => return Err(value_error("a Disturbance can hold at most one callback")),
            (a, b) => a.as_ref().or(b.as_ref()).map(|c| c.clone_ref(other.py())),
        };
        Ok(PyDisturbance { inner: self.inner.plus(&o.get().inner)?, callback })
    }

    fn __repr__(&self) -> String {
        format!("Disturbance({} terms{})", self.inner.terms().len(), if self.callback.is_some() { ", callback" } else { "" })
    }
}

/// The rotor tally as a dict (`samples`, `saturated`, `saturated_fraction`, ...), or None.
pub(crate) fn rotor_stats<'py>(py: Python<'py>, st: Option<&RotorStats>) -> PyResult<Option<Bound<'py, PyDict>>> {
    let Some(st) = st else { return Ok(None) };
    let d = PyDict::new(py);
    d.set_item("samples", st.samples)?;
    d.set_item("saturated", st.saturated)?;
    d.set_item("saturated_fraction", st.saturated_fraction())?;
    d.set_item("first_saturation", st.first_saturation)?;
    d.set_item("negative", st.negative)?;
    d.set_item("first_negative", st.first_negative)?;
    d.set_item("min_command", st.min_command)?;
    d.set_item("max_command", st.max_command)?;
    Ok(Some(d))
}

/// Puts `rotor_thrust` (shape `lead + (k,)`, or None) and `rotor_stats` into `d`.
pub(crate) fn rotor_items<'py>(
    d: &Bound<'py, PyDict>,
    thrust: Vec<f64>,
    lead: &[usize],
    k: usize,
    stats: Option<&RotorStats>,
) -> PyResult<()> {
    let py = d.py();
    if k == 0 {
        d.set_item("rotor_thrust", py.None())?;
    } else {
        let shape: Vec<usize> = lead.iter().copied().chain([k]).collect();
        d.set_item("rotor_thrust", shaped(py, thrust, &shape)?)?;
    }
    d.set_item("rotor_stats", rotor_stats(py, stats)?)?;
    Ok(())
}

/// One control sample of a batch's rotors: `(thrust (N,), moment (N, 3), rotor_thrust (N, k),
/// saturated (N,))` from the actual rotor thrusts `rotor_thrust` (N, k; None: not started,
/// each starts at its command), commands `thrust` (N,) and `moment` (N, 3), step `dt` (s).
#[pyfunction]
#[pyo3(signature = (rotors, rotor_thrust, thrust, moment, dt))]
pub fn rotors_step<'py>(
    py: Python<'py>,
    rotors: &Bound<'py, PyRotors>,
    rotor_thrust: Option<&Bound<'py, PyAny>>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Vec<bool>)> {
    let r = rotors.get().inner;
    let (f, m) = (array(thrust, "thrust")?, array(moment, "moment")?);
    let n = f.shape.first().copied().unwrap_or(0);
    if f.shape.len() != 1 || m.shape != [n, 3] {
        return Err(value_error(format!(
            "thrust (N,) and moment (N, 3) expected, got shapes {} and {}",
            shape_str(&f.shape),
            shape_str(&m.shape)
        )));
    }
    let started = rotor_thrust.filter(|o| !o.is_none()).map(|o| array(o, "rotor_thrust")).transpose()?;
    let mut state = match &started {
        Some(a) if a.shape == [n, r.count()] => a.data().into_owned(),
        Some(a) => {
            return Err(value_error(format!("rotor_thrust must have shape ({n}, {}), got shape {}", r.count(), shape_str(&a.shape))))
        }
        None => vec![0.0; n * r.count()],
    };
    let (mut fb, mut mb, mut sat) = (vec![0.0; n], vec![0.0; 3 * n], vec![false; n]);
    let u = offsetquad::batch::Inputs { thrust: &f.data(), moment: &m.data() };
    offsetquad::vehicle::rotors::control_many(&r, &mut state, started.is_some(), u, float(dt, "dt")?, &mut fb, &mut mb, &mut sat)?;
    Ok((shaped(py, fb, &[n])?, shaped(py, mb, &[n, 3])?, shaped(py, state, &[n, r.count()])?, sat))
}

//! `offsetquad.Rotors` and the vehicle arguments of `simulate`/`simulate_many` (issue 16):
//! conversion only, the physics is `offsetquad::vehicle`.

use super::convert::{array, float, opt_float, shape_str};
use crate::errors::{value_error, PyResult};
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::vehicle::{RotorStats, Rotors, Vehicle};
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

/// The vehicle stage of a run from the `rotors` argument (None or an `oq.Rotors`).
pub(crate) fn vehicle_arg(rotors: Option<&Bound<'_, PyAny>>) -> PyResult<Vehicle> {
    let rotors = match rotors.filter(|r| !r.is_none()) {
        None => None,
        Some(r) => Some(
            r.cast::<PyRotors>()
                .map_err(|_| {
                    crate::errors::type_error(format!("rotors must be None or an offsetquad.Rotors, got {}", super::convert::type_name(r)))
                })?
                .get()
                .inner,
        ),
    };
    Ok(Vehicle { rotors })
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

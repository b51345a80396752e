//! The vehicle stage stepped from outside `simulate` (`rotors_step`, `step_external`,
//! `ExternalBatch`) and its record items: conversion only; the steps are
//! `offsetquad::vehicle::rotors` and `offsetquad::vehicle::batch`.

use crate::args_sim::to_py;
use crate::convert::given;
use crate::convert::{array, float, Any};
use crate::errors::{type_error, PyResult};
use crate::vehicle::{Opt, PyRotors};
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::fields::Value;
use offsetquad::present::rotor_state;
use offsetquad::vehicle::batch::{step_external_many, ExternalBatch, Held};
use pyo3::prelude::*;
use std::sync::Mutex;

#[doc = pydoc!(rotors_step)]
#[pyfunction]
#[pyo3(signature = (rotors, rotor_thrust, thrust, moment, dt))]
pub fn rotors_step<'py>(
    py: Python<'py>,
    rotors: &Any<'py>,
    rotor_thrust: Opt<'_, 'py>,
    thrust: &Any<'py>,
    moment: &Any<'py>,
    dt: &Any<'py>,
) -> PyResult<(Any<'py>, Any<'py>, Any<'py>, Vec<bool>)> {
    let rotors = rotors
        .cast::<PyRotors>()
        .map_err(|_| type_error(format!("rotors must be an offsetquad.Rotors, got {}", crate::convert::type_name(rotors))))?;
    let (r, f, m) = (rotors.get().inner, array(thrust, "thrust")?, array(moment, "moment")?);
    let started = given(rotor_thrust).map(|o| array(o, "rotor_thrust")).transpose()?;
    let given_state = started.as_ref().map(|a| (a.data(), a.shape.as_slice()));
    let (n, mut state) = rotor_state(&f.shape, &m.shape, given_state.as_ref().map(|(d, s)| (d.as_ref(), *s)), r.count())?;
    let (mut fb, mut mb, mut sat) = (vec![0.0; n], vec![0.0; 3 * n], vec![false; n]);
    let u = offsetquad::batch::Inputs { thrust: &f.data(), moment: &m.data() };
    offsetquad::vehicle::rotors::control_many(&r, &mut state, started.is_some(), u, float(dt, "dt")?, &mut fb, &mut mb, &mut sat)?;
    Ok((to_py(py, Value::array1(fb))?, to_py(py, Value::array(mb, &[n, 3]))?, to_py(py, Value::array(state, &[n, r.count()]))?, sat))
}

/// An optional float array argument (empty when None).
fn opt_values(o: Opt<'_, '_>, name: &str) -> PyResult<Vec<f64>> {
    Ok(given(o).map(|v| array(v, name)).transpose()?.map_or_else(Vec::new, |a| a.data().into_owned()))
}

#[doc = pydoc!(step_external)]
#[pyfunction]
#[pyo3(signature = (params, states, thrust, moment, dt, drag=None, wind=None, external=None))]
#[allow(clippy::too_many_arguments)]
pub fn step_external<'py>(
    py: Python<'py>,
    params: &Bound<'py, PyAny>,
    states: &Bound<'py, PyAny>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
    drag: Opt<'_, 'py>,
    wind: Opt<'_, 'py>,
    external: Opt<'_, 'py>,
) -> PyResult<Bound<'py, PyAny>> {
    let (plants, s) = (super::sim::params_list(params)?, array(states, "states")?);
    let mut x = s.data().into_owned();
    let (f, m) = (array(thrust, "thrust")?, array(moment, "moment")?);
    let (w, e) = (opt_values(wind, "wind")?, opt_values(external, "external")?);
    let drag = super::vehicle::vehicle_arg(None, None, drag, None, None)?.drag;
    let u = Held { thrust: &f.data(), moment: &m.data(), wind: &w, external: &e };
    step_external_many(&plants, &mut x, u, drag.as_ref(), float(dt, "dt")?, s.shape.len() == 2)?;
    Ok(PyArray1::from_vec(py, x).reshape(s.shape.clone())?.into_any())
}

#[doc = pydoc!(ExternalBatch)]
#[pyclass(name = "ExternalBatch", module = "offsetquad._core")]
pub struct PyExternalBatch {
    inner: Mutex<ExternalBatch>,
}

#[pymethods]
impl PyExternalBatch {
    #[new]
    #[pyo3(signature = (n, wind=None, drag=None, disturbance=None))]
    fn new(n: &Bound<'_, PyAny>, wind: Opt<'_, '_>, drag: Opt<'_, '_>, disturbance: Opt<'_, '_>) -> PyResult<Self> {
        let v = super::vehicle::vehicle_arg(None, wind, drag, None, disturbance)?;
        let n = crate::convert::int(n, "n", 1, 1 << 40)? as usize;
        Ok(PyExternalBatch { inner: Mutex::new(ExternalBatch::new(n, v.wind.as_ref(), v.drag, v.disturbance)?) })
    }

    #[doc = pydoc!(ExternalBatch.step)]
    fn step(
        &self,
        params: &Bound<'_, PyAny>,
        states: &Bound<'_, PyAny>,
        thrust: &Bound<'_, PyAny>,
        moment: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let plants = super::sim::params_list(params)?;
        let (f, m, h) = (array(thrust, "thrust")?, array(moment, "moment")?, float(dt, "dt")?);
        let states = super::state::rows_arg(states, "states")?;
        let mut rw = states.try_readwrite().map_err(|e| crate::errors::value_error(format!("states: {e}")))?;
        let x = super::state::rows_mut(&mut rw, "states")?;
        let mut b = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        Ok(b.step(&plants, x, &f.data(), &m.data(), h)?)
    }

    #[doc = pydoc!(ExternalBatch.time)]
    #[getter]
    fn time(&self) -> f64 {
        self.inner.lock().unwrap_or_else(|p| p.into_inner()).time()
    }

    fn __repr__(&self) -> String {
        format!("ExternalBatch(time={})", self.time())
    }

    #[doc = pydoc!(ExternalBatch.__copy__)]
    fn __copy__(&self) -> Self {
        PyExternalBatch { inner: Mutex::new(self.inner.lock().unwrap_or_else(|p| p.into_inner()).clone()) }
    }

    #[doc = pydoc!(ExternalBatch.__deepcopy__)]
    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.__copy__()
    }
}

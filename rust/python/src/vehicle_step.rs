//! `offsetquad._core.step_external` and `ExternalBatch`: conversion only; the steps are
//! `offsetquad::vehicle::batch`.

use crate::convert::{array, float};
use crate::errors::PyResult;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use offsetquad::vehicle::batch::{step_external_many, ExternalBatch, Held};
use pyo3::prelude::*;
use std::sync::Mutex;

type Opt<'a, 'py> = Option<&'a Bound<'py, PyAny>>;

/// An optional float array argument (empty when None).
fn opt_values(o: Opt<'_, '_>, name: &str) -> PyResult<Vec<f64>> {
    Ok(o.filter(|v| !v.is_none()).map(|v| array(v, name)).transpose()?.map_or_else(Vec::new, |a| a.data().into_owned()))
}

/// One taut RK4 step of `dt` (s) with drag (`drag`, an offsetquad.Drag, or None) in the held
/// air velocity `wind` ((3,) or (N, 3) m/s, world; None: still air) and the held external
/// forces `external` ((9,) or (N, 9): force on the quadrotor N world, moment N m body, force
/// on the load N world; None: none), then projection: the plant step of `simulate` with
/// those options. `states` (24,) or (N, 24); `params` one Params or a list of N.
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
    step_external_many(&plants, &mut x, u, drag.as_ref(), float(dt, "dt")?)?;
    Ok(PyArray1::from_vec(py, x).reshape(s.shape.clone())?.into_any())
}

/// The wind (each system its own Dryden stream, seed + i), drag and disturbance of `n`
/// systems stepped together, for `offsetquad.Batch`; `time` is the sum of the steps taken.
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

    /// Steps `states` (N, 24) C-contiguous float64 in place by `dt` (s) with the held
    /// `thrust` (N,) and `moment` (N, 3); all or nothing.
    fn step(
        &self,
        params: &Bound<'_, PyAny>,
        states: &Bound<'_, PyArray2<f64>>,
        thrust: &Bound<'_, PyAny>,
        moment: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let plants = super::sim::params_list(params)?;
        let (f, m, h) = (array(thrust, "thrust")?, array(moment, "moment")?, float(dt, "dt")?);
        let mut rw = states.try_readwrite().map_err(|e| crate::errors::value_error(format!("states: {e}")))?;
        let x = rw.as_slice_mut().map_err(|_| crate::errors::value_error("states must be C-contiguous"))?;
        let mut b = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        Ok(b.step(&plants, x, &f.data(), &m.data(), h)?)
    }

    /// The time of the steps taken, s.
    #[getter]
    fn time(&self) -> f64 {
        self.inner.lock().unwrap_or_else(|p| p.into_inner()).time()
    }

    fn __repr__(&self) -> String {
        format!("ExternalBatch(time={})", self.time())
    }
}

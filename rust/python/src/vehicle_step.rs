//! `offsetquad._core.step_external`: conversion only; the step is
//! `offsetquad::vehicle::batch::step_external_many`.

use crate::convert::array;
use crate::errors::PyResult;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::vehicle::batch::{step_external_many, Held};
use pyo3::prelude::*;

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
    drag: Option<&Bound<'py, PyAny>>,
    wind: Option<&Bound<'py, PyAny>>,
    external: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let plants = super::sim::params_list(params)?;
    let s = array(states, "states")?;
    let mut x = s.data().into_owned();
    let opt = |o: Option<&Bound<'py, PyAny>>, name: &str| -> PyResult<Vec<f64>> {
        Ok(o.filter(|v| !v.is_none()).map(|v| array(v, name)).transpose()?.map_or_else(Vec::new, |a| a.data().into_owned()))
    };
    let (f, m) = (array(thrust, "thrust")?, array(moment, "moment")?);
    let (w, e) = (opt(wind, "wind")?, opt(external, "external")?);
    let drag = super::vehicle::vehicle_arg(None, None, drag, None, None)?.drag;
    let u = Held { thrust: &f.data(), moment: &m.data(), wind: &w, external: &e };
    step_external_many(&plants, &mut x, u, drag.as_ref(), crate::convert::float(dt, "dt")?)?;
    Ok(PyArray1::from_vec(py, x).reshape(s.shape.clone())?.into_any())
}

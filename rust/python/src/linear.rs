//! Linearisation and stability (`offsetquad::linear`): converts the arguments and the results
//! only. The Python wrappers are in `python/offsetquad/linear.py`.

use crate::args_sim::{dict, to_py};
use crate::control::{read_taut_state, PyController};
use crate::convert::{float, vec3, Any, Arr1};
use crate::errors::PyResult;
use crate::params::Par;
use nalgebra::{DMatrix, Vector3};
use numpy::PyArray1;
use offsetquad::control::{Controller, GeometricController};
use offsetquad::fields::Value;
use offsetquad::linear::{self, Stability};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A `controller` argument of the analyses: a native geometric controller (else a TypeError
/// naming the argument, the classes and what was given).
pub struct Ctl<'py>(PyRef<'py, PyController>);

impl<'a, 'py> FromPyObject<'a, 'py> for Ctl<'py> {
    type Error = crate::errors::Fail;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let got = || crate::errors::type_error(format!("{GEOMETRIC}, got {}", crate::convert::type_name(&obj)));
        let c = obj.cast::<PyController>().map_err(|_| got())?.try_borrow()?;
        c.inner.geometric().ok_or_else(got)?;
        Ok(Ctl(c))
    }
}

impl std::ops::Deref for Ctl<'_> {
    type Target = PyController;
    fn deref(&self) -> &PyController {
        &self.0
    }
}

/// What the analyses take.
const GEOMETRIC: &str = "controller must be an OffsetController or a ZeroOffsetController";
type Dict<'py> = Bound<'py, PyDict>;
/// A stability analysis of the core (`closed_loop_eigenvalues`, `floquet`).
type Analysis = fn(&offsetquad::Params, &GeometricController, f64, &offsetquad::cancel::Cancel) -> offsetquad::Result<Stability>;

/// A matrix as a float64 NumPy array of the same shape.
fn mat<'py>(py: Python<'py>, rows: usize, cols: usize, m: &[f64]) -> PyResult<Any<'py>> {
    to_py(py, Value::matrix(&DMatrix::from_column_slice(rows, cols, m)))
}

fn point(state: &Any, thrust: &Any, moment: &Any) -> PyResult<(offsetquad::TautState, f64, Vector3<f64>)> {
    Ok((read_taut_state(state)?, float(thrust, "thrust")?, Vector3::from(vec3(moment, "moment")?)))
}

/// The geometric controller inside `c` (C_O or C_Z), or a TypeError naming the argument.
fn geometric(c: &PyController) -> PyResult<&GeometricController> {
    c.inner.geometric().ok_or_else(|| crate::errors::type_error(GEOMETRIC))
}

#[doc = pydoc!(linearize)]
#[pyfunction]
pub fn linearize<'py>(py: Python<'py>, params: Par, state: &Any, thrust: &Any, moment: &Any) -> PyResult<(Any<'py>, Any<'py>)> {
    let (s, f, m) = point(state, thrust, moment)?;
    let (a, b) = linear::linearize(&params.get().inner, &s, f, &m)?;
    Ok((mat(py, 16, 16, a.as_slice())?, mat(py, 16, 4, b.as_slice())?))
}

#[doc = pydoc!(step_jacobian)]
#[pyfunction]
pub fn step_jacobian<'py>(
    py: Python<'py>,
    params: Par,
    state: &Any,
    thrust: &Any,
    moment: &Any,
    dt: &Any,
) -> PyResult<(Any<'py>, Any<'py>, Arr1<'py>)> {
    let (s, f, m) = point(state, thrust, moment)?;
    let (y, phi, gamma) = linear::step_jacobian(&params.get().inner, &s, f, &m, float(dt, "dt")?)?;
    Ok((mat(py, 16, 16, phi.as_slice())?, mat(py, 16, 4, gamma.as_slice())?, PyArray1::from_slice(py, &y.to_array())))
}

#[doc = pydoc!(closed_loop_jacobian)]
#[pyfunction]
pub fn closed_loop_jacobian<'py>(
    py: Python<'py>,
    params: Par,
    controller: Ctl<'py>,
    t: &Any,
    state: &Any,
    dt: &Any,
) -> PyResult<(Any<'py>, Vec<String>)> {
    let (t, s, dt) = (float(t, "t")?, read_taut_state(state)?, float(dt, "dt")?);
    let g = geometric(&controller)?;
    let mem = controller.inner.memory();
    let j = PyController::with_callbacks(&controller.traj_error, || linear::closed_loop_jacobian(&params.get().inner, g, t, &s, &mem, dt))?;
    Ok((to_py(py, Value::matrix(&j.matrix))?, linear::loop_names(g)))
}

/// Runs `work` without the GIL, stoppable by Ctrl-C (`KeyboardInterrupt`), with the
/// controller's callback slot: a Python trajectory's exception comes first. A controller
/// with a Python trajectory runs on the calling thread (never on another one).
fn interruptible<R: Send>(
    py: Python<'_>,
    controller: &PyController,
    size: f64,
    work: impl FnOnce(&offsetquad::cancel::Cancel) -> offsetquad::Result<R> + Send,
) -> PyResult<R> {
    let parallel_safe = controller.traj_error.is_none();
    let size = if parallel_safe { size } else { 0.0 };
    let (out, signal) = crate::interrupt::detach_interruptible(py, size, work);
    let res = PyController::with_callbacks(&controller.traj_error, || out);
    match signal {
        Some(e) => Err(crate::errors::Fail(e)),
        None => res,
    }
}

/// The core's stability analysis `analyse` of the plant and the controller at `dt` (s), as a dict.
fn stability<'py>(py: Python<'py>, params: &Par, controller: Ctl<'py>, dt: &Any, analyse: Analysis) -> PyResult<Dict<'py>> {
    let (dt, g, plant) = (float(dt, "dt")?, geometric(&controller)?, params.get().inner);
    let s = interruptible(py, &controller, 1e6, |cancel| analyse(&plant, g, dt, cancel))?;
    dict(py, s.value())
}

#[doc = pydoc!(closed_loop_eigenvalues)]
#[pyfunction]
pub fn closed_loop_eigenvalues<'py>(py: Python<'py>, params: Par, controller: Ctl<'py>, dt: &Any) -> PyResult<Dict<'py>> {
    stability(py, &params, controller, dt, linear::closed_loop_eigenvalues_cancellable)
}

#[doc = pydoc!(floquet)]
#[pyfunction]
pub fn floquet<'py>(py: Python<'py>, params: Par, controller: Ctl<'py>, dt: &Any) -> PyResult<Dict<'py>> {
    stability(py, &params, controller, dt, linear::floquet_cancellable)
}

/// Linearisation and stability.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    add_functions!(m, linearize, step_jacobian, closed_loop_jacobian, closed_loop_eigenvalues, floquet);
    Ok(())
}

//! Linearisation and stability (`offsetquad::linear`): converts the arguments and the results
//! only. The Python wrappers are in `python/offsetquad/linear.py`.

use crate::control::{read_taut_state, PyController};
use crate::convert::{float, vec3};
use crate::errors::PyResult;
use crate::params::PyParams;
use crate::trajectory::v3py;
use nalgebra::{Complex, DMatrix, Vector3};
use numpy::{PyArray1, PyArray2};
use offsetquad::control::{Controller, GeometricController, Memory};
use offsetquad::linear::{self, Stability};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A matrix as a float64 NumPy array of the same shape.
fn mat<'py>(py: Python<'py>, m: &DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows: Vec<Vec<f64>> = m.row_iter().map(|r| r.iter().copied().collect()).collect();
    PyArray2::from_vec2(py, &rows).map_err(|e| crate::errors::value_error(e.to_string()))
}

/// `(re, im)` arrays of complex numbers.
fn complex<'py>(py: Python<'py>, z: &[Complex<f64>]) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
    let re: Vec<f64> = z.iter().map(|c| c.re).collect();
    let im: Vec<f64> = z.iter().map(|c| c.im).collect();
    (PyArray1::from_vec(py, re), PyArray1::from_vec(py, im))
}

fn point(
    state: &Bound<'_, PyAny>,
    thrust: &Bound<'_, PyAny>,
    moment: &Bound<'_, PyAny>,
) -> PyResult<(offsetquad::TautState, f64, Vector3<f64>)> {
    Ok((read_taut_state(state)?, float(thrust, "thrust")?, Vector3::from(vec3(moment, "moment")?)))
}

/// The geometric controller inside `c` (C_O or C_Z), or a TypeError naming the argument.
fn geometric(c: &PyController) -> PyResult<&GeometricController> {
    c.inner.geometric().ok_or_else(|| crate::errors::type_error("controller must be an OffsetController or a ZeroOffsetController"))
}

fn memory_dict<'py>(py: Python<'py>, mem: &Memory) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("W2c", mem.w2c.map(|w| v3py(py, &w)))?;
    d.set_item("input", mem.input.map(|(f, m)| (f, v3py(py, &m))))?;
    Ok(d)
}

/// `(A (16, 16), B (16, 4))` of the continuous dynamics at `(state, thrust, moment)`.
#[pyfunction]
pub fn linearize<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    state: &Bound<'py, PyAny>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let (s, f, m) = point(state, thrust, moment)?;
    let (a, b) = linear::linearize(&p.get().inner, &s, f, &m)?;
    Ok((mat(py, &DMatrix::from_column_slice(16, 16, a.as_slice()))?, mat(py, &DMatrix::from_column_slice(16, 4, b.as_slice()))?))
}

/// `(Phi (16, 16), Gamma (16, 4), end state (24,))` of one RK4 + projection step.
#[pyfunction]
pub fn step_jacobian<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    state: &Bound<'py, PyAny>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)> {
    let (s, f, m) = point(state, thrust, moment)?;
    let (y, phi, gamma) = linear::step_jacobian(&p.get().inner, &s, f, &m, float(dt, "dt")?)?;
    let phi = mat(py, &DMatrix::from_column_slice(16, 16, phi.as_slice()))?;
    Ok((phi, mat(py, &DMatrix::from_column_slice(16, 4, gamma.as_slice()))?, PyArray1::from_slice(py, &y.to_array())))
}

/// `(J (n, n), names)` of one closed-loop sample from the controller's current memory.
#[pyfunction]
pub fn closed_loop_jacobian<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    controller: PyRef<'py, PyController>,
    t: &Bound<'py, PyAny>,
    state: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Vec<String>)> {
    let (t, s, dt) = (float(t, "t")?, read_taut_state(state)?, float(dt, "dt")?);
    let g = geometric(&controller)?;
    let mem = controller.inner.memory();
    let j = PyController::with_callbacks(&controller.traj_error, || linear::closed_loop_jacobian(&p.get().inner, g, t, &s, &mem, dt))?;
    Ok((mat(py, &j.matrix)?, linear::loop_names(g)))
}

fn stability_dict<'py>(py: Python<'py>, s: &Stability) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("period", s.period)?;
    d.set_item("dt", s.dt)?;
    d.set_item("steps", s.steps)?;
    d.set_item("names", s.names.clone())?;
    d.set_item("state", PyArray1::from_slice(py, &s.state.to_array()))?;
    d.set_item("memory", memory_dict(py, &s.memory)?)?;
    d.set_item("monodromy", mat(py, &s.monodromy)?)?;
    d.set_item("multipliers", complex(py, &s.multipliers))?;
    d.set_item("mode", complex(py, &s.mode))?;
    d.set_item("slowest_rate", s.slowest_rate)?;
    d.set_item("residual", s.residual)?;
    Ok(d)
}

/// The closed loop's fixed point at hover and its sample Jacobian's eigenvalues (a dict).
#[pyfunction]
pub fn closed_loop_eigenvalues<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    controller: PyRef<'py, PyController>,
    dt: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let dt = float(dt, "dt")?;
    let g = geometric(&controller)?;
    let s = PyController::with_callbacks(&controller.traj_error, || linear::closed_loop_eigenvalues(&p.get().inner, g, dt))?;
    stability_dict(py, &s)
}

/// The closed loop's periodic orbit and its Floquet multipliers (a dict).
#[pyfunction]
pub fn floquet<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    controller: PyRef<'py, PyController>,
    dt: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let dt = float(dt, "dt")?;
    let g = geometric(&controller)?;
    let s = PyController::with_callbacks(&controller.traj_error, || linear::floquet(&p.get().inner, g, dt))?;
    stability_dict(py, &s)
}

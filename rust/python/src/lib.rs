//! The Python binding layer: the only code that knows Python. It converts and checks
//! arguments once, calls the core, and maps errors ([`errors`]); it holds no physics.

mod control;
// issue 15: batched controllers and the vector environment's step
mod controller_batch;
mod convert;
// issue 18.4: controller diagnostics
mod diagnostics;
mod errors;
// Issue 17 item 3: finite references for the exact variant.
mod finite;
mod hybrid;
mod interrupt;
mod min_snap;
// Linearisation and stability (issue 19).
mod linear;
mod params;
mod sim;
mod state;
mod trajectory;
mod value;
// Vehicle effects (issue 16).
mod vehicle;
mod vehicle_disturbance;
mod vehicle_step;

use offsetquad::state::STATE_DIM;
use params::PyParams;
use pyo3::prelude::*;
use state::{angular_momentum, check_state, derivative, energy, hover_state, linear_momentum, paper_initial_state, quad_position};
use state::{quad_velocity, step, step_inplace, tension};

/// The compiled core of offsetquad.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    m.add_class::<PyParams>()?;
    hybrid::register(m)?;
    m.add("STATE_DIM", STATE_DIM)?;
    m.add("MANIFOLD_TOL", offsetquad::state::MANIFOLD_TOL)?;
    m.add("MAX_BUFFER_BYTES", offsetquad::alloc::MAX_BUFFER_BYTES)?;
    m.add("FINAL_WINDOW", offsetquad::sim::FINAL_WINDOW)?;
    m.add("FINAL_WINDOW_TOL", offsetquad::sim::FINAL_WINDOW_TOL)?;
    m.add("RECORD_FIELDS", pyo3::types::PyTuple::new(m.py(), offsetquad::stack::RECORD_FIELDS.map(|(name, _)| name))?)?;
    m.add("PARAMS_KEYS", pyo3::types::PyTuple::new(m.py(), offsetquad::params::KEYS)?)?;
    m.add_function(wrap_pyfunction!(derivative, m)?)?;
    m.add_function(wrap_pyfunction!(step, m)?)?;
    m.add_function(wrap_pyfunction!(tension, m)?)?;
    m.add_function(wrap_pyfunction!(energy, m)?)?;
    m.add_function(wrap_pyfunction!(quad_position, m)?)?;
    m.add_function(wrap_pyfunction!(quad_velocity, m)?)?;
    m.add_function(wrap_pyfunction!(linear_momentum, m)?)?;
    m.add_function(wrap_pyfunction!(angular_momentum, m)?)?;
    m.add_function(wrap_pyfunction!(hover_state, m)?)?;
    m.add_function(wrap_pyfunction!(paper_initial_state, m)?)?;
    m.add_function(wrap_pyfunction!(check_state, m)?)?;
    m.add_class::<control::PyGains>()?;
    m.add_class::<trajectory::PyTrajectory>()?;
    m.add_class::<trajectory::PyCircle>()?;
    m.add_class::<trajectory::PyHover>()?;
    m.add_class::<trajectory::PyLissajous>()?;
    m.add_class::<trajectory::PyFourier>()?;
    m.add_class::<control::PyController>()?;
    m.add_class::<control::PyOffsetController>()?;
    m.add_class::<control::PyZeroOffsetController>()?;
    m.add_class::<control::PyLoadAttitudeController>()?;
    m.add_class::<control::PyQuadAttitudeController>()?;
    // waypoint trajectories (issue 17)
    m.add_class::<min_snap::PyMinSnap>()?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate_many, m)?)?;
    m.add_function(wrap_pyfunction!(step_inplace, m)?)?;
    // Vehicle effects (issue 16): rotors.
    m.add_class::<vehicle::PyRotors>()?;
    m.add_function(wrap_pyfunction!(vehicle_step::rotors_step, m)?)?;
    m.add_class::<vehicle::PyWind>()?;
    m.add_class::<vehicle::PyDrag>()?;
    m.add_class::<vehicle::PySensing>()?;
    m.add_class::<vehicle_disturbance::PyDisturbance>()?;
    m.add_function(wrap_pyfunction!(vehicle_step::step_external, m)?)?;
    m.add_class::<vehicle_step::PyExternalBatch>()?;
    m.add_function(wrap_pyfunction!(convert::as_real, m)?)?;
    m.add_function(wrap_pyfunction!(convert::as_int, m)?)?;
    // issue 18.4: controller diagnostics
    diagnostics::register(m)?;
    // Linearisation and stability (issue 19).
    m.add_function(wrap_pyfunction!(linear::linearize, m)?)?;
    m.add_function(wrap_pyfunction!(linear::step_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(linear::closed_loop_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(linear::closed_loop_eigenvalues, m)?)?;
    m.add_function(wrap_pyfunction!(linear::floquet, m)?)?;
    m.add("TANGENT_NAMES", pyo3::types::PyTuple::new(m.py(), offsetquad::linear::TANGENT_NAMES)?)?;
    m.add("INPUT_NAMES", pyo3::types::PyTuple::new(m.py(), offsetquad::linear::INPUT_NAMES)?)?;
    // issue 15: batched controllers and the vector environment's step
    controller_batch::register(m)?;
    Ok(())
}

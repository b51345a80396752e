//! The Python binding layer: the only code that knows Python. It converts and checks
//! arguments once, calls the core, and maps errors ([`errors`]); it holds no physics. Each
//! module registers what it defines; this file is the module table.

/// Adds the `#[pyfunction]`s `f, ...` to the module `m` (in a function returning a `PyResult`).
macro_rules! add_functions {
    ($m:expr, $($f:path),+ $(,)?) => {
        $($m.add_function(pyo3::wrap_pyfunction!($f, $m)?)?;)+
    };
}

/// Adds the `#[pyclass]`es `C, ...` to the module `m` (in a function returning a `PyResult`).
macro_rules! add_classes {
    ($m:expr, $($c:ty),+ $(,)?) => {
        $($m.add_class::<$c>()?;)+
    };
}

// Issue 14: `pydoc!`, the docstrings from the stub (first: the other modules use it).
#[macro_use]
mod pydoc;
mod args_sim;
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
// Issue 14: the plumbing of Gains, Params and the controllers.
mod macros_control;
mod params;
mod sim;
mod state;
mod trajectory;
mod value;
// Vehicle effects (issue 16).
mod vehicle;
mod vehicle_disturbance;
mod vehicle_step;

use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// The compiled core of offsetquad.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    facts(m)?;
    m.add_class::<params::PyParams>()?;
    hybrid::register(m)?;
    state::register(m)?;
    control::register(m)?;
    trajectory::register(m)?;
    // waypoint trajectories (issue 17)
    m.add_class::<min_snap::PyMinSnap>()?;
    add_functions!(m, sim::simulate, sim::simulate_many);
    vehicles(m)?;
    add_functions!(m, convert::as_real, convert::as_int);
    // issue 18.4: controller diagnostics
    diagnostics::register(m)?;
    // Linearisation and stability (issue 19).
    linear::register(m)?;
    // issue 15: batched controllers and the vector environment's step
    controller_batch::register(m)
}

/// The facts defined once in the core.
fn facts(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    m.add("STATE_DIM", offsetquad::state::STATE_DIM)?;
    m.add("MANIFOLD_TOL", offsetquad::state::MANIFOLD_TOL)?;
    m.add("MAX_BUFFER_BYTES", offsetquad::alloc::MAX_BUFFER_BYTES)?;
    m.add("MAX_SENSING_DELAY_STEPS", offsetquad::vehicle::sensing::MAX_DELAY_STEPS)?;
    m.add("FINAL_WINDOW", offsetquad::sim::FINAL_WINDOW)?;
    m.add("FINAL_WINDOW_TOL", offsetquad::sim::FINAL_WINDOW_TOL)?;
    m.add("RECORD_FIELDS", PyTuple::new(m.py(), offsetquad::stack::RECORD_FIELDS.map(|(name, _)| name))?)?;
    m.add("PARAMS_KEYS", PyTuple::new(m.py(), offsetquad::params::KEYS)?)?;
    m.add("MAX_ORBIT_SAMPLES", offsetquad::linear::MAX_ORBIT_SAMPLES)
}

/// Vehicle effects (issue 16).
fn vehicles(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    add_classes!(m, vehicle::PyRotors, vehicle::PyWind, vehicle::PyDrag, vehicle::PySensing);
    add_classes!(m, vehicle_disturbance::PyDisturbance, vehicle_step::PyExternalBatch);
    add_functions!(m, vehicle_step::rotors_step, vehicle_step::step_external);
    Ok(())
}

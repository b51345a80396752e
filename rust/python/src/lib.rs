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
    // Linearisation and stability (issue 19).
    linear::register(m)?;
    // issue 15: batched controllers and the vector environment's step
    controller_batch::register(m)
}

/// The facts defined once in the core (`offsetquad::present::facts`).
fn facts(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    for (name, value) in offsetquad::present::facts() {
        m.add(name, args_sim::to_py(m.py(), value)?)?;
    }
    Ok(())
}

/// Vehicle effects (issue 16).
fn vehicles(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    add_classes!(m, vehicle::PyRotors, vehicle::PyWind, vehicle::PyDrag, vehicle::PySensing);
    add_classes!(m, vehicle_disturbance::PyDisturbance, vehicle_step::PyExternalBatch);
    add_functions!(m, vehicle_step::rotors_step, vehicle_step::step_external);
    Ok(())
}

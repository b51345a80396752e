//! Python bindings of the slack cable and the hybrid switching (`equations.md` §3):
//! conversion and checks only; the physics is in `offsetquad::dynamics::{slack, impact, hybrid}`.
//!
//! Slack states use the layout `x_L(3) v_L(3) x_Q(3) v_Q(3) R(9, row-major) Omega(3)`;
//! every function takes one `(24,)` state or a batch `(N, 24)`.

use crate::convert::{array, float, opt_float, opt_int, shape_str};
use crate::errors::PyResult;
use crate::params::PyParams;
use crate::{map_states, output_array, scalar_or_array, StateCall};
use nalgebra::Vector3;
use numpy::PyArray1;
use offsetquad::batch::read_state;
use offsetquad::dynamics::hybrid::{advance, HybridOptions, HybridState, Mode};
use offsetquad::error::Error;
use offsetquad::slack_batch::{self, read_slack};
use offsetquad::state::STATE_DIM;
use pyo3::prelude::*;
use pyo3::types::PyList;

/// Time derivative of slack state(s) (paper eq. 12-14): load in free fall, quadrotor
/// driven by thrust (N, along b3) and gravity, free attitude with moment (N m, body).
#[pyfunction]
fn slack_derivative<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    xs: &Bound<'py, PyAny>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let c = StateCall::read(p, xs, "xs", Some((thrust, moment)))?;
    map_states(py, &c.st, |x, out, _, _| slack_batch::slack_derivative_rows(&c.p, x, c.u.inputs(), out, c.st.batch))
}

/// One RK4 step of `dt` seconds of the slack dynamics with the input held, then R
/// re-orthonormalised.
#[pyfunction]
fn step_slack<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    xs: &Bound<'py, PyAny>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let dt = offsetquad::error::check_positive("dt", float(dt, "dt")?)?;
    let c = StateCall::read(p, xs, "xs", Some((thrust, moment)))?;
    map_states(py, &c.st, |x, out, _, _| slack_batch::step_slack_rows(&c.p, x, c.u.inputs(), dt, out, c.st.batch))
}

/// Taut layout -> slack layout: x_Q = x_L - L q - R r, v_Q = v_L - L q_dot - R hat(Omega) r.
#[pyfunction]
fn to_slack<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, s: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let c = StateCall::read(p, s, "s", None)?;
    map_states(py, &c.st, |x, out, _, _| slack_batch::to_slack_rows(&c.p, x, out, c.st.batch))
}

/// Slack layout -> taut layout: q = (x_L - x_S)/|x_L - x_S|, omega = q x (v_L - v_S)/L.
/// The radial relative velocity and the gap L - |x_L - x_S| are dropped.
#[pyfunction]
fn to_taut<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, xs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let c = StateCall::read(p, xs, "xs", None)?;
    map_states(py, &c.st, |x, out, _, _| slack_batch::to_taut_rows(&c.p, x, out, c.st.batch))
}

/// The slack -> taut impact map: returns (xs_after, impulse) with the impulse P (N s)
/// along the cable; `(N, 24)` states give `(N, 24)` and `(N,)`.
#[pyfunction]
#[pyo3(signature = (p, xs, restitution=None))]
fn impact<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    xs: &Bound<'py, PyAny>,
    restitution: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let e = restitution.map_or(Ok(0.0), |r| float(r, "restitution"))?;
    let c = StateCall::read(p, xs, "xs", None)?;
    let mut out = offsetquad::alloc::try_filled(&c.st.output(STATE_DIM), c.st.n * STATE_DIM, 0.0)?;
    let mut impulses = offsetquad::alloc::try_filled(&c.st.output(1), c.st.n, 0.0)?;
    slack_batch::impact_rows(&c.p, &c.st.arr.data(), e, &mut out, &mut impulses, c.st.batch)?;
    Ok((output_array(py, &c.st, out, STATE_DIM)?, scalar_or_array(py, &c.st, impulses)?))
}

/// Total mechanical energy (J) of slack state(s), the same expression as `energy`.
#[pyfunction]
fn slack_energy<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, xs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let c = StateCall::read(p, xs, "xs", None)?;
    let out = slack_batch::slack_energy_rows(&c.p, &c.st.arr.data(), c.st.batch, &c.st.output(1))?;
    scalar_or_array(py, &c.st, out)
}

/// `(x_new, mode_new, events)` of [`hybrid_step`].
type StepOut<'py> = (Bound<'py, PyArray1<f64>>, &'static str, Bound<'py, PyList>);

fn mode_arg(mode: &str) -> PyResult<Mode> {
    match mode {
        "taut" => Ok(Mode::Taut),
        "slack" => Ok(Mode::Slack),
        other => Err(crate::errors::value_error(format!("mode must be 'taut' or 'slack', got '{other}'"))),
    }
}

/// One hybrid step of `dt` seconds from time `t` with the input held (equations.md §3):
/// located taut <-> slack switches, the impact map, the Zeno rule. `x` is a `(24,)` state
/// in the layout of `mode` ("taut" or "slack"). Returns `(x_new, mode_new, events)`,
/// `events` a list of `(time, kind, impulse)` with kind "slack" or "taut".
#[pyfunction]
#[pyo3(
    signature = (p, x, mode, thrust, moment, dt, t=None, restitution=None, event_tol=None, tension_tol=None, contact_speed=None, max_events_per_step=None),
    text_signature = "(p, x, mode, thrust, moment, dt, t=0.0, restitution=0.0, event_tol=1e-9, tension_tol=1e-9, contact_speed=0.001, max_events_per_step=64)"
)]
#[allow(clippy::too_many_arguments)]
fn hybrid_step<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    x: &Bound<'py, PyAny>,
    mode: &str,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
    t: Option<&Bound<'py, PyAny>>,
    restitution: Option<&Bound<'py, PyAny>>,
    event_tol: Option<&Bound<'py, PyAny>>,
    tension_tol: Option<&Bound<'py, PyAny>>,
    contact_speed: Option<&Bound<'py, PyAny>>,
    max_events_per_step: Option<&Bound<'py, PyAny>>,
) -> PyResult<StepOut<'py>> {
    let mode = mode_arg(mode)?;
    let thrust = float(thrust, "thrust")?;
    // A step of zero length would only apply the guards: refused here (the simulator uses it internally).
    let dt = offsetquad::error::check_positive("dt", float(dt, "dt")?)?;
    let t = opt_float(t, "t", 0.0)?;
    let opts = HybridOptions {
        restitution: opt_float(restitution, "restitution", 0.0)?,
        event_tol: opt_float(event_tol, "event_tol", 1e-9)?,
        tension_tol: opt_float(tension_tol, "tension_tol", 1e-9)?,
        contact_speed: opt_float(contact_speed, "contact_speed", 1e-3)?,
        max_events_per_step: opt_int(max_events_per_step, "max_events_per_step", 1, i64::MAX, 64)? as usize,
    };
    let state = hybrid_state(x, mode)?;
    let m = Vector3::from(crate::convert::vec3(moment, "moment")?);
    let mut events = Vec::new();
    let y = advance(&p.get().inner, &state, &offsetquad::Input::new(thrust, m), t, dt, &opts, &mut |e| {
        events.push((e.time, e.kind.name(), e.impulse))
    })?;
    if !y.to_array().iter().all(|v| v.is_finite()) {
        return Err(Error::invalid("x", "a non-finite result", "inputs small enough not to overflow").into());
    }
    Ok((PyArray1::from_slice(py, &y.to_array()), y.mode().name(), PyList::new(py, events)?))
}

/// The `(24,)` state `x` in the layout of `mode`, checked.
fn hybrid_state(x: &Bound<'_, PyAny>, mode: Mode) -> PyResult<HybridState> {
    let a = array(x, "x")?;
    if a.shape != [STATE_DIM] {
        return Err(crate::errors::value_error(format!("x must have shape (24,), got shape {}", shape_str(&a.shape))));
    }
    let data = a.data();
    Ok(match mode {
        Mode::Taut => HybridState::Taut(read_state(&data, 0, false)?),
        Mode::Slack => HybridState::Slack(read_slack(&data, 0, false)?),
    })
}

/// Adds the slack-cable and hybrid functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(slack_derivative, m)?)?;
    m.add_function(wrap_pyfunction!(step_slack, m)?)?;
    m.add_function(wrap_pyfunction!(to_slack, m)?)?;
    m.add_function(wrap_pyfunction!(to_taut, m)?)?;
    m.add_function(wrap_pyfunction!(impact, m)?)?;
    m.add_function(wrap_pyfunction!(slack_energy, m)?)?;
    m.add_function(wrap_pyfunction!(hybrid_step, m)?)?;
    Ok(())
}

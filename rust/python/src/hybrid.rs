//! Python bindings of the slack cable and the hybrid switching (`equations.md` §3):
//! conversion and checks only; the physics is in `offsetquad::dynamics::{slack, impact, hybrid}`.
//!
//! Slack states use the layout `x_L(3) v_L(3) x_Q(3) v_Q(3) R(9, row-major) Omega(3)`;
//! every function takes one `(24,)` state or a batch `(N, 24)`.

use crate::convert::{choice_arg, fixed, float, opt_float, opt_int, vec3, Any, Arr1, Opt};
use crate::errors::PyResult;
use crate::params::Par;
use crate::state::StateCall;
use nalgebra::Vector3;
use numpy::PyArray1;
use offsetquad::dynamics::hybrid::{HybridOptions, Mode};
use offsetquad::run_spec::{hybrid_step as hybrid_step_checked, read_hybrid};
use offsetquad::slack_batch as rows;
use offsetquad::state::STATE_DIM;
use pyo3::prelude::*;
use pyo3::types::PyList;

#[doc = pydoc!(slack_derivative)]
#[pyfunction]
fn slack_derivative<'py>(py: Python<'py>, params: Par, xs: &Any<'py>, thrust: &Any, moment: &Any) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, xs, "xs", Some((thrust, moment)))?;
    c.map(py, |x, out, _, _| rows::slack_derivative_rows(&c.p, x, c.u.inputs(), out, c.st.batch))
}

#[doc = pydoc!(step_slack)]
#[pyfunction]
fn step_slack<'py>(py: Python<'py>, params: Par, xs: &Any<'py>, thrust: &Any, moment: &Any, dt: &Any) -> PyResult<Any<'py>> {
    let dt = float(dt, "dt")?;
    let c = StateCall::read(&params, xs, "xs", Some((thrust, moment)))?;
    c.map(py, |x, out, _, _| rows::step_slack_rows(&c.p, x, c.u.inputs(), dt, out, c.st.batch))
}

#[doc = pydoc!(to_slack)]
#[pyfunction]
fn to_slack<'py>(py: Python<'py>, params: Par, state: &Any<'py>) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, state, "state", None)?;
    c.map(py, |x, out, _, _| rows::to_slack_rows(&c.p, x, out, c.st.batch))
}

#[doc = pydoc!(to_taut)]
#[pyfunction]
fn to_taut<'py>(py: Python<'py>, params: Par, xs: &Any<'py>) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, xs, "xs", None)?;
    c.map(py, |x, out, _, _| rows::to_taut_rows(&c.p, x, out, c.st.batch))
}

#[doc = pydoc!(impact)]
#[pyfunction]
#[pyo3(signature = (params, xs, restitution=None), text_signature = "(params, xs, restitution=0.0)")]
fn impact<'py>(py: Python<'py>, params: Par, xs: &Any<'py>, restitution: Opt) -> PyResult<(Any<'py>, Any<'py>)> {
    let e = opt_float(restitution, "restitution", HybridOptions::default().restitution)?;
    let c = StateCall::read(&params, xs, "xs", None)?;
    let mut out = offsetquad::alloc::try_filled(&c.st.output(STATE_DIM), c.st.n * STATE_DIM, 0.0)?;
    let mut impulses = offsetquad::alloc::try_filled(&c.st.output(1), c.st.n, 0.0)?;
    rows::impact_rows(&c.p, &c.st.arr.data(), e, &mut out, &mut impulses, c.st.batch)?;
    Ok((c.st.rows(py, out, STATE_DIM)?, c.st.scalars(py, impulses)?))
}

#[doc = pydoc!(slack_energy)]
#[pyfunction]
fn slack_energy<'py>(py: Python<'py>, params: Par, xs: &Any<'py>) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, xs, "xs", None)?;
    let out = rows::slack_energy_rows(&c.p, &c.st.arr.data(), c.st.batch, &c.st.output(1))?;
    c.st.scalars(py, out)
}

/// `(state_new, mode_new, events)` of [`hybrid_step`].
type StepOut<'py> = (Arr1<'py>, &'static str, Bound<'py, PyList>);

#[doc = pydoc!(hybrid_step)]
#[pyfunction]
#[pyo3(
    signature = (params, state, mode, thrust, moment, dt, t=None, restitution=None, event_tol=None, tension_tol=None, contact_speed=None, max_events_per_step=None),
    text_signature = "(params, state, mode, thrust, moment, dt, t=0.0, restitution=0.0, event_tol=1e-9, tension_tol=1e-9, contact_speed=0.001, max_events_per_step=64)"
)]
#[allow(clippy::too_many_arguments)]
fn hybrid_step<'py>(
    py: Python<'py>,
    params: Par,
    state: &Any<'py>,
    mode: &Any,
    thrust: &Any,
    moment: &Any,
    dt: &Any,
    t: Opt,
    restitution: Opt,
    event_tol: Opt,
    tension_tol: Opt,
    contact_speed: Opt,
    max_events_per_step: Opt,
) -> PyResult<StepOut<'py>> {
    let mode = choice_arg(mode, "mode", &Mode::NAMES)?;
    let (thrust, dt, t) = (float(thrust, "thrust")?, float(dt, "dt")?, opt_float(t, "t", 0.0)?);
    let d = HybridOptions::default();
    let opts = HybridOptions {
        restitution: opt_float(restitution, "restitution", d.restitution)?,
        event_tol: opt_float(event_tol, "event_tol", d.event_tol)?,
        tension_tol: opt_float(tension_tol, "tension_tol", d.tension_tol)?,
        contact_speed: opt_float(contact_speed, "contact_speed", d.contact_speed)?,
        max_events_per_step: opt_int(max_events_per_step, "max_events_per_step", 1, i64::MAX, d.max_events_per_step as i64)? as usize,
    };
    let x = read_hybrid(mode, &fixed(state, "state", &[STATE_DIM])?)?;
    let (u, mut events) = (offsetquad::Input::new(thrust, Vector3::from(vec3(moment, "moment")?)), Vec::new());
    let y = hybrid_step_checked(&params.get().inner, &x, &u, (t, dt), &opts, &mut events)?;
    let events = events.iter().map(|e| (e.time, e.kind.name(), e.impulse));
    Ok((PyArray1::from_slice(py, &y.to_array()), y.mode().name(), PyList::new(py, events)?))
}

/// Adds the slack-cable and hybrid functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    add_functions!(m, slack_derivative, step_slack, to_slack, to_taut, impact, slack_energy, hybrid_step);
    Ok(())
}

//! Python bindings of the slack cable and the hybrid switching (`equations.md` §3):
//! conversion and checks only; the physics is in `offsetquad::dynamics::{slack, impact, hybrid}`.
//!
//! Slack states use the layout `x_L(3) v_L(3) x_Q(3) v_Q(3) R(9, row-major) Omega(3)`;
//! every function takes one `(24,)` state or a batch `(N, 24)`.

use super::convert::{array, float, opt_float, opt_int, shape_str};
use super::params::PyParams;
use super::{map_states, states_arg, InputArgs, States};
use crate::errors::PyResult;
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::batch::read_state;
use offsetquad::dynamics::hybrid::{advance, HybridOptions, HybridState, Mode};
use offsetquad::dynamics::impact::impact as impact_map;
use offsetquad::dynamics::slack::{
    cable_direction, check_slack, slack_derivative as slack_rhs, slack_energy as energy_of, step_slack as step_of,
    to_slack as to_slack_map, to_taut as to_taut_map,
};
use offsetquad::error::{check_finite, Error, Result};
use offsetquad::params::Params;
use offsetquad::state::{SlackState, MANIFOLD_TOL, STATE_DIM};
use pyo3::prelude::*;
use pyo3::types::PyList;

/// Reads and checks slack system `i` of a flat `(N, 24)` buffer: finite, `R` a rotation
/// to [`MANIFOLD_TOL`]; in a batch, errors name `states[i]`.
fn read_slack(states: &[f64], i: usize, batch: bool) -> Result<SlackState> {
    let s = SlackState::from_array(&states[i * STATE_DIM..(i + 1) * STATE_DIM]);
    check_slack(&s, MANIFOLD_TOL).map_err(|e| match e {
        Error::Invalid { field, value, expected } if batch => Error::Invalid { field: format!("states[{i}]: {field}"), value, expected },
        other => other,
    })?;
    Ok(s)
}

/// The held input of system `i`: a shared scalar/(3,) or row `i` of `(N,)`/`(N, 3)`.
fn input(u: &InputArgs, i: usize) -> Result<(f64, Vector3<f64>)> {
    let f = if u.thrust.len() == 1 { u.thrust[0] } else { u.thrust[i] };
    let j = if u.moment.len() == 3 { 0 } else { 3 * i };
    let m = Vector3::new(u.moment[j], u.moment[j + 1], u.moment[j + 2]);
    check_finite("thrust", &[f])?;
    check_finite("moment", m.as_slice())?;
    Ok((f, m))
}

/// Runs `body(i, row)` for every system of a `(24,)`/`(N, 24)` state argument.
fn per_state<'py>(
    py: Python<'py>,
    st: &States<'py>,
    body: impl Fn(&[f64], usize, bool, &mut [f64]) -> Result<()> + Send + Sync,
) -> PyResult<Bound<'py, PyAny>> {
    let batch = st.batch;
    map_states(py, st, |x, out, _parallel, _cancel| {
        for (i, row) in out.chunks_mut(STATE_DIM).enumerate() {
            body(x, i, batch, row)?;
            super::finite_output(row, i, batch)?;
        }
        Ok(())
    })
}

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
    let st = states_arg(xs, "xs")?;
    let u = InputArgs::read(thrust, moment, &st)?;
    let p = p.get().inner;
    per_state(py, &st, |x, i, batch, row| {
        let (f, m) = input(&u, i)?;
        slack_rhs(&p, &read_slack(x, i, batch)?, f, &m).write_to(row);
        Ok(())
    })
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
    let st = states_arg(xs, "xs")?;
    let u = InputArgs::read(thrust, moment, &st)?;
    let p = p.get().inner;
    per_state(py, &st, |x, i, batch, row| {
        let (f, m) = input(&u, i)?;
        step_of(&p, &read_slack(x, i, batch)?, f, &m, dt).write_to(row);
        Ok(())
    })
}

/// Taut layout -> slack layout: x_Q = x_L - L q - R r, v_Q = v_L - L q_dot - R hat(Omega) r.
#[pyfunction]
fn to_slack<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, s: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let st = states_arg(s, "s")?;
    let p = p.get().inner;
    per_state(py, &st, |x, i, batch, row| {
        to_slack_map(&p, &read_state(x, i, batch)?).write_to(row);
        Ok(())
    })
}

fn checked_direction(p: &Params, s: &SlackState, i: usize, batch: bool) -> Result<()> {
    if cable_direction(p, s).is_none() {
        let field = if batch { format!("states[{i}]: x_L - x_S") } else { "x_L - x_S".to_string() };
        let d = s.x_l - s.x_q - s.rot * p.offset;
        return Err(Error::invalid(
            field,
            format!("{d:?}"),
            "nonzero (the load is on the suspension point; the cable direction is undefined)",
        ));
    }
    Ok(())
}

/// Slack layout -> taut layout: q = (x_L - x_S)/|x_L - x_S|, omega = q x (v_L - v_S)/L.
/// The radial relative velocity and the gap L - |x_L - x_S| are dropped.
#[pyfunction]
fn to_taut<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, xs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let st = states_arg(xs, "xs")?;
    let p = p.get().inner;
    per_state(py, &st, |x, i, batch, row| {
        let s = read_slack(x, i, batch)?;
        checked_direction(&p, &s, i, batch)?;
        to_taut_map(&p, &s).write_to(row);
        Ok(())
    })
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
    let st = states_arg(xs, "xs")?;
    let p = p.get().inner;
    let data = st.arr.data();
    let mut out = offsetquad::alloc::try_filled(&st.output(STATE_DIM), st.n * STATE_DIM, 0.0)?;
    let mut impulses = offsetquad::alloc::try_filled(&st.output(1), st.n, 0.0)?;
    for i in 0..st.n {
        let s = read_slack(&data, i, st.batch)?;
        checked_direction(&p, &s, i, st.batch)?;
        let (after, imp) = impact_map(&p, &s, e)?;
        super::finite_output(&after.to_array(), i, st.batch)?;
        super::finite_output(&[imp], i, st.batch)?;
        after.write_to(&mut out[i * STATE_DIM..]);
        impulses[i] = imp;
    }
    if st.batch {
        Ok((PyArray1::from_vec(py, out).reshape([st.n, STATE_DIM])?.into_any(), PyArray1::from_vec(py, impulses).into_any()))
    } else {
        Ok((PyArray1::from_vec(py, out).into_any(), impulses[0].into_pyobject(py)?.into_any()))
    }
}

/// Total mechanical energy (J) of slack state(s), the same expression as `energy`.
#[pyfunction]
fn slack_energy<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, xs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let st = states_arg(xs, "xs")?;
    let p = p.get().inner;
    let data = st.arr.data();
    let mut out = offsetquad::alloc::try_with_capacity(&st.output(1), st.n)?;
    for i in 0..st.n {
        let e = energy_of(&p, &read_slack(&data, i, st.batch)?);
        super::finite_output(&[e], i, st.batch)?;
        out.push(e);
    }
    if st.batch {
        Ok(PyArray1::from_vec(py, out).into_any())
    } else {
        Ok(out[0].into_pyobject(py)?.into_any())
    }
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
    let restitution = opt_float(restitution, "restitution", 0.0)?;
    let event_tol = opt_float(event_tol, "event_tol", 1e-9)?;
    let tension_tol = opt_float(tension_tol, "tension_tol", 1e-9)?;
    let contact_speed = opt_float(contact_speed, "contact_speed", 1e-3)?;
    let max_events_per_step = opt_int(max_events_per_step, "max_events_per_step", 1, i64::MAX, 64)? as usize;
    let a = array(x, "x")?;
    if a.shape != [STATE_DIM] {
        return Err(crate::errors::value_error(format!("x must have shape (24,), got shape {}", shape_str(&a.shape))));
    }
    let p = p.get().inner;
    let data = a.data();
    let state = match mode {
        Mode::Taut => HybridState::Taut(read_state(&data, 0, false)?),
        Mode::Slack => HybridState::Slack(read_slack(&data, 0, false)?),
    };
    let m = Vector3::from(super::convert::vec3(moment, "moment")?);
    let opts = HybridOptions { restitution, event_tol, tension_tol, contact_speed, max_events_per_step };
    let mut events = Vec::new();
    let y = advance(&p, &state, thrust, &m, t, dt, &opts, &mut |e| events.push((e.time, e.kind.name(), e.impulse)))?;
    if !y.to_array().iter().all(|v| v.is_finite()) {
        return Err(Error::invalid("x", "a non-finite result", "inputs small enough not to overflow").into());
    }
    Ok((PyArray1::from_slice(py, &y.to_array()), y.mode().name(), PyList::new(py, events)?))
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

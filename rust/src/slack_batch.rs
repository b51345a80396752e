//! The slack-cable functions (paper eq. 12-14, the impact map; `equations.md` §3) on flat
//! `(N, 24)` buffers in the slack layout `x_L v_L x_Q v_Q R(row-major) Ω`, system by system:
//! every system read and checked, every result checked finite. The Python functions call
//! their slack argument `xs`, and so do their errors (`xs[3]`; with `batch`, `xs[i]: xs[3]`);
//! [`read_slack`] is for callers whose argument is `state` (`hybrid_step`).

use crate::batch::{check_finite_output, collect_rows, prefix_as, Inputs};
use crate::dynamics::impact::impact;
use crate::dynamics::slack::{cable_direction, cable_vector, check_slack, slack_derivative, slack_energy, step_slack, to_slack, to_taut};
use crate::error::fmt_vec;
use crate::error::{check_finite, Error, Result};
use crate::params::Params;
use crate::state::{SlackState, MANIFOLD_TOL, STATE_DIM};
use nalgebra::Vector3;

/// Reads and checks slack system `i` of a flat `(N, 24)` buffer: finite, `R` a rotation
/// to [`MANIFOLD_TOL`].
pub fn read_slack(states: &[f64], i: usize, batch: bool) -> Result<SlackState> {
    read_slack_as(states, i, batch, "state", "states")
}

/// [`read_slack`] for the functions whose argument is `xs`: errors name `xs[3]`, and with
/// `batch` `xs[i]: xs[3]`.
fn read_xs(states: &[f64], i: usize, batch: bool) -> Result<SlackState> {
    read_slack_as(states, i, batch, "xs", "xs")
}

/// Reads slack system `i`, its errors naming the entries `name[k]` and, with `batch`, the
/// system `rows[i]`.
fn read_slack_as(states: &[f64], i: usize, batch: bool, name: &str, rows: &str) -> Result<SlackState> {
    let s = SlackState::from_array(&states[i * STATE_DIM..(i + 1) * STATE_DIM]);
    check_slack(&s, MANIFOLD_TOL, name).map_err(|e| prefix_as(e, rows, i, batch))?;
    Ok(s)
}

/// Reads slack system `i` and refuses a load on the suspension point (the cable direction
/// `x_L − x_S` is then undefined).
pub fn read_slack_directed(p: &Params, states: &[f64], i: usize, batch: bool) -> Result<SlackState> {
    let s = read_xs(states, i, batch)?;
    if cable_direction(p, &s).is_none() {
        let field = if batch { format!("xs[{i}]: x_L - x_S") } else { "x_L - x_S".to_string() };
        let d = cable_vector(p, &s);
        return Err(Error::invalid(
            field,
            fmt_vec(d.as_slice()),
            "nonzero (the load is on the suspension point; the cable direction is undefined)",
        ));
    }
    Ok(s)
}

/// The held input of system `i`, checked finite (thrust N, moment N m body).
fn input(u: &Inputs<'_>, i: usize) -> Result<(f64, Vector3<f64>)> {
    let (f, m) = u.get(i);
    check_finite("thrust", &[f])?;
    check_finite("moment", m.as_slice())?;
    Ok((f, m))
}

/// Writes `f(i)` into row `i` of `out` for every system, each row checked finite.
fn map_rows(out: &mut [f64], batch: bool, f: impl Fn(usize) -> Result<SlackOrTaut>) -> Result<()> {
    for (i, row) in out.chunks_mut(STATE_DIM).enumerate() {
        match f(i)? {
            SlackOrTaut::Slack(s) => s.write_to(row),
            SlackOrTaut::Taut(s) => s.write_to(row),
        }
        check_finite_output(row, i, batch)?;
    }
    Ok(())
}

/// A result row in either layout.
enum SlackOrTaut {
    Slack(SlackState),
    Taut(crate::state::TautState),
}

/// The slack time derivatives (eq. 12-14) of every system into `out`.
pub fn slack_derivative_rows(p: &Params, states: &[f64], u: Inputs<'_>, out: &mut [f64], batch: bool) -> Result<()> {
    map_rows(out, batch, |i| {
        let (f, m) = input(&u, i)?;
        Ok(SlackOrTaut::Slack(slack_derivative(p, &read_xs(states, i, batch)?, f, &m)))
    })
}

/// One RK4 slack step of `dt` s (input held, R re-orthonormalised) of every system into `out`.
pub fn step_slack_rows(p: &Params, states: &[f64], u: Inputs<'_>, dt: f64, out: &mut [f64], batch: bool) -> Result<()> {
    crate::error::check_positive("dt", dt)?;
    map_rows(out, batch, |i| {
        let (f, m) = input(&u, i)?;
        Ok(SlackOrTaut::Slack(step_slack(p, &read_xs(states, i, batch)?, f, &m, dt)))
    })
}

/// Taut states (checked on the manifold) to the slack layout, into `out`.
pub fn to_slack_rows(p: &Params, states: &[f64], out: &mut [f64], batch: bool) -> Result<()> {
    map_rows(out, batch, |i| Ok(SlackOrTaut::Slack(to_slack(p, &crate::batch::read_state(states, i, batch)?))))
}

/// Slack states to the taut layout (radial velocity and gap dropped), into `out`.
pub fn to_taut_rows(p: &Params, states: &[f64], out: &mut [f64], batch: bool) -> Result<()> {
    map_rows(out, batch, |i| Ok(SlackOrTaut::Taut(to_taut(p, &read_slack_directed(p, states, i, batch)?))))
}

/// The impact map (restitution `e`) of every system: states after into `out`, impulses
/// (N s, along the cable) into `impulses`.
pub fn impact_rows(p: &Params, states: &[f64], e: f64, out: &mut [f64], impulses: &mut [f64], batch: bool) -> Result<()> {
    for (i, imp) in impulses.iter_mut().enumerate() {
        let (after, j) = impact(p, &read_slack_directed(p, states, i, batch)?, e)?;
        check_finite_output(&after.to_array(), i, batch)?;
        check_finite_output(&[j], i, batch)?;
        after.write_to(&mut out[i * STATE_DIM..]);
        *imp = j;
    }
    Ok(())
}

/// The mechanical energy (J) of every slack system; `out_name` names the output in
/// allocation errors.
pub fn slack_energy_rows(p: &Params, states: &[f64], batch: bool, out_name: &str) -> Result<Vec<f64>> {
    collect_rows(states, batch, out_name, read_xs, |s| [slack_energy(p, s)])
}

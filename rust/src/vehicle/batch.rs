//! The vehicle stage for systems stepped from outside the closed loop (`offsetquad.Batch`,
//! the Gymnasium env, `offsetquad.step_external`): one taut RK4 step per system with drag in
//! a held wind and held external forces, exactly the step [`crate::sim::simulate_cancellable`]
//! takes (so a loop of these with the same held inputs reproduces `simulate`'s plant bit for
//! bit). A separate per-system path: the SIMD lanes of [`crate::batch`] are not used.

use super::aero::{step_taut_external, Drag, External};
use super::{Disturbance, Wind, WindState};
use crate::batch::read_state;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::state::STATE_DIM;
use nalgebra::Vector3;

/// Per-system held inputs of [`step_external_many`], row-major.
#[derive(Debug, Clone, Copy)]
pub struct Held<'a> {
    /// Thrusts (N,) or one for all, N.
    pub thrust: &'a [f64],
    /// Moments (N, 3) or one (3,) for all, N m, body.
    pub moment: &'a [f64],
    /// Air velocities (N, 3) or one (3,) for all, m/s, world (empty: still air).
    pub wind: &'a [f64],
    /// External forces (N, 9) or one (9,) for all: force on the quadrotor (N, world), moment
    /// (N m, body), force on the load (N, world) (empty: none).
    pub external: &'a [f64],
}

fn rows(name: &str, a: &[f64], width: usize, n: usize) -> Result<()> {
    match a.len() {
        0 => Ok(()),
        l if l == width || l == width * n => Ok(()),
        l => Err(Error::invalid(name, format!("{l} values"), format!("({width},) or ({n}, {width}), or None"))),
    }
}

fn row3(a: &[f64], i: usize, width: usize) -> impl Fn(usize) -> Vector3<f64> + '_ {
    let base = if a.len() == width { 0 } else { i * width };
    move |k| if a.is_empty() { Vector3::zeros() } else { Vector3::from_column_slice(&a[base + 3 * k..base + 3 * k + 3]) }
}

/// Steps the taut states (N, 24) in place by `h` (s) with `drag` (None: none) in the held
/// wind and external forces of `u`; `plants` has one entry or N. Checks shapes, `h > 0`,
/// finite inputs and each state's manifold before changing anything; a system whose step
/// is non-finite is an error naming it (the states are then those before the call up to it).
/// `batch`: the caller's argument was `(N, 24)` (errors name the system, `states[i]: ...`,
/// also for N = 1), not one `(24,)` state.
pub fn step_external_many(plants: &[Params], states: &mut [f64], u: Held<'_>, drag: Option<&Drag>, h: f64, batch: bool) -> Result<()> {
    crate::error::check_positive("dt", h)?;
    let n = states.len() / STATE_DIM;
    if states.len() != n * STATE_DIM || n == 0 {
        return Err(Error::invalid("states", format!("{} values", states.len()), "(N, 24) with N >= 1"));
    }
    if plants.len() != 1 && plants.len() != n {
        return Err(Error::invalid("params", format!("{} entries", plants.len()), format!("one or {n}")));
    }
    // Shared or per system, as in the batched `oq.step` (batch::Inputs).
    if u.thrust.len() != n && u.thrust.len() != 1 {
        return Err(Error::invalid("thrust", format!("{} values", u.thrust.len()), format!("a scalar or shape ({n},)")));
    }
    if u.moment.len() != 3 * n && u.moment.len() != 3 {
        return Err(Error::invalid("moment", format!("{} values", u.moment.len()), format!("shape (3,) or ({n}, 3)")));
    }
    rows("wind", u.wind, 3, n)?;
    rows("external", u.external, 9, n)?;
    for (name, a) in [("thrust", u.thrust), ("moment", u.moment), ("wind", u.wind), ("external", u.external)] {
        crate::error::check_finite(name, a)?;
    }
    for i in 0..n {
        read_state(states, i, batch)?;
    }
    for i in 0..n {
        let s = read_state(states, i, batch)?;
        let p = &plants[if plants.len() == 1 { 0 } else { i }];
        let (w, e) = (row3(u.wind, i, 3), row3(u.external, i, 9));
        let held = External { force_quad: e(0), moment: e(1), force_load: e(2) };
        let (f, m) = crate::batch::Inputs { thrust: u.thrust, moment: u.moment }.get(i);
        let (y, _) = step_taut_external(p, &s, f, &m, drag, &w(0), &held, h);
        let out = y.to_array();
        if !out.iter().all(|v| v.is_finite()) {
            // The step overflowed: any of its inputs can be the cause, not the state alone
            // (the same words as `oq.step`'s `crate::batch` check).
            return Err(Error::invalid(
                if batch { format!("step of system {i}") } else { "step".to_string() },
                "a non-finite result",
                "finite (the step overflowed or left SO(3): the inputs (thrust, moment, wind, external, drag), the state or dt are too large)",
            ));
        }
        states[i * STATE_DIM..(i + 1) * STATE_DIM].copy_from_slice(&out);
    }
    Ok(())
}

/// The wind, drag and disturbance of `N` systems stepped together (`offsetquad.Batch`): each
/// system's own wind stream (Dryden seed `seed + i`, as in `simulate_many`), the time of the
/// steps taken, and buffers allocated once, so that a step does not allocate.
#[derive(Debug, Clone)]
pub struct ExternalBatch {
    winds: Vec<WindState>,
    drag: Option<Drag>,
    disturbance: Option<Disturbance>,
    t: f64,
    wind_buf: Vec<f64>,
    ext_buf: [f64; 9],
    scratch: Vec<f64>,
}

impl ExternalBatch {
    /// For `n` systems (≥ 1) with `wind` (None: still air), `drag` and `disturbance`.
    pub fn new(n: usize, wind: Option<&Wind>, drag: Option<Drag>, disturbance: Option<Disturbance>) -> Result<Self> {
        if n == 0 {
            return Err(Error::invalid("states", "0 systems", "N >= 1"));
        }
        let mut winds = crate::alloc::try_with_capacity("states", if wind.is_some() { n } else { 0 })?;
        if let Some(w) = wind {
            winds.extend((0..n).map(|i| WindState::new(&w.with_seed_offset(i as u64))));
        }
        let wind_buf = crate::alloc::try_with_capacity("states", if wind.is_some() { 3 * n } else { 0 })?;
        let scratch = crate::alloc::try_with_capacity("states", n * STATE_DIM)?;
        Ok(ExternalBatch { winds, drag, disturbance, t: 0.0, wind_buf, ext_buf: [0.0; 9], scratch })
    }

    /// The time of the steps taken so far (their sum), s: the disturbance is evaluated at it.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// One step of `h` (s) of every system (see [`step_external_many`]), all or nothing: on
    /// an error the states, the winds and the time are unchanged.
    pub fn step(&mut self, plants: &[Params], states: &mut [f64], thrust: &[f64], moment: &[f64], h: f64) -> Result<()> {
        if !self.winds.is_empty() && self.winds.len() * STATE_DIM != states.len() {
            return Err(Error::invalid("states", format!("{} values", states.len()), format!("({}, 24)", self.winds.len())));
        }
        self.wind_buf.clear();
        for w in &self.winds {
            self.wind_buf.extend_from_slice(w.velocity().as_slice());
        }
        let e = self.disturbance.map_or_else(External::default, |d| d.at(self.t));
        for (k, v) in [e.force_quad, e.moment, e.force_load].iter().enumerate() {
            self.ext_buf[3 * k..3 * k + 3].copy_from_slice(v.as_slice());
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(states);
        let external: &[f64] = if self.disturbance.is_some() { &self.ext_buf } else { &[] };
        let u = Held { thrust, moment, wind: &self.wind_buf, external };
        step_external_many(plants, &mut self.scratch, u, self.drag.as_ref(), h, true)?;
        states.copy_from_slice(&self.scratch);
        for w in &mut self.winds {
            w.advance(h);
        }
        self.t += h;
        Ok(())
    }
}

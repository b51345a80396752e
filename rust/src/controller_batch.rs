//! Many controllers at once: `N` copies of one controller, each with its own [`Memory`],
//! evaluated on an `(N, 24)` batch of taut states in one call (on a thread pool), and the
//! whole step of `N` learning environments (controller, residual action, RK4 substeps,
//! tension, desired load state) built on it.
//!
//! Every row is computed by exactly the code a single controller and a single
//! [`crate::step_taut`] run, in the same order, so the results are bit-identical to `N`
//! separate controllers whatever the number of threads.
//!
//! Frames and units as everywhere: thrust N along b3, moment N m body, states in the
//! layout of [`crate::state`], times s.

use crate::batch::{prefix, prefix_as, read_state};
use crate::cancel::Cancel;
use crate::control::{AnyController, Controller, Memory, TrackingErrors};
use crate::dynamics::{step_taut, taut_derivative};
use crate::error::{check_finite, check_positive, Error, Result};
use crate::params::Params;
use crate::state::{TautState, MANIFOLD_TOL, STATE_DIM};
use crate::trajectory::Trajectory;
use nalgebra::Vector3;

/// Rows per parallel task at most (a controller call is ~1-2 µs, an environment row ~6 µs:
/// enough to amortise scheduling); fewer in small batches ([`crate::parallel::task_rows`]:
/// 8 rows for 256 environments on 2 threads, 32 tasks, where 16 rows left 16 tasks, so that
/// the thread that finished first waited up to 16 rows of the other's).
const CHUNK: usize = 16;

/// One system of the batch: its controller and the memory its last evaluation produced
/// (committed only once every row has succeeded, see [`ControllerBatch::compute`]).
#[derive(Clone)]
struct Slot {
    ctrl: AnyController,
    pending: (Memory, TrackingErrors),
}

/// `N` copies of one controller with per-system memory.
#[derive(Clone)]
pub struct ControllerBatch {
    slots: Vec<Slot>,
}

/// Runs `body(i, slot, out_row)` for every row (rows of `width` entries of `out`; each as
/// batch row `i` for the callbacks, [`crate::callback::with_row`]), in parallel chunks when
/// `parallel`, and returns the error of the lowest-index failing row, with that row. A raised
/// `cancel` stops it between chunks with [`Error::Interrupted`] (its row: the chunk's first).
fn for_each_row<F>(
    slots: &mut [Slot],
    out: &mut [f64],
    width: usize,
    parallel: bool,
    cancel: &Cancel,
    body: F,
) -> std::result::Result<(), (usize, Error)>
where
    F: Fn(usize, &mut Slot, &mut [f64]) -> Result<()> + Sync,
{
    // Serial: the largest tasks (the pool is not consulted, nor started).
    let rows = if parallel { crate::parallel::task_rows(slots.len(), 1, CHUNK, 1) } else { CHUNK };
    // The lowest failing row: the first failing row of the lowest failing chunk, whose error
    // the chunks return (each chunk stops at its first failing row).
    let failed = std::sync::atomic::AtomicUsize::new(usize::MAX);
    let fail_at = |i: usize| {
        failed.fetch_min(i, std::sync::atomic::Ordering::Relaxed);
    };
    let run = |c: usize, slots: &mut [Slot], out: &mut [f64]| -> Result<()> {
        cancel.check(0.0, c * rows).inspect_err(|_| fail_at(c * rows))?;
        for (k, (slot, row)) in slots.iter_mut().zip(out.chunks_mut(width)).enumerate() {
            let i = c * rows + k;
            crate::callback::with_row(i, || body(i, slot, row)).inspect_err(|_| fail_at(i))?;
        }
        Ok(())
    };
    let res = if parallel {
        crate::parallel::for_chunks2(slots, rows, out, width * rows, run)
    } else {
        slots.chunks_mut(rows).zip(out.chunks_mut(width * rows)).enumerate().try_for_each(|(c, (s, o))| run(c, s, o))
    };
    res.map_err(|e| (failed.into_inner(), e))
}

impl ControllerBatch {
    /// `n` copies of `proto`, each starting from the initial memory (as after
    /// [`Controller::reset`]). Needs `n ≥ 1`.
    pub fn new(proto: &AnyController, n: usize) -> Result<Self> {
        if n == 0 {
            return Err(Error::invalid("n", 0, "an integer >= 1"));
        }
        let mut ctrl = proto.clone();
        ctrl.reset();
        let mut slots = Vec::new();
        slots.try_reserve_exact(n).map_err(|_| Error::invalid("n", n, "a batch that fits in memory"))?;
        slots.resize(n, Slot { ctrl, pending: Default::default() });
        Ok(ControllerBatch { slots })
    }

    /// The number of systems N.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Always false (a batch has at least one system).
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The controller of system `i` (its memory and errors are those of system i).
    pub fn get(&self, i: usize) -> Option<&AnyController> {
        self.slots.get(i).map(|s| &s.ctrl)
    }

    /// The memory and tracking errors of every system, in order (a batch's pickle).
    pub fn memories(&self) -> Vec<crate::present::MemoryState> {
        self.slots.iter().map(|s| crate::present::pack_memory(&s.ctrl.memory(), &s.ctrl.errors())).collect()
    }

    /// Sets what [`ControllerBatch::memories`] gave: one entry per system (else an error
    /// naming `state`, nothing changed).
    pub fn set_memories(&mut self, rows: Vec<crate::present::MemoryState>) -> Result<()> {
        self.check_len("state", rows.len(), 1)?;
        let rows = rows.into_iter().enumerate().map(|(i, row)| crate::present::unpack_memory(&format!("state[{i}]"), row));
        let rows = rows.collect::<Result<Vec<_>>>()?;
        for (s, (mem, errors)) in self.slots.iter_mut().zip(rows) {
            s.ctrl.set_memory(mem, errors);
        }
        Ok(())
    }

    /// Restores the initial memory of every system (`rows = None`) or of the systems whose
    /// entry of `rows` (N flags) is true.
    pub fn reset(&mut self, rows: Option<&[bool]>) -> Result<()> {
        if let Some(r) = rows {
            self.check_len("rows", r.len(), 1)?;
        }
        for (i, s) in self.slots.iter_mut().enumerate() {
            if rows.is_none_or(|r| r[i]) {
                s.ctrl.reset();
            }
        }
        Ok(())
    }

    fn check_len(&self, name: &str, len: usize, width: usize) -> Result<()> {
        let n = self.len();
        if len != n * width {
            let want = if width == 1 { format!("shape ({n},)") } else { format!("shape ({n}, {width})") };
            return Err(Error::invalid(name, format!("{len} entries"), want));
        }
        Ok(())
    }

    /// Checks times (1 shared or N), states (N, 24) and the hold.
    fn check_call(&self, times: &[f64], states: &[f64], hold: Option<f64>) -> Result<()> {
        match times {
            // One shared time is the number `t` (a (1,) array of a batch of one is checked
            // by the caller that knows it was one: Python's binding names it `t[0]`).
            [t] if !t.is_finite() => return Err(Error::invalid("t", t, "finite")),
            [_] => {}
            _ => {
                self.check_len("t", times.len(), 1)?;
                check_finite("t", times)?;
            }
        }
        self.check_len("states", states.len(), STATE_DIM)?;
        if let Some(dt) = hold {
            check_positive("dt", dt)?;
        }
        Ok(())
    }

    /// What [`Controller::compute`] of each system returns at `(t_i, state_i)`: thrust into
    /// `out[4i]`, moment (body) into `out[4i + 1..4i + 4]`. `times` has N entries or 1
    /// (shared); `hold` as in [`Controller::law_held`]. All or nothing: the memories advance
    /// only when every system succeeded; otherwise the error of the lowest-index failing
    /// system is returned (naming `states[i]`) and no memory has changed. Allocation-free.
    pub fn compute(
        &mut self,
        times: &[f64],
        states: &[f64],
        hold: Option<f64>,
        out: &mut [f64],
        parallel: bool,
        cancel: &Cancel,
    ) -> Result<()> {
        self.compute_rows(times, states, hold, out, parallel, cancel).map_err(|(_, e)| e)
    }

    /// [`Self::compute`], its error with the row it is the error of (None: of the arguments):
    /// a caller that keeps its own per-row errors (a Python callback's exception) reports the
    /// one of that row.
    pub fn compute_rows(
        &mut self,
        times: &[f64],
        states: &[f64],
        hold: Option<f64>,
        out: &mut [f64],
        parallel: bool,
        cancel: &Cancel,
    ) -> std::result::Result<(), (Option<usize>, Error)> {
        let whole = |e| (None, e);
        self.check_call(times, states, hold).map_err(whole)?;
        self.check_len("out", out.len(), 4).map_err(whole)?;
        let batch = true; // `states` is (N, 24): errors name the row, also for N = 1
        let res = for_each_row(&mut self.slots, out, 4, parallel, cancel, |i, slot, row| {
            let t = times[if times.len() == 1 { 0 } else { i }];
            let s = read_state(states, i, batch)?;
            // A refused reference is an error of the time, not of the state: unprefixed for a
            // shared `t` (it names the time), `t[i]: ...` for the row's own.
            let named = |e: Error| match (crate::control::refusal::is_refusal(&e), times.len()) {
                (true, 1) => e,
                (true, _) => prefix_as(e, "t", i, batch),
                (false, _) => prefix(e, i, batch),
            };
            let law = slot.ctrl.law_held(t, &s, hold, &slot.ctrl.memory()).map_err(named)?;
            slot.pending = (Memory { w2c: law.w2c, input: Some((law.thrust, law.moment)) }, law.errors);
            row[0] = law.thrust;
            row[1..4].copy_from_slice(law.moment.as_slice());
            Ok(())
        });
        res.map_err(|(i, e)| (Some(i), e))?;
        for s in self.slots.iter_mut() {
            s.ctrl.set_memory(s.pending.0, s.pending.1);
        }
        Ok(())
    }
}

/// How [`EnvStepper::step`] turns an action `a = (a_f, a_M)` (each in [−1, 1]) into the input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ActionMode {
    /// `f = f_C + s₀ a_f`, `M = M_C + s₁..₃ a_M` on top of the controller (scales N, N m).
    Residual([f64; 4]),
    /// `f = f_hover (1 + a_f)`, `M = M_trim + moment_scale a_M` (N m); no controller.
    Direct(f64),
}

/// The fixed part of a learning environment's step (python/offsetquad/envs): the plant, the
/// desired trajectory, the control period and the action map.
#[derive(Clone)]
pub struct EnvStepper {
    /// The plant stepped.
    pub plant: Params,
    /// The desired load trajectory (observed at the new time).
    pub traj: std::sync::Arc<dyn Trajectory>,
    /// Control period, s (the input is held that long; the controller's hold).
    pub dt: f64,
    /// RK4 steps of `dt / substeps` per control period.
    pub substeps: usize,
    /// The action map.
    pub mode: ActionMode,
    /// Hover thrust `(m_Q + m_L) g`, N (the input of a system whose controller failed).
    pub f_hover: f64,
    /// Trim moment at hover, N m, body.
    pub m_trim: Vector3<f64>,
    /// Upper clip of the thrust, N (the lower is 0).
    pub max_thrust: f64,
}

/// [`env_row::FAILED`] of a system whose state was refused or whose step failed.
pub const STEP_FAILED: f64 = 1.0;
/// [`env_row::FAILED`] of a system whose controller refused its (valid) state.
pub const REFUSED: f64 = 2.0;

/// Width of one output row of [`EnvStepper::step`], and where each part of it starts.
pub mod env_row {
    /// The new state, 24 entries.
    pub const STATE: usize = 0;
    /// The applied (clipped) thrust, N.
    pub const THRUST: usize = 24;
    /// The applied moment, N m body, 3 entries.
    pub const MOMENT: usize = 25;
    /// The cable tension at the new state with that input, N (NaN where it cannot be computed).
    pub const TENSION: usize = 28;
    /// Why the system failed: 0.0 it did not, [`super::STEP_FAILED`] the state was refused or
    /// the step could not be taken, [`super::REFUSED`] the controller refused a valid state
    /// (its reference, say: [`super::EnvStepper::refusal`] gives its message).
    pub const FAILED: usize = 29;
    /// The desired load position, velocity and acceleration at the new time (world; m, m/s, m/s²), 9 entries.
    pub const DESIRED: usize = 30;
    /// The row width.
    pub const WIDTH: usize = 39;
}

impl EnvStepper {
    /// Checks the fixed part: `dt` > 0, `1 ≤ substeps`, finite scales, `max_thrust` > 0.
    pub fn checked(self) -> Result<Self> {
        check_positive("dt", self.dt)?;
        check_positive("max_thrust", self.max_thrust)?;
        if self.substeps == 0 {
            return Err(Error::invalid("substeps", 0, "an integer >= 1"));
        }
        match self.mode {
            ActionMode::Residual(s) => check_finite("residual_scale", &s)?,
            ActionMode::Direct(s) => check_finite("moment_scale", &[s])?,
        }
        check_finite("f_hover", &[self.f_hover])?;
        check_finite("m_trim", self.m_trim.as_slice())?;
        Ok(self)
    }

    /// One environment step of every system `i` with `active[i]` (the others keep their
    /// state and time; their controller is not called): the input from the action (and, in
    /// residual mode, the controller's `compute(t_i, state_i, dt)`; a controller that refuses
    /// the state gives `(f_hover, M_trim)` and flags the system), the thrust clipped to
    /// [0, max_thrust], `substeps` RK4 steps of `dt / substeps` (a step that fails keeps the
    /// old state and flags the system), the tension at the new state, and the desired load
    /// state at the new time `t_i + dt`. `actions` (N, 4) must already be in [−1, 1];
    /// `out` (N, [`env_row::WIDTH`]). Errors: shapes, and a trajectory that is not finite
    /// at a new time. Allocation-free.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &self,
        batch: &mut ControllerBatch,
        states: &[f64],
        times: &[f64],
        actions: &[f64],
        active: &[bool],
        out: &mut [f64],
        parallel: bool,
        cancel: &Cancel,
    ) -> Result<()> {
        batch.check_len("states", states.len(), STATE_DIM)?;
        batch.check_len("t", times.len(), 1)?;
        batch.check_len("actions", actions.len(), 4)?;
        batch.check_len("active", active.len(), 1)?;
        batch.check_len("out", out.len(), env_row::WIDTH)?;
        check_finite("t", times)?;
        check_finite("actions", actions)?;
        for_each_row(&mut batch.slots, out, env_row::WIDTH, parallel, cancel, |i, slot, row| {
            self.row(i, slot, states, times[i], &actions[4 * i..4 * i + 4], active[i], row)
        })
        .map_err(|(_, e)| e)
    }

    #[allow(clippy::too_many_arguments)]
    fn row(&self, i: usize, slot: &mut Slot, states: &[f64], t: f64, a: &[f64], active: bool, row: &mut [f64]) -> Result<()> {
        use env_row::*;
        let s0 = &states[i * STATE_DIM..(i + 1) * STATE_DIM];
        // The caller's state, checked once (the controller, the integrator and the tension
        // of a system that does not move all read it).
        let start = read_state(states, i, false);
        let (mut f, mut m, mut failed, mut code) = (self.f_hover, self.m_trim, false, STEP_FAILED);
        match self.mode {
            ActionMode::Residual(k) => {
                if active {
                    match start.as_ref().map(|s| slot.ctrl.compute(t, s, Some(self.dt))) {
                        Ok(Ok((fc, mc))) => (f, m) = (fc, mc),
                        Ok(Err(_)) => (failed, code) = (true, REFUSED),
                        Err(_) => failed = true,
                    }
                }
                f += k[0] * a[0];
                m += Vector3::new(k[1] * a[1], k[2] * a[2], k[3] * a[3]);
            }
            ActionMode::Direct(k) => {
                f = self.f_hover * (1.0 + a[0]);
                m = self.m_trim + Vector3::new(a[1], a[2], a[3]) * k;
            }
        }
        // np.clip: x below 0 gives 0, above the cap the cap, else x itself.
        f = if f < 0.0 {
            0.0
        } else if f > self.max_thrust {
            self.max_thrust
        } else {
            f
        };
        // The state after the step: the start state when the system does not move or its
        // step is refused (then flagged).
        let mut s1 = start;
        if active && !failed {
            match s1.as_ref().map(|s| self.integrate(s, f, &m)) {
                Ok(Ok(s)) => s1 = Ok(s),
                _ => failed = true,
            }
        }
        row[STATE..STATE + STATE_DIM].copy_from_slice(s0);
        if active && !failed {
            if let Ok(s) = &s1 {
                s.write_to(&mut row[STATE..STATE + STATE_DIM]);
            }
        }
        row[THRUST] = f;
        row[MOMENT..MOMENT + 3].copy_from_slice(m.as_slice());
        row[TENSION] = s1.map(|s| taut_derivative(&self.plant, &s, f, &m).1).ok().filter(|x| x.is_finite()).unwrap_or(f64::NAN);
        row[FAILED] = if failed { code } else { 0.0 };
        let t1 = if active { t + self.dt } else { t };
        let d = self.traj.derivatives(t1);
        for k in 0..3 {
            row[DESIRED + 3 * k..DESIRED + 3 * k + 3].copy_from_slice(d[k].as_slice());
        }
        if !row[DESIRED..DESIRED + 9].iter().all(|x| x.is_finite()) {
            return Err(Error::invalid(format!("trajectory at t = {t1}"), "a non-finite value", "a trajectory finite at every time"));
        }
        Ok(())
    }

    /// The message of the refusal of system `i`'s controller at `(t, state)` (a row that
    /// [`EnvStepper::step`] flagged [`REFUSED`]): its `compute(t, state, dt)` run again on a
    /// copy (a refusal leaves the memory as it was, so the copy refuses likewise); `None`
    /// where it computes or `state` is not a valid one.
    pub fn refusal(&self, batch: &ControllerBatch, i: usize, state: &[f64], t: f64) -> Option<String> {
        let s = read_state(state, 0, false).ok()?;
        let mut c = batch.get(i)?.clone();
        c.compute(t, &s, Some(self.dt)).err().map(|e| e.to_string())
    }

    /// `substeps` RK4 steps of one system from the checked state `s`, refusing a
    /// non-finite result after any substep, and the end state checked on the manifold (as
    /// `offsetquad.step` would check it at the next step).
    ///
    /// The states between substeps are not checked (the single environment's
    /// `offsetquad.step` checks each): each is the projection ([`TautState::project`]) of a
    /// finite RK4 result, on the manifold by construction (to rounding, far inside
    /// [`MANIFOLD_TOL`]). A check could refuse one only where that projection cannot reach
    /// the manifold: an RK4 result whose `R` is (numerically) singular, or `q`, `ω` so large
    /// that their squares overflow. RK4 multiplies `R` on the right, so a singular `R` stays
    /// singular in the later substeps and the end state's check refuses it: the system is
    /// flagged with its start state kept, the single environment's outcome; overflowing
    /// states leave the finite range within the step and are refused as non-finite. Only a
    /// state that left the manifold and came back within one step would be treated
    /// differently. Skipping the checks saves 7 % of a 10-substep row's instructions.
    fn integrate(&self, s: &TautState, f: f64, m: &Vector3<f64>) -> Result<TautState> {
        let h = self.dt / self.substeps as f64;
        let mut s = *s;
        for _ in 0..self.substeps {
            s = step_taut(&self.plant, &s, f, m, h);
            if !s.is_finite() {
                return Err(Error::invalid(
                    "state",
                    "a state whose result is not finite",
                    "small enough that the result stays finite (it overflowed)",
                ));
            }
        }
        s.check_manifold(MANIFOLD_TOL)?;
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    //! A batch equals N single controllers bit for bit, serial or parallel; errors leave
    //! every memory unchanged.
    use super::*;
    use crate::cancel::NEVER;
    use crate::control::{Gains, GeometricController};
    use crate::math::rot_x;
    use crate::state::TautState;
    use crate::trajectory::Circle;
    use std::sync::Arc;

    fn states(n: usize) -> Vec<f64> {
        (0..n)
            .flat_map(|i| {
                let mut s = TautState::paper_initial();
                s.rot = rot_x(0.01 * i as f64);
                s.big_omega = Vector3::new(0.1, -0.02 * i as f64, 0.3);
                s.to_array()
            })
            .collect()
    }

    fn controllers() -> Vec<AnyController> {
        let p = Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
        let mut held = GeometricController::paper(p, traj.clone(), Gains::default()).unwrap();
        held.set_hold_compensation(true);
        vec![
            AnyController::Geometric(GeometricController::paper(p, traj.clone(), Gains::default()).unwrap()),
            AnyController::Geometric(GeometricController::zero_offset(p, traj.clone(), Gains::default()).unwrap()),
            AnyController::Geometric(held),
        ]
    }

    #[test]
    fn batch_equals_single_controllers_bit_for_bit() {
        let n = 70;
        let x = states(n);
        for proto in controllers() {
            for parallel in [false, true] {
                let mut batch = ControllerBatch::new(&proto, n).unwrap();
                let mut singles: Vec<AnyController> = (0..n).map(|_| proto.clone()).collect();
                let mut out = vec![0.0; 4 * n];
                for k in 0..3 {
                    let times: Vec<f64> = (0..n).map(|i| 0.01 * k as f64 + 1e-3 * i as f64).collect();
                    batch.compute(&times, &x, Some(0.01), &mut out, parallel, &NEVER).unwrap();
                    for (i, c) in singles.iter_mut().enumerate() {
                        let s = TautState::from_array(&x[24 * i..]);
                        let (f, m) = c.compute(times[i], &s, Some(0.01)).unwrap();
                        assert_eq!(out[4 * i], f);
                        assert_eq!(&out[4 * i + 1..4 * i + 4], m.as_slice());
                        assert_eq!(batch.get(i).unwrap().memory(), c.memory());
                    }
                }
            }
        }
    }

    #[test]
    fn a_bad_row_is_named_and_changes_no_memory() {
        let n = 40;
        let mut x = states(n);
        x[24 * 17 + 6] = 2.0; // q of system 17 not unit
        x[24 * 30 + 6] = 2.0;
        let mut batch = ControllerBatch::new(&controllers()[0], n).unwrap();
        let mut out = vec![0.0; 4 * n];
        let e = batch.compute(&[0.5], &x, None, &mut out, true, &NEVER).unwrap_err();
        assert!(e.to_string().starts_with("states[17]: q"), "{e}");
        assert!((0..n).all(|i| batch.get(i).unwrap().memory() == Memory::default()));
        let e = batch.compute(&[0.5, 1.0], &states(n), None, &mut out, true, &NEVER).unwrap_err();
        assert_eq!(e.to_string(), format!("t must be shape ({n},), got 2 entries"));
        // One shared time is the number `t`; the rows' own times are `t[i]`.
        let e = batch.compute(&[f64::NAN], &states(n), None, &mut out, true, &NEVER).unwrap_err();
        assert_eq!(e.to_string(), "t must be finite, got NaN");
        let mut times = vec![0.5; n];
        times[3] = f64::INFINITY;
        let e = batch.compute(&times, &states(n), None, &mut out, true, &NEVER).unwrap_err();
        assert_eq!(e.to_string(), "t[3] must be finite, got inf");
    }

    /// A refused reference is the time's error, not the state's: a shared `t` is named by the
    /// refusal itself (no `states[0]:`), a row's own time as `t[i]` (a bad state still names
    /// `states[i]`: `a_bad_row_is_named_and_changes_no_memory`). No memory changes.
    #[test]
    fn a_refused_reference_names_the_time_not_the_state() {
        let p = Params::paper();
        // A 3 m circle at 2 Hz: the offset map does not converge at t = 0.25.
        let c = GeometricController::paper(p, Arc::new(Circle::new(3.0, 2.0)), Gains::default()).unwrap();
        let n = 5;
        let mut batch = ControllerBatch::new(&AnyController::Geometric(c), n).unwrap();
        let mut out = vec![0.0; 4 * n];
        for parallel in [false, true] {
            let e = batch.compute(&[0.25], &states(n), None, &mut out, parallel, &NEVER).unwrap_err().to_string();
            assert!(e.starts_with("the flat reference at t = 0.25 must be defined, got none: ") && e.contains("did not converge"), "{e}");
            // The rows' own times, all 0.25: the first row's is named.
            let e = batch.compute(&[0.25; 5], &states(n), None, &mut out, parallel, &NEVER).unwrap_err().to_string();
            assert!(e.starts_with("t[0]: the flat reference at t = 0.25 must be defined"), "{e}");
            assert!((0..n).all(|i| batch.get(i).unwrap().memory() == Memory::default()));
        }
    }

    #[test]
    fn env_step_equals_single_systems() {
        // Each row: controller compute, residual, clip, substeps of step_taut, tension.
        let n = 33;
        let x = states(n);
        let p = Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
        let (f_hover, m_trim) = (5.0, Vector3::new(0.01, -0.02, 0.0));
        let env = EnvStepper {
            plant: p,
            traj: traj.clone(),
            dt: 0.01,
            substeps: 3,
            mode: ActionMode::Residual([1.0, 0.02, 0.02, 0.01]),
            f_hover,
            m_trim,
            max_thrust: 15.0,
        }
        .checked()
        .unwrap();
        let proto = controllers()[0].clone();
        for parallel in [false, true] {
            let mut batch = ControllerBatch::new(&proto, n).unwrap();
            let actions: Vec<f64> = (0..4 * n).map(|k| ((k * 37 % 19) as f64 / 9.0 - 1.0).clamp(-1.0, 1.0)).collect();
            let active: Vec<bool> = (0..n).map(|i| i % 5 != 3).collect();
            let times: Vec<f64> = (0..n).map(|i| 0.01 * i as f64).collect();
            let mut out = vec![0.0; env_row::WIDTH * n];
            env.step(&mut batch, &x, &times, &actions, &active, &mut out, parallel, &NEVER).unwrap();
            for i in 0..n {
                let row = &out[env_row::WIDTH * i..env_row::WIDTH * (i + 1)];
                let s = TautState::from_array(&x[24 * i..]);
                let a = &actions[4 * i..4 * i + 4];
                let mut c = proto.clone();
                let (fc, mc) = if active[i] { c.compute(times[i], &s, Some(0.01)).unwrap() } else { (f_hover, m_trim) };
                let f = (fc + a[0]).clamp(0.0, 15.0);
                let m = mc + Vector3::new(0.02 * a[1], 0.02 * a[2], 0.01 * a[3]);
                let mut s1 = s;
                if active[i] {
                    for _ in 0..3 {
                        s1 = step_taut(&p, &s1, f, &m, 0.01 / 3.0);
                    }
                }
                assert_eq!(&row[..24], &s1.to_array()[..]);
                assert_eq!(row[env_row::THRUST], f);
                assert_eq!(&row[env_row::MOMENT..env_row::MOMENT + 3], m.as_slice());
                assert_eq!(row[env_row::TENSION], taut_derivative(&p, &s1, f, &m).1);
                assert_eq!(row[env_row::FAILED], 0.0);
                let t1 = if active[i] { times[i] + 0.01 } else { times[i] };
                assert_eq!(&row[env_row::DESIRED..env_row::DESIRED + 3], traj.derivatives(t1)[0].as_slice());
                assert_eq!(batch.get(i).unwrap().memory(), c.memory());
            }
        }
    }

    #[test]
    fn env_step_flags_refused_and_overflowing_rows_and_keeps_their_start_state() {
        // Direct mode (no controller). Row 1: q not unit, refused by the one check of the
        // start state; row 2: Omega so large that RK4 overflows within the first substep
        // (|Omega x J Omega| ~ 1e197 with the paper's unequal inertia, squared in the next
        // stages); row 3: inactive. Each keeps its start state bit for bit; 1 and 2 are
        // flagged; the tension is the start state's (NaN where that state is refused or the
        // tension is not finite).
        let n = 5;
        let mut x = states(n);
        x[24 + 6] = 2.0;
        x[48 + 21..48 + 24].copy_from_slice(&[1e100; 3]);
        let p = Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
        let env = EnvStepper {
            plant: p,
            traj: traj.clone(),
            dt: 0.01,
            substeps: 4,
            mode: ActionMode::Direct(0.05),
            f_hover: 6.0,
            m_trim: Vector3::new(0.0, 0.01, 0.0),
            max_thrust: 15.0,
        }
        .checked()
        .unwrap();
        let mut batch = ControllerBatch::new(&controllers()[0], n).unwrap();
        let actions: Vec<f64> = (0..4 * n).map(|k| 0.1 * (k % 3) as f64 - 0.1).collect();
        let active = [true, true, true, false, true];
        let times = [0.0, 0.5, 1.0, 1.5, 2.0];
        let mut out = vec![0.0; env_row::WIDTH * n];
        env.step(&mut batch, &x, &times, &actions, &active, &mut out, false, &NEVER).unwrap();
        for i in 0..n {
            let row = &out[env_row::WIDTH * i..env_row::WIDTH * (i + 1)];
            let a = &actions[4 * i..4 * i + 4];
            let f = 6.0 * (1.0 + a[0]);
            let m = Vector3::new(0.0, 0.01, 0.0) + Vector3::new(a[1], a[2], a[3]) * 0.05;
            let s0 = TautState::from_array(&x[24 * i..]);
            let stepped = (0..4).fold(s0, |s, _| step_taut(&p, &s, f, &m, 0.01 / 4.0));
            let moved = i == 0 || i == 4;
            let want = if moved { stepped.to_array() } else { s0.to_array() };
            assert_eq!(&row[..24], &want[..], "row {i}");
            assert!(moved || i == 3 || !stepped.is_finite() || s0.check_manifold(MANIFOLD_TOL).is_err(), "row {i}");
            assert_eq!(row[env_row::FAILED], if i == 1 || i == 2 { 1.0 } else { 0.0 }, "row {i}");
            let t = if i == 1 { f64::NAN } else { taut_derivative(&p, &TautState::from_array(&want), f, &m).1 };
            let t = if t.is_finite() { t } else { f64::NAN };
            assert!(row[env_row::TENSION] == t || (row[env_row::TENSION].is_nan() && t.is_nan()), "row {i}");
            let t1 = if active[i] { times[i] + 0.01 } else { times[i] };
            assert_eq!(&row[env_row::DESIRED + 6..env_row::DESIRED + 9], traj.derivatives(t1)[2].as_slice());
        }
    }

    #[test]
    fn env_step_tells_a_refused_reference_from_a_failed_step_and_says_why() {
        // Residual mode on a 3 m circle at 0.6 Hz, whose flat map with the paper's offset does
        // not converge at t = 0 (but does at t = 0.1): row 0 at t = 0 is refused by its
        // controller (REFUSED, state kept), row 1 at t = 0.1 steps, row 2 (q not unit) is a
        // refused state (STEP_FAILED). `refusal` gives row 0's message and None for row 1.
        let n = 3;
        let mut x = states(n);
        x[48 + 6] = 2.0;
        let p = Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.6));
        let env = EnvStepper {
            plant: p,
            traj: traj.clone(),
            dt: 0.01,
            substeps: 2,
            mode: ActionMode::Residual([1.0, 0.02, 0.02, 0.01]),
            f_hover: 6.0,
            m_trim: Vector3::zeros(),
            max_thrust: 15.0,
        }
        .checked()
        .unwrap();
        let c = GeometricController::paper(p, traj, Gains::default()).unwrap();
        let said = c.reference_state(0.0).unwrap_err().to_string();
        let proto = AnyController::Geometric(c);
        let mut batch = ControllerBatch::new(&proto, n).unwrap();
        let times = [0.0, 0.1, 0.1];
        let mut out = vec![0.0; env_row::WIDTH * n];
        env.step(&mut batch, &x, &times, &[0.0; 12], &[true; 3], &mut out, false, &NEVER).unwrap();
        let code = |i: usize| out[env_row::WIDTH * i + env_row::FAILED];
        assert_eq!((code(0), code(1), code(2)), (REFUSED, 0.0, STEP_FAILED));
        assert_eq!(&out[..24], &x[..24]);
        let why = env.refusal(&batch, 0, &x[..24], 0.0).expect("row 0 is refused");
        assert!(why.starts_with("the flat reference at t = 0 must be defined, got none: ") && why.contains("did not converge"), "{why}");
        assert_eq!(why, said);
        assert_eq!(env.refusal(&batch, 1, &x[24..48], 0.1), None);
        assert_eq!(env.refusal(&batch, 2, &x[48..72], 0.1), None); // not a valid state: no refusal
        assert_eq!(env.refusal(&batch, 3, &x[..24], 0.0), None); // no such row
    }
}

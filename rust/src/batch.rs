//! Many systems at once on flat row-major buffers: `(N, 24)` states, `(N,)` thrusts,
//! `(N, 3)` moments. Each system is independent, so the results are bit-identical to the
//! single-system functions whatever the number of threads.

use crate::cancel::Cancel;
use crate::dynamics::step_taut;
use crate::dynamics::taut_derivative;
use crate::error::{check_finite, Error, Result};
use crate::lane_kernel;
use crate::lanes::{self, Kernel, LANES};
use crate::params::Params;
use crate::state::{TautState, MANIFOLD_TOL, STATE_DIM};
use nalgebra::Vector3;

pub use crate::parallel::with_threads;

/// Systems per parallel task at most (large enough to amortise scheduling; fewer in small
/// batches, [`crate::parallel::task_rows`]) and at least.
const CHUNK: usize = 64;
const MIN_CHUNK: usize = 16;

/// Systems per task of a batch of `n` on the current pool (a multiple of [`LANES`]).
fn chunk_rows(n: usize) -> usize {
    crate::parallel::task_rows(n, MIN_CHUNK, CHUNK, LANES)
}

/// Inputs of a batch call, borrowed. `thrust` has `N` entries or 1 (shared); `moment` has
/// `3N` entries or 3 (shared).
#[derive(Clone, Copy)]
pub struct Inputs<'a> {
    /// Thrusts, N.
    pub thrust: &'a [f64],
    /// Moments, N m, body, row-major `(N, 3)`.
    pub moment: &'a [f64],
}

impl Inputs<'_> {
    fn check(&self, n: usize) -> Result<()> {
        if self.thrust.len() != n && self.thrust.len() != 1 {
            return Err(Error::invalid("thrust", format!("{} entries", self.thrust.len()), format!("a scalar or shape ({n},)")));
        }
        if self.moment.len() != 3 * n && self.moment.len() != 3 {
            return Err(Error::invalid("moment", format!("{} entries", self.moment.len()), format!("shape (3,) or ({n}, 3)")));
        }
        self.check_finite()
    }

    /// Every thrust and moment entry finite; an `(N, 3)` moment's bad entry is named by its
    /// row and component (`moment[i][k]`), not its flat index.
    pub fn check_finite(&self) -> Result<()> {
        match self.thrust {
            // A shared thrust (given as a number, or one entry): `thrust`, not `thrust[0]`.
            [f] if !f.is_finite() => return Err(Error::invalid("thrust", f, "finite")),
            _ => check_finite("thrust", self.thrust)?,
        }
        match self.moment.len() {
            3 => check_finite("moment", self.moment),
            _ if crate::math::all_finite(self.moment) => Ok(()),
            // An (N, 3) moment: name the row and the component (moment[i][k]), not the flat index.
            _ => {
                let i = self.moment.iter().position(|x| !x.is_finite()).unwrap_or(0) / 3;
                check_finite(&format!("moment[{i}]"), &self.moment[3 * i..3 * i + 3])
            }
        }
    }

    /// The input of system `i` (a shared entry or row `i`).
    #[inline]
    pub fn get(&self, i: usize) -> (f64, Vector3<f64>) {
        let f = if self.thrust.len() == 1 { self.thrust[0] } else { self.thrust[i] };
        let j = if self.moment.len() == 3 { 0 } else { 3 * i };
        (f, Vector3::new(self.moment[j], self.moment[j + 1], self.moment[j + 2]))
    }

    /// The inputs of systems `i..i + 4` in lanes ([`lanes::pack_inputs`] of their
    /// [`Inputs::get`]), read straight from the arrays: a shared entry splat, per-system
    /// thrusts as they are, the `(4, 3)` block of moments transposed.
    #[inline]
    fn lanes(&self, i: usize) -> (lane_kernel::Lanes, [lane_kernel::Lanes; 3]) {
        let f = if self.thrust.len() == 1 {
            [self.thrust[0]; LANES]
        } else {
            let t = &self.thrust[i..i + LANES];
            [t[0], t[1], t[2], t[3]]
        };
        // (Arrays written out, not `array::from_fn`: a build without LTO calls its closure
        // out of line.)
        let m = if self.moment.len() == 3 {
            let m = &self.moment[..3];
            [[m[0]; LANES], [m[1]; LANES], [m[2]; LANES]]
        } else {
            let m = &self.moment[3 * i..3 * (i + LANES)];
            [[m[0], m[3], m[6], m[9]], [m[1], m[4], m[7], m[10]], [m[2], m[5], m[8], m[11]]]
        };
        (f, m)
    }
}

/// Reads and checks system `i` of a flat `(N, 24)` buffer (finite, on the manifold to
/// [`MANIFOLD_TOL`]); errors name `state[i]`.
pub fn read_state(states: &[f64], i: usize, batch: bool) -> Result<TautState> {
    let s = TautState::from_array(&states[i * STATE_DIM..(i + 1) * STATE_DIM]);
    s.check_manifold(MANIFOLD_TOL).map_err(|e| prefix(e, i, batch))?;
    Ok(s)
}

/// Refuses a non-finite result of system `i` (a finite but huge state that overflows): no
/// function ever returns NaN or inf.
pub fn check_finite_output(xs: &[f64], i: usize, batch: bool) -> Result<()> {
    if xs.iter().all(|x| x.is_finite()) {
        return Ok(());
    }
    let field = if batch { format!("states[{i}]") } else { "state".to_string() };
    Err(Error::invalid(field, "a state whose result is not finite", "small enough that the result stays finite (it overflowed)"))
}

/// Applies `f` to every system of a flat `(N, 24)` buffer, each read (and checked) by
/// `read`, and collects its `W` outputs per system, each checked finite. `out_name` names
/// the output in allocation errors.
pub fn collect_rows<S, const W: usize>(
    states: &[f64],
    batch: bool,
    out_name: &str,
    read: impl Fn(&[f64], usize, bool) -> Result<S>,
    f: impl Fn(&S) -> [f64; W],
) -> Result<Vec<f64>> {
    let n = states.len() / STATE_DIM;
    let mut out = crate::alloc::try_with_capacity(out_name, W * n)?;
    for i in 0..n {
        let v = f(&read(states, i, batch)?);
        check_finite_output(&v, i, batch)?;
        out.extend_from_slice(&v);
    }
    Ok(out)
}

/// Prefixes a batch error with the system `states[i]` it is about.
pub fn prefix(e: Error, i: usize, batch: bool) -> Error {
    prefix_as(e, "states", i, batch)
}

/// [`prefix`] for a batch argument called `name`: `name[i]: ...`.
pub fn prefix_as(e: Error, name: &str, i: usize, batch: bool) -> Error {
    match e {
        Error::Invalid { field, value, expected } if batch => Error::Invalid { field: format!("{name}[{i}]: {field}"), value, expected },
        other => other,
    }
}

fn check_output(field: &str, xs: &[f64], i: usize, batch: bool) -> Result<()> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        let at = if batch { format!("{field} of system {i}") } else { field.to_string() };
        // Named after the computation that overflowed (a derivative or a tension is no step).
        Err(Error::invalid(at, "a non-finite result", format!("finite ({})", failed_because(field))))
    }
}

/// Why a step (or a derivative, a tension) gave a non-finite result: it overflowed, or (a
/// step) its R had no rotation near it to project to ([`crate::state::TautState::project`]).
pub(crate) fn failed_because(field: &str) -> String {
    if field.starts_with("step") {
        "the step overflowed or left SO(3): the inputs, the state or dt are too large".to_string()
    } else {
        format!("the {field} overflowed: the inputs or the state are too large")
    }
}

/// Runs `body(i, out_row)` for every system, in parallel chunks when `parallel`, and
/// returns the error of the lowest-index failing system (deterministic).
/// A raised `cancel` stops it between chunks with [`Error::Interrupted`].
fn for_each_system<F>(out: &mut [f64], width: usize, parallel: bool, cancel: &Cancel, body: F) -> Result<()>
where
    F: Fn(usize, &mut [f64]) -> Result<()> + Sync,
{
    for_each_chunk(out, width, parallel, cancel, |first, rows| {
        for (k, row) in rows.chunks_mut(width).enumerate() {
            body(first + k, row)?;
        }
        Ok(())
    })
}

/// Runs `body(first, rows)` on consecutive chunks of [`chunk_rows`] rows of `width`
/// ([`CHUNK`] when serial; the last one shorter), `first` being the index of the chunk's
/// first system; in parallel when `parallel` ([`crate::parallel::for_chunks`]: the caller
/// and the team's helpers from outside a pool). The error returned is the first chunk's
/// that failed (each chunk returns its lowest-index error), whatever the thread count; a
/// raised `cancel` stops it between chunks. Allocation-free: the errors are reduced, not
/// collected.
fn for_each_chunk<F>(out: &mut [f64], width: usize, parallel: bool, cancel: &Cancel, body: F) -> Result<()>
where
    F: Fn(usize, &mut [f64]) -> Result<()> + Sync,
{
    // Serial: the largest tasks (the pool is not consulted, nor started).
    let rows = if parallel { chunk_rows(out.len() / width.max(1)) } else { CHUNK };
    let run_chunk = |c: usize, chunk: &mut [f64]| -> Result<()> {
        cancel.check(0.0, c * rows)?;
        body(c * rows, chunk)
    };
    if parallel {
        crate::parallel::for_chunks(out, width * rows, run_chunk)
    } else {
        out.chunks_mut(width * rows).enumerate().try_for_each(|(c, chunk)| run_chunk(c, chunk))
    }
}

fn check_params(params: &[Params], n: usize) -> Result<()> {
    if params.len() == 1 || params.len() == n {
        Ok(())
    } else {
        Err(Error::invalid("params", format!("{} parameter sets", params.len()), format!("one or {n}")))
    }
}

fn count(states: &[f64]) -> Result<usize> {
    if states.len() % STATE_DIM != 0 {
        return Err(Error::invalid("states", format!("{} entries", states.len()), "shape (N, 24)"));
    }
    Ok(states.len() / STATE_DIM)
}

/// Checks that the output buffer has room for exactly `n` rows of `width`.
fn check_out(out: &[f64], n: usize, width: usize) -> Result<()> {
    if out.len() != n * width {
        let want = if width == 1 { format!("shape ({n},)") } else { format!("shape ({n}, {width})") };
        return Err(Error::invalid("out", format!("{} entries", out.len()), want));
    }
    Ok(())
}

/// Whether errors name the system (`states[i]: ...`): the caller's `batch` (its argument was
/// `(N, 24)`, also for N = 1), else for more than one system.
fn rows_named(batch: Option<bool>, n: usize) -> bool {
    batch.unwrap_or(n > 1)
}

/// Taut derivatives of `N` systems into `out` `(N, 24)`.
pub fn derivative_many(p: &Params, states: &[f64], u: Inputs<'_>, out: &mut [f64], parallel: bool, cancel: &Cancel) -> Result<()> {
    derivative_many_as(p, states, None, u, out, parallel, cancel)
}

/// [`derivative_many`] whose errors name the system when `batch` is `Some(true)` (the
/// caller's argument was `(N, 24)`, also for N = 1), not when `Some(false)` (one `(24,)`
/// state); `None`: for N > 1.
pub fn derivative_many_as(
    p: &Params,
    states: &[f64],
    batch: Option<bool>,
    u: Inputs<'_>,
    out: &mut [f64],
    parallel: bool,
    cancel: &Cancel,
) -> Result<()> {
    let n = count(states)?;
    u.check(n)?;
    check_out(out, n, STATE_DIM)?;
    let batch = rows_named(batch, n);
    let scalar = |i: usize, row: &mut [f64]| {
        let s = read_state(states, i, batch)?;
        let (f, m) = u.get(i);
        taut_derivative(p, &s, f, &m).0.write_to(row);
        check_output("derivative", row, i, batch)
    };
    let p4 = lanes::pack_params([p; LANES]);
    for_each_chunk(out, STATE_DIM, parallel, cancel, |first, rows| {
        by_lanes(first, rows, &scalar, |i, out| {
            let (f, m) = u.lanes(i);
            lanes::derivative_rows(Kernel::Auto, &p4, &states[i * STATE_DIM..], f, &m, out)
        })
    })
}

/// The lane path of a chunk of rows (`rows` holds systems `first..`): each group of
/// [`LANES`] systems goes through `group(i, out)` (systems `i..i + 4`), which writes the
/// group's lane results into its rows `out` and returns the lanes to recompute by `scalar`
/// (those whose result is not finite, checked by the kernel on its lanes, and all four
/// when one of its states does not pass the scalar path's check); those lanes and the
/// remainder run `scalar(i, row)`. Errors are therefore the scalar path's, for the same
/// lowest-index system.
fn by_lanes(
    first: usize,
    rows: &mut [f64],
    scalar: &impl Fn(usize, &mut [f64]) -> Result<()>,
    group: impl Fn(usize, &mut [f64]) -> [bool; LANES],
) -> Result<()> {
    let whole = rows.len() / (LANES * STATE_DIM) * LANES;
    let mut groups = rows.chunks_exact_mut(LANES * STATE_DIM);
    for (g, out) in (&mut groups).enumerate() {
        let i = first + g * LANES;
        let redo = group(i, out);
        for (k, row) in out.chunks_mut(STATE_DIM).enumerate() {
            if redo[k] {
                scalar(i + k, row)?;
            }
        }
    }
    let rest = groups.into_remainder();
    for (k, row) in rest.chunks_mut(STATE_DIM).enumerate() {
        scalar(first + whole + k, row)?;
    }
    Ok(())
}

/// Tensions (N) of `N` systems into `out` `(N,)`.
pub fn tension_many(p: &Params, states: &[f64], u: Inputs<'_>, out: &mut [f64], cancel: &Cancel) -> Result<()> {
    tension_many_as(p, states, None, u, out, cancel)
}

/// [`tension_many`] naming the system in errors as [`derivative_many_as`] does.
pub fn tension_many_as(p: &Params, states: &[f64], batch: Option<bool>, u: Inputs<'_>, out: &mut [f64], cancel: &Cancel) -> Result<()> {
    let n = count(states)?;
    u.check(n)?;
    check_out(out, n, 1)?;
    let batch = rows_named(batch, n);
    for_each_system(out, 1, false, cancel, |i, row| {
        let s = read_state(states, i, batch)?;
        let (f, m) = u.get(i);
        row[0] = taut_derivative(p, &s, f, &m).1;
        check_output("tension", row, i, batch)
    })
}

/// One RK4 step of `dt` seconds for each of `N` systems into `out` `(N, 24)`.
pub fn step_many(p: &Params, states: &[f64], u: Inputs<'_>, dt: f64, out: &mut [f64], parallel: bool, cancel: &Cancel) -> Result<()> {
    step_many_params(std::slice::from_ref(p), states, u, dt, out, parallel, cancel)
}

/// [`step_many`] with one parameter set per system (`params.len()` is `N` or 1).
pub fn step_many_params(
    params: &[Params],
    states: &[f64],
    u: Inputs<'_>,
    dt: f64,
    out: &mut [f64],
    parallel: bool,
    cancel: &Cancel,
) -> Result<()> {
    step_many_params_lanes(params, states, u, dt, out, parallel, true, cancel)
}

/// [`step_many_params`] on lanes of 4 systems ([`crate::lanes`]) when `lanes` (what
/// [`step_many_params`] does), else one system at a time. Both give the same bits (tested
/// below); the scalar mode stays for the benchmarks' comparison.
pub fn step_many_params_lanes(
    params: &[Params],
    states: &[f64],
    u: Inputs<'_>,
    dt: f64,
    out: &mut [f64],
    parallel: bool,
    lanes: bool,
    cancel: &Cancel,
) -> Result<()> {
    step_many_params_kernel(params, states, u, dt, out, parallel, lanes.then_some(Kernel::Auto), cancel)
}

/// [`step_many_params_lanes`] with the build of the lane kernel chosen (`None`: one system
/// at a time), so that tests compare the AVX2 and the portable builds with the scalar path.
pub fn step_many_params_kernel(
    params: &[Params],
    states: &[f64],
    u: Inputs<'_>,
    dt: f64,
    out: &mut [f64],
    parallel: bool,
    kernel: Option<Kernel>,
    cancel: &Cancel,
) -> Result<()> {
    step_kernel_as(params, states, None, u, dt, out, parallel, kernel, cancel)
}

/// [`step_many`] naming the system in errors as [`derivative_many_as`] does.
#[allow(clippy::too_many_arguments)]
pub fn step_many_as(
    p: &Params,
    states: &[f64],
    batch: Option<bool>,
    u: Inputs<'_>,
    dt: f64,
    out: &mut [f64],
    parallel: bool,
    cancel: &Cancel,
) -> Result<()> {
    step_kernel_as(std::slice::from_ref(p), states, batch, u, dt, out, parallel, Some(Kernel::Auto), cancel)
}

#[allow(clippy::too_many_arguments)]
fn step_kernel_as(
    params: &[Params],
    states: &[f64],
    batch: Option<bool>,
    u: Inputs<'_>,
    dt: f64,
    out: &mut [f64],
    parallel: bool,
    kernel: Option<Kernel>,
    cancel: &Cancel,
) -> Result<()> {
    crate::error::check_positive("dt", dt)?;
    let n = count(states)?;
    u.check(n)?;
    check_params(params, n)?;
    check_out(out, n, STATE_DIM)?;
    let shared = (params.len() == 1 && kernel.is_some()).then(|| lanes::pack_params([&params[0]; LANES]));
    let step = StepRows { params, u, dt, kernel, shared, batch: rows_named(batch, n) };
    for_each_chunk(out, STATE_DIM, parallel, cancel, |first, rows| step.run(first, &states[first * STATE_DIM..][..rows.len()], rows))
}

/// One RK4 step of the rows of a chunk, for [`step_many_params_kernel`] and
/// [`step_in_place_with`]: the same work whichever buffer the input rows are read from.
struct StepRows<'a> {
    params: &'a [Params],
    u: Inputs<'a>,
    dt: f64,
    kernel: Option<Kernel>,
    /// The shared parameters packed once per call (`params.len() == 1`, lane path).
    shared: Option<lane_kernel::Soa>,
    batch: bool,
}

impl StepRows<'_> {
    /// Steps systems `first..` from their rows `x` into `out` (as many rows): on lanes of 4
    /// ([`by_lanes`]) when a kernel is chosen, else one system at a time; errors name the
    /// system's index in the whole batch.
    fn run(&self, first: usize, x: &[f64], out: &mut [f64]) -> Result<()> {
        let plant = |i: usize| &self.params[if self.params.len() == 1 { 0 } else { i }];
        let scalar = |i: usize, row: &mut [f64]| {
            let s = read_state(x, i - first, false).map_err(|e| prefix(e, i, self.batch))?;
            let (f, m) = self.u.get(i);
            step_taut(plant(i), &s, f, &m, self.dt).write_to(row);
            check_output("step", row, i, self.batch)
        };
        let Some(kernel) = self.kernel else {
            for (k, row) in out.chunks_mut(STATE_DIM).enumerate() {
                scalar(first + k, row)?;
            }
            return Ok(());
        };
        by_lanes(first, out, &scalar, |i, out| {
            // The shared parameters by reference (not a copy per group).
            let own;
            let p4 = match &self.shared {
                Some(p4) => p4,
                None => {
                    own = lanes::pack_params(std::array::from_fn(|k| plant(i + k)));
                    &own
                }
            };
            let (f, m) = self.u.lanes(i);
            lanes::step_rows(kernel, p4, &x[(i - first) * STATE_DIM..], f, &m, self.dt, out)
        })
    }
}

/// Steps `N` systems in place: every row of `states` `(N, 24)` is replaced by one RK4 step
/// of `dt`. All rows are checked first and the new states are computed into a scratch
/// buffer (kept per thread and reused, so a steady loop does not allocate), so on error
/// (a bad row, a step that overflows, a raised `cancel`) nothing has changed.
pub fn step_in_place(params: &[Params], states: &mut [f64], u: Inputs<'_>, dt: f64, parallel: bool, cancel: &Cancel) -> Result<()> {
    SCRATCH.with(|cell| {
        // A nested call on this thread (a rayon worker that stole another batch while
        // waiting) finds the scratch in use and takes a fresh buffer instead.
        let mut fresh = Vec::new();
        let mut guard = cell.try_borrow_mut();
        let next: &mut Vec<f64> = match guard.as_mut() {
            Ok(g) => g,
            Err(_) => &mut fresh,
        };
        // Reused across calls (no allocation per step once it has grown); released when a
        // much smaller batch follows a big one.
        if next.capacity() > 4 * states.len().max(STATE_DIM * CHUNK) {
            *next = Vec::new();
        }
        // Its contents are never read before each chunk's copy overwrites them.
        if next.len() != states.len() {
            next.clear();
            next.resize(states.len(), 0.0);
        }
        step_in_place_with(params, states, next, u, dt, parallel, cancel)
    })
}

/// [`step_in_place`] with the caller's scratch rows `next` (same length as `states`), for
/// callers that keep one per batch.
///
/// One pass, chunk by chunk (in parallel when `parallel`): a chunk's rows are first copied
/// into `next` (while they are in cache), then stepped from there back into `states`. Every
/// chunk makes its copy, even one that a raised `cancel` stops, so on any error `next` holds
/// every original row and is copied back: nothing has changed. (Stepping into `next` and
/// copying all of it back afterwards cost a second pass over both buffers, and, in
/// parallel, a second hand-off to the pool and a second wait for its slowest thread.)
pub fn step_in_place_with(
    params: &[Params],
    states: &mut [f64],
    next: &mut [f64],
    u: Inputs<'_>,
    dt: f64,
    parallel: bool,
    cancel: &Cancel,
) -> Result<()> {
    crate::error::check_positive("dt", dt)?;
    let n = count(states)?;
    u.check(n)?;
    check_params(params, n)?;
    check_out(next, n, STATE_DIM)?;
    let shared = (params.len() == 1).then(|| lanes::pack_params([&params[0]; LANES]));
    // `states` is `(N, 24)`: errors name the row, also for N = 1.
    let step = StepRows { params, u, dt, kernel: Some(Kernel::Auto), shared, batch: true };
    let rows = if parallel { chunk_rows(n) } else { CHUNK };
    let run = |c: usize, x: &mut [f64], old: &mut [f64]| -> Result<()> {
        old.copy_from_slice(x);
        cancel.check(0.0, c * rows)?;
        step.run(c * rows, old, x)
    };
    let len = STATE_DIM * rows;
    // The error, and how many leading rows' entries may have changed: all of them in
    // parallel (every chunk runs), up to the failing chunk's end when serial.
    let (result, changed) = if parallel {
        (crate::parallel::for_chunks2(states, len, next, len, run), states.len())
    } else {
        let first_err =
            states.chunks_mut(len).zip(next.chunks_mut(len)).enumerate().find_map(|(c, (x, old))| run(c, x, old).err().map(|e| (c, e)));
        let changed = first_err.as_ref().map_or(0, |(c, _)| ((c + 1) * len).min(states.len()));
        (first_err.map_or(Ok(()), |(_, e)| Err(e)), changed)
    };
    if result.is_err() {
        states[..changed].copy_from_slice(&next[..changed]);
    }
    result
}

thread_local! {
    /// The scratch rows of [`step_in_place`], per calling thread.
    static SCRATCH: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

#[cfg(test)]
mod tests {
    //! A batch equals the single-system path bit for bit, serial or parallel.
    use super::*;
    use crate::math::rot_x;

    /// Errors name the system whenever the caller's argument was a batch, also of one
    /// (`Some(true)`), never for one `(24,)` state (`Some(false)`); `None` names it for N > 1.
    /// The in-place step always has `(N, 24)` rows.
    #[test]
    fn errors_name_the_row_of_a_batch_of_one() {
        use crate::cancel::NEVER;
        let p = Params::paper();
        let mut bad = TautState::paper_initial().to_array().to_vec();
        bad[8] = 2.0;
        let two = [TautState::paper_initial().to_array().to_vec(), bad.clone()].concat();
        let u = Inputs { thrust: &[5.0], moment: &[0.0; 3] };
        let unit = "q (state[6:9]) must be a unit vector";
        for (states, batch, want) in [
            (&bad, Some(true), format!("states[0]: {unit}")),
            (&bad, Some(false), unit.to_string()),
            (&bad, None, unit.to_string()),
            (&two, None, format!("states[1]: {unit}")),
            (&two, Some(true), format!("states[1]: {unit}")),
        ] {
            let mut out = vec![0.0; states.len()];
            let mut t = vec![0.0; states.len() / STATE_DIM];
            let errs = [
                derivative_many_as(&p, states, batch, u, &mut out, false, &NEVER).unwrap_err(),
                step_many_as(&p, states, batch, u, 1e-3, &mut out, false, &NEVER).unwrap_err(),
                tension_many_as(&p, states, batch, u, &mut t, &NEVER).unwrap_err(),
            ];
            for e in errs {
                assert!(e.to_string().starts_with(&want), "{batch:?}: {e}");
            }
        }
        let mut one = bad.clone();
        let e = step_in_place(std::slice::from_ref(&p), &mut one, u, 1e-3, false, &NEVER).unwrap_err().to_string();
        assert!(e.starts_with(&format!("states[0]: {unit}")), "{e}");
        assert_eq!(one, bad);
    }

    #[test]
    fn batch_step_is_bit_identical_to_single_steps_in_any_mode() {
        let p = Params::paper();
        let n = 300;
        let mut states = vec![0.0; n * STATE_DIM];
        let mut thrust = vec![0.0; n];
        for i in 0..n {
            let mut s = TautState::paper_initial();
            s.rot = rot_x(0.01 * i as f64);
            s.big_omega = Vector3::new(0.1, -0.02 * i as f64, 0.3);
            s.write_to(&mut states[i * STATE_DIM..]);
            thrust[i] = 5.0 + 0.01 * i as f64;
        }
        let moment = [1e-3, -2e-3, 0.0];
        let u = Inputs { thrust: &thrust, moment: &moment };
        let mut a = vec![0.0; n * STATE_DIM];
        let mut b = vec![0.0; n * STATE_DIM];
        step_many(&p, &states, u, 1e-3, &mut a, false, &crate::cancel::NEVER).unwrap();
        step_many(&p, &states, u, 1e-3, &mut b, true, &crate::cancel::NEVER).unwrap();
        assert_eq!(a, b);
        let one = step_taut(&p, &TautState::from_array(&states[7 * 24..]), thrust[7], &Vector3::new(1e-3, -2e-3, 0.0), 1e-3);
        assert_eq!(&a[7 * 24..8 * 24], &one.to_array()[..]);
    }

    /// The bit patterns (so that `-0.0` and `0.0` differ).
    fn bits(x: &[f64]) -> Vec<u64> {
        x.iter().map(|x| x.to_bits()).collect()
    }

    /// Random parameters: masses, inertia (a rotated diagonal, so off-diagonal entries too),
    /// cable length, gravity; the offset zero, paper-sized or large (10 m: far beyond a real
    /// vehicle, where the `ρ` terms dominate the tension).
    fn random_params(rng: &mut impl rand::Rng) -> Params {
        let d = Vector3::new(rng.random_range(1e-3..1e-2), rng.random_range(1e-3..1e-2), rng.random_range(1e-3..2e-2));
        let r = crate::math::rot_z(rng.random_range(0.0..6.3)) * rot_x(rng.random_range(0.0..3.0));
        let inertia = r * nalgebra::Matrix3::from_diagonal(&d) * r.transpose();
        let inertia = (inertia + inertia.transpose()) * 0.5;
        let offset = match rng.random_range(0..3) {
            0 => Vector3::zeros(),
            1 => Vector3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)),
            _ => Vector3::new(rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0)),
        };
        let (mq, ml, l, g) =
            (rng.random_range(0.1..3.0), rng.random_range(0.01..1.0), rng.random_range(0.2..3.0), rng.random_range(1.0..20.0));
        Params::new(mq, ml, inertia, l, offset, g).unwrap()
    }

    /// A random taut state on the manifold (spins up to 20 rad/s).
    fn random_state(rng: &mut impl rand::Rng) -> TautState {
        let mut v = || Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let q = (v() + Vector3::new(0.0, 0.0, -1.5)).normalize();
        let w = v() * 5.0;
        let rot = nalgebra::Rotation3::new(v() * 2.0).into_inner();
        TautState { x_l: v() * 10.0, v_l: v() * 3.0, q, omega: w - q * q.dot(&w), rot, big_omega: v() * 20.0 }
    }

    /// The lane path gives the scalar path's bits (not a bound: the same IEEE operations in
    /// the same order, see `lane_kernel.rs`), in both builds of the kernel (AVX2 where the
    /// CPU has it, and portable), for N from 1 to 67 (remainders 0-3 after the lane
    /// groups, and a second chunk), per-system or shared parameters and inputs, serial or
    /// parallel; and equals `step_taut` / `taut_derivative` called on each system.
    #[test]
    fn lanes_are_bit_identical_to_the_scalar_path_on_random_systems() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(15);
        for trial in 0..120 {
            let n = if trial < 8 { 1 + trial } else { rng.random_range(1..70) };
            let per_system = trial % 2 == 0;
            let params: Vec<Params> = (0..if per_system { n } else { 1 }).map(|_| random_params(&mut rng)).collect();
            let mut states = vec![0.0; n * STATE_DIM];
            for i in 0..n {
                random_state(&mut rng).write_to(&mut states[i * STATE_DIM..]);
            }
            let thrust: Vec<f64> = (0..if trial % 3 == 0 { 1 } else { n }).map(|_| rng.random_range(0.0..40.0)).collect();
            let moment: Vec<f64> = (0..if trial % 5 == 0 { 3 } else { 3 * n }).map(|_| rng.random_range(-0.5..0.5)).collect();
            let u = Inputs { thrust: &thrust, moment: &moment };
            let dt = [1e-4, 1e-3, 1e-2][trial % 3];
            let mut scalar = vec![0.0; n * STATE_DIM];
            let mut lanes = vec![0.0; n * STATE_DIM];
            let mut portable = vec![0.0; n * STATE_DIM];
            let never = &crate::cancel::NEVER;
            step_many_params_lanes(&params, &states, u, dt, &mut scalar, false, false, never).unwrap();
            step_many_params_lanes(&params, &states, u, dt, &mut lanes, trial % 4 == 1, true, never).unwrap();
            // The portable build of the kernel too (on a CPU with AVX2, `lanes` ran the other).
            step_many_params_kernel(&params, &states, u, dt, &mut portable, trial % 4 == 3, Some(Kernel::Portable), never).unwrap();
            for i in 0..n {
                let p = &params[if per_system { i } else { 0 }];
                let (f, m) = u.get(i);
                let s = TautState::from_array(&states[i * STATE_DIM..]);
                let one = step_taut(p, &s, f, &m, dt).to_array();
                let row = i * STATE_DIM..(i + 1) * STATE_DIM;
                assert_eq!(bits(&lanes[row.clone()]), bits(&one), "trial {trial}, system {i} of {n}");
                assert_eq!(bits(&portable[row.clone()]), bits(&one), "portable: trial {trial}, system {i} of {n}");
                assert_eq!(bits(&scalar[row]), bits(&one), "trial {trial}, system {i} of {n}");
            }
            if !per_system {
                let mut d = vec![0.0; n * STATE_DIM];
                derivative_many(&params[0], &states, u, &mut d, trial % 4 == 1, never).unwrap();
                for i in 0..n {
                    let (f, m) = u.get(i);
                    let one = taut_derivative(&params[0], &TautState::from_array(&states[i * STATE_DIM..]), f, &m).0.to_array();
                    assert_eq!(bits(&d[i * STATE_DIM..(i + 1) * STATE_DIM]), bits(&one), "trial {trial}, system {i} of {n}");
                }
            }
        }
    }

    /// In a lane group, a bad row, an overflowing system and a rotation the Newton–Schulz
    /// iterations cannot reach fall back to the scalar path: the same error (the
    /// lowest-index one) and the same bits as one system at a time.
    #[test]
    fn lane_groups_fall_back_per_system_with_the_scalar_errors() {
        let p = Params::paper();
        let n = 9;
        let mut states: Vec<f64> = (0..n).flat_map(|_| TautState::paper_initial().to_array()).collect();
        // System 2: a spin so fast that one long step leaves the Newton–Schulz range (SVD).
        states[2 * STATE_DIM + 21] = 300.0;
        let u = Inputs { thrust: &[5.0], moment: &[0.0; 3] };
        let (mut a, mut b) = (vec![0.0; n * STATE_DIM], vec![0.0; n * STATE_DIM]);
        let never = &crate::cancel::NEVER;
        step_many_params_lanes(&[p], &states, u, 0.1, &mut a, false, false, never).unwrap();
        step_many_params_lanes(&[p], &states, u, 0.1, &mut b, false, true, never).unwrap();
        assert_eq!(bits(&a), bits(&b));
        // System 5 off the manifold, system 6 overflowing: both paths report system 5 first,
        // then (with 5 fixed) system 6.
        let q_x = states[5 * STATE_DIM + 6];
        states[5 * STATE_DIM + 6] = 2.0;
        states[6 * STATE_DIM + 21] = 1e200; // Ω × JΩ overflows
        for lanes in [false, true] {
            let e = step_many_params_lanes(&[p], &states, u, 1e-3, &mut a, false, lanes, never).unwrap_err();
            assert!(e.to_string().starts_with("states[5]: q"), "{e}");
        }
        states[5 * STATE_DIM + 6] = q_x;
        let msgs: Vec<String> = [false, true]
            .map(|lanes| step_many_params_lanes(&[p], &states, u, 1e-3, &mut a, true, lanes, never).unwrap_err().to_string())
            .into();
        assert_eq!(msgs[0], msgs[1]);
        assert!(msgs[0].contains("system 6"), "{}", msgs[0]);
    }

    /// The lane kernel's own manifold check passes a group exactly when the scalar check
    /// passes each row: rows just inside and just outside `MANIFOLD_TOL` in `|q|`, `ω·q`
    /// and `RᵀR − I`, and a reflection, alone in a group of good rows, give the scalar
    /// path's result or error in both kernel builds.
    #[test]
    fn the_lane_manifold_check_accepts_exactly_the_scalar_paths_rows() {
        let p = Params::paper();
        let good = TautState::paper_initial();
        let t = MANIFOLD_TOL;
        let mut cases: Vec<TautState> = Vec::new();
        for f in [0.5, 0.99, 1.01, 2.0] {
            let mut s = good;
            s.q *= 1.0 + f * t; // |q| − 1 on either side of the tolerance
            cases.push(s);
            let mut s = good;
            s.omega = Vector3::new(0.0, 3.0, -2.0) + s.q * (f * t * 3.0); // ω·q ≈ f·tol·|ω|·… near the bound
            cases.push(s);
            let mut s = good;
            s.rot[(0, 0)] *= 1.0 + 0.5 * f * t; // (RᵀR − I)₀₀ ≈ f·tol
            cases.push(s);
        }
        let mut s = good;
        s.rot.set_column(0, &-s.rot.column(0)); // orthogonal, det −1
        cases.push(s);
        let u = Inputs { thrust: &[5.0], moment: &[1e-3, 0.0, 0.0] };
        let never = &crate::cancel::NEVER;
        let mut refused = 0;
        for (c, bad) in cases.iter().enumerate() {
            let mut states: Vec<f64> = (0..8).flat_map(|_| good.to_array()).collect();
            bad.write_to(&mut states[5 * STATE_DIM..]);
            let mut want = vec![0.0; states.len()];
            let expect = step_many_params_kernel(&[p], &states, u, 1e-3, &mut want, false, None, never).map_err(|e| e.to_string());
            refused += usize::from(expect.is_err());
            for kernel in [Kernel::Auto, Kernel::Portable] {
                let mut got = vec![0.0; states.len()];
                let r = step_many_params_kernel(&[p], &states, u, 1e-3, &mut got, false, Some(kernel), never).map_err(|e| e.to_string());
                assert_eq!(r, expect, "case {c}, {kernel:?}");
                if r.is_ok() {
                    assert_eq!(bits(&got), bits(&want), "case {c}, {kernel:?}");
                }
            }
        }
        // Both sides of each bound were exercised: inside f = 0.5, 0.99 (and 1.01 for ω·q,
        // whose bound is tol·|ω| ≈ 3.6 tol); outside the rest and the reflection.
        assert_eq!(refused, 6, "{refused} of {} cases refused", cases.len());
    }

    /// Stepping in place gives `step_many`'s bits and errors, serial or parallel, and on an
    /// error (a bad row in a later chunk, an overflowing row, a raised cancel) leaves every
    /// row as it was: the rows already stepped are restored from their copies.
    #[test]
    fn in_place_steps_equal_step_many_and_change_nothing_on_error() {
        let p = [Params::paper()];
        let n = 1000;
        let mut x = vec![0.0; n * STATE_DIM];
        for i in 0..n {
            let mut s = TautState::paper_initial();
            s.rot = rot_x(1e-3 * i as f64);
            s.big_omega = Vector3::new(0.1, -0.02, 1e-3 * i as f64);
            s.write_to(&mut x[i * STATE_DIM..]);
        }
        let thrust: Vec<f64> = (0..n).map(|i| 5.0 + 1e-3 * i as f64).collect();
        let u = Inputs { thrust: &thrust, moment: &[1e-3, 0.0, -1e-3] };
        let never = &crate::cancel::NEVER;
        let mut want = vec![0.0; x.len()];
        step_many(&p[0], &x, u, 1e-3, &mut want, false, never).unwrap();
        let stop = Cancel::new();
        stop.cancel();
        for parallel in [false, true] {
            let (mut y, mut next) = (x.clone(), vec![0.0; x.len()]);
            step_in_place_with(&p, &mut y, &mut next, u, 1e-3, parallel, never).unwrap();
            assert_eq!(bits(&y), bits(&want), "parallel {parallel}");
            let mut y = x.clone();
            step_in_place(&p, &mut y, u, 1e-3, parallel, never).unwrap();
            assert_eq!(bits(&y), bits(&want), "parallel {parallel}");
            // Row 700 off the manifold, row 900 overflowing: the first is reported (as by
            // step_many), nothing changed; then, with 700 fixed, the overflow.
            let mut bad = x.clone();
            bad[700 * STATE_DIM + 6] = 2.0;
            bad[900 * STATE_DIM + 21] = 1e200;
            for _ in 0..2 {
                let mut out = vec![0.0; x.len()];
                let expect = step_many(&p[0], &bad, u, 1e-3, &mut out, parallel, never).unwrap_err().to_string();
                let mut y = bad.clone();
                let e = step_in_place_with(&p, &mut y, &mut next, u, 1e-3, parallel, never).unwrap_err();
                assert_eq!(e.to_string(), expect);
                assert_eq!(bits(&y), bits(&bad), "parallel {parallel}: {e}");
                bad[700 * STATE_DIM + 6] = x[700 * STATE_DIM + 6];
            }
            let mut y = x.clone();
            let e = step_in_place_with(&p, &mut y, &mut next, u, 1e-3, parallel, &stop).unwrap_err();
            assert!(matches!(e, Error::Interrupted { .. }), "{e}");
            assert_eq!(bits(&y), bits(&x));
        }
    }

    /// The team path (issue 15 goal 6: `run_batch` from outside any pool, the caller and
    /// the team's helpers sharing the chunks) from 6 threads at once, 2, 3 or 8 threads
    /// each, many calls: every in-place step has the serial bits, and a bad row gives the
    /// serial error and leaves the batch as it was. Calls that find the team taken run on
    /// the pool, with the same bits.
    #[test]
    fn the_team_path_from_many_threads_gives_the_serial_bits_and_errors() {
        let p = [Params::paper()];
        let n = 300;
        let x: Vec<f64> = (0..n)
            .flat_map(|i| {
                let mut s = TautState::paper_initial();
                s.rot = rot_x(1e-3 * i as f64);
                s.to_array()
            })
            .collect();
        let u = Inputs { thrust: &[5.7], moment: &[1e-3, 0.0, -1e-3] };
        let never = &crate::cancel::NEVER;
        let (mut want, mut next) = (x.clone(), vec![0.0; x.len()]);
        step_in_place_with(&p, &mut want, &mut next, u, 1e-3, false, never).unwrap();
        let mut bad = x.clone();
        bad[123 * STATE_DIM + 6] = 2.0;
        let expect = step_many(&p[0], &bad, u, 1e-3, &mut next, false, never).unwrap_err().to_string();
        std::thread::scope(|s| {
            for t in 0..6 {
                let (x, want, bad, expect) = (&x, &want, &bad, &expect);
                s.spawn(move || {
                    let (mut y, mut next) = (x.clone(), vec![0.0; x.len()]);
                    for it in 0..60 {
                        let k = [2, 3, 8][(t + it) % 3];
                        y.copy_from_slice(x);
                        crate::parallel::run_batch(Some(k), true, |par| step_in_place_with(&p, &mut y, &mut next, u, 1e-3, par, never))
                            .unwrap()
                            .unwrap();
                        assert_eq!(bits(&y), bits(want), "thread {t}, call {it}");
                        y.copy_from_slice(bad);
                        let e =
                            crate::parallel::run_batch(Some(k), true, |par| step_in_place_with(&p, &mut y, &mut next, u, 1e-3, par, never));
                        assert_eq!(e.unwrap().unwrap_err().to_string(), *expect);
                        assert_eq!(bits(&y), bits(bad));
                    }
                });
            }
        });
    }

    /// A batch started inside a row of a team call (nested: it finds the team taken and
    /// runs on the pool) gives the serial bits; a panic in a row reaches the caller, and the
    /// team's next calls work and give the serial bits.
    #[test]
    fn nested_calls_and_a_panicking_row_leave_the_team_working() {
        let p = Params::paper();
        let n = 400;
        let x: Vec<f64> = (0..n).flat_map(|_| TautState::paper_initial().to_array()).collect();
        let u = Inputs { thrust: &[5.0], moment: &[0.0, 1e-3, 0.0] };
        let never = &crate::cancel::NEVER;
        let mut want = vec![0.0; x.len()];
        step_many(&p, &x, u, 1e-3, &mut want, false, never).unwrap();
        // 8 outer chunks, each stepping the whole batch itself (nested), in parallel.
        let mut outs = vec![0.0; 8 * x.len()];
        crate::parallel::run_batch(Some(2), true, |_| {
            crate::parallel::for_chunks(&mut outs, x.len(), |_, out| step_many(&p, &x, u, 1e-3, out, true, never))
        })
        .unwrap()
        .unwrap();
        for out in outs.chunks(x.len()) {
            assert_eq!(bits(out), bits(&want));
        }
        let mut rows = vec![0.0; 64];
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            crate::parallel::run_batch(Some(2), true, |_| {
                crate::parallel::for_chunks(&mut rows, 1, |c, _| {
                    assert!(c != 40, "row 40 panics");
                    Ok(())
                })
            })
        }));
        assert!(r.is_err());
        for _ in 0..50 {
            let mut out = vec![0.0; x.len()];
            crate::parallel::run_batch(Some(2), true, |par| step_many(&p, &x, u, 1e-3, &mut out, par, never)).unwrap().unwrap();
            assert_eq!(bits(&out), bits(&want));
        }
    }

    #[test]
    fn the_first_bad_system_is_reported() {
        let p = Params::paper();
        let mut states: Vec<f64> = (0..3).flat_map(|_| TautState::paper_initial().to_array()).collect();
        states[24 + 6] = 2.0; // q of system 1 not unit
        states[48 + 6] = 3.0;
        let mut out = vec![0.0; 72];
        let e =
            step_many(&p, &states, Inputs { thrust: &[5.0], moment: &[0.0; 3] }, 1e-3, &mut out, true, &crate::cancel::NEVER).unwrap_err();
        assert!(e.to_string().starts_with("states[1]: q"), "{e}");
    }
}

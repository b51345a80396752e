//! `simulate_many` straight into the stacked `(N, M, width)` buffers that Python receives
//! (issue 15 items 2 and 6): the systems run in groups on the thread pool, each worker
//! reuses one [`SimRecord`] for all its systems (its pages are touched once, not per
//! system) and copies each finished run into its rows while they are in cache. The output
//! buffers are allocated zeroed (the kernel's lazily zeroed pages), so their first touch
//! happens in the workers, in parallel, and nothing is stacked serially afterwards.
//!
//! The results are bit-identical to [`crate::sim::simulate_many`] followed by
//! [`crate::stack::stack_records`] (and to single runs), whatever the thread count.

use crate::cancel::Cancel;
use crate::control::Controller;
use crate::diagnostics::DIAGNOSTIC_FIELDS;
use crate::dynamics::hybrid::{Event, HybridState};
use crate::error::{Error, Result};
use crate::params::Params;
use crate::sim::{run_into, SimOptions, SimRecord, TensionStats, ThrustStats, FINAL_WINDOW};
use crate::stack::{Column, Stacked, RECORD_FIELDS};
use rayon::prelude::*;

/// Work items per pool thread: enough for the load to balance when runs end early.
const GROUPS_PER_THREAD: usize = 8;

/// What one run leaves besides its samples.
struct Tally {
    len: usize,
    final_error: (f64, f64),
    failure: Option<Error>,
    events: Vec<Event>,
    thrust_stats: ThrustStats,
    tension_stats: TensionStats,
    saturation: (usize, Option<f64>),
    rotor_stats: Option<crate::vehicle::RotorStats>,
}

/// The float columns of the output in order, `(name, width)`: the record's fields after `t`
/// (without `mode`), the rotor thrusts (width 0 without rotors), the diagnostics (when on).
fn float_columns(rotors: usize, diagnostics: bool) -> Vec<(&'static str, usize)> {
    let mut cols: Vec<(&'static str, usize)> = RECORD_FIELDS[1..RECORD_FIELDS.len() - 1].to_vec();
    cols.push(("rotor_thrust", rotors));
    if diagnostics {
        cols.extend(DIAGNOSTIC_FIELDS);
    }
    cols
}

/// Column `c` of [`float_columns`] in `rec`.
fn source(rec: &SimRecord, c: usize) -> &[f64] {
    const RECORD: usize = RECORD_FIELDS.len() - 2;
    match c {
        c if c < RECORD => match rec.column(RECORD_FIELDS[1 + c].0) {
            Some(Column::F64(v)) => v,
            _ => unreachable!("RECORD_FIELDS[1..7] are float fields"),
        },
        RECORD => &rec.rotor_thrust,
        c => rec.diagnostics.as_ref().map_or(&[], |d| &d.columns[c - RECORD - 1]),
    }
}

/// Samples of a run of `steps` steps that reaches its end: every `record_every`-th step and
/// the last; their times as the run computes them.
fn sample_times(steps: usize, opts: &SimOptions) -> Vec<f64> {
    (0..=steps)
        .filter(|k| k % opts.record_every == 0 || *k == steps)
        .map(|k| if k == steps { opts.duration } else { k as f64 * opts.dt })
        .collect()
}

/// A zeroed buffer of `len` entries, checked against the 4 GiB cap (calloc: its pages are
/// zeroed by the kernel at their first touch, in the worker that writes them; huge pages
/// when it is big, [`crate::alloc::advise_huge`]).
fn zeroed<T: bytemuck::Zeroable>(len: usize) -> Result<Vec<T>> {
    let field = "runs*duration/(dt*record_every)";
    crate::alloc::check_buffer(field, len, std::mem::size_of::<T>())?;
    let mut v = bytemuck::allocation::try_zeroed_vec(len).map_err(|()| Error::TooBig {
        field: field.to_string(),
        bytes: (len * std::mem::size_of::<T>()) as u128,
        detail: "the allocation failed: not enough memory".to_string(),
    })?;
    crate::alloc::advise_huge(&mut v);
    Ok(v)
}

/// One run's samples into its rows (`m` samples each) of `cols` / `mode`, NaN (mode 0)
/// after its last sample.
fn write_rows(rec: &SimRecord, j: usize, m: usize, widths: &[(&str, usize)], cols: &mut [&mut [f64]], mode: &mut [u8]) {
    for (c, (dst, (_, w))) in cols.iter_mut().zip(widths).enumerate() {
        let row = &mut dst[j * m * w..(j + 1) * m * w];
        let src = source(rec, c);
        let k = src.len().min(row.len());
        row[..k].copy_from_slice(&src[..k]);
        row[k..].fill(f64::NAN);
    }
    mode[j * m..j * m + rec.len()].copy_from_slice(&rec.mode);
}

/// Runs `N` closed loops in parallel, each exactly as [`crate::sim::simulate_from`] would,
/// and returns them stacked as [`crate::stack::stack_records`] would (with the diagnostics
/// when [`SimOptions::diagnostics`] is on). Arguments as [`crate::sim::simulate_many`].
pub fn simulate_many_stacked<C: Controller + Clone + Send + Sync>(
    plants: &[Params],
    ctrls: &[C],
    x0: &[HybridState],
    opts: &SimOptions,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<Stacked> {
    let (n, steps) = crate::sim::check_many(plants.len(), ctrls.len(), x0, opts)?;
    let t = sample_times(steps, opts);
    let m = t.len();
    let rotors = opts.vehicle.rotors.map_or(0, |r| r.count());
    let widths = float_columns(rotors, opts.diagnostics);
    let mut bufs = widths.iter().map(|(_, w)| zeroed::<f64>(n * m * w)).collect::<Result<Vec<_>>>()?;
    let mut mode = zeroed::<u8>(n * m)?;
    let tallies = crate::parallel::with_threads(threads, || {
        let group = n.div_ceil(GROUPS_PER_THREAD * rayon::current_num_threads()).max(1);
        let proto = (ctrls.len() == 1).then(|| {
            let mut c = ctrls[0].clone();
            c.prepare(0.0, opts.dt, steps, cancel);
            c
        });
        // Each group's chunk of every column (an empty slice for a column of width 0).
        let mut chunks: Vec<_> = bufs.iter_mut().zip(&widths).map(|(b, (_, w))| b.chunks_mut((group * m * w).max(1))).collect();
        let groups: Vec<(usize, Vec<&mut [f64]>, &mut [u8])> = mode
            .chunks_mut(group * m)
            .enumerate()
            .map(|(g, md)| (g * group, chunks.iter_mut().map(|c| c.next().unwrap_or_default()).collect(), md))
            .collect();
        groups
            .into_par_iter()
            .map_init(SimRecord::default, |rec, (first, mut cols, md)| {
                (0..md.len() / m)
                    .map(|j| {
                        let i = first + j;
                        let mut c = proto.as_ref().unwrap_or_else(|| &ctrls[i]).clone();
                        let p = &plants[if plants.len() == 1 { 0 } else { i }];
                        let x = &x0[if x0.len() == 1 { 0 } else { i }];
                        let o = SimOptions { vehicle: opts.vehicle.for_system(i), ..*opts };
                        let failure = run_into(p, &mut c, x, &o, cancel, rec).err();
                        write_rows(rec, j, m, &widths, &mut cols, md);
                        Tally {
                            len: rec.len(),
                            final_error: if failure.is_none() { rec.final_error(FINAL_WINDOW) } else { (f64::NAN, f64::NAN) },
                            failure,
                            events: std::mem::take(&mut rec.events),
                            thrust_stats: rec.thrust_stats,
                            tension_stats: rec.tension_stats,
                            saturation: (rec.saturated_steps, rec.first_saturation),
                            rotor_stats: rec.rotor_stats,
                        }
                    })
                    .collect::<Vec<_>>()
            })
            .flatten()
            .collect::<Vec<Tally>>()
    })?;
    assemble(tallies, t, bufs, mode, &widths, m)
}

/// The [`Stacked`] result from the runs' tallies and rows (`m` samples each), cut to the
/// longest run when every run stopped early.
fn assemble(
    tallies: Vec<Tally>,
    mut t: Vec<f64>,
    mut bufs: Vec<Vec<f64>>,
    mut mode: Vec<u8>,
    widths: &[(&'static str, usize)],
    m: usize,
) -> Result<Stacked> {
    if let Some(e) = tallies.iter().find_map(|r| r.failure.as_ref().filter(|e| matches!(e, Error::TooBig { .. }))) {
        return Err(e.clone());
    }
    let n = tallies.len();
    let longest = tallies.iter().map(|r| r.len).max().unwrap_or(0);
    if longest < m {
        for (b, (_, w)) in bufs.iter_mut().zip(widths) {
            *b = (0..n).flat_map(|i| b[i * m * w..(i * m + longest) * w].iter().copied()).collect();
        }
        mode = (0..n).flat_map(|i| mode[i * m..i * m + longest].iter().copied()).collect();
        t.truncate(longest);
    }
    let mut out = Stacked {
        runs: n,
        samples: longest,
        t,
        columns: Vec::new(),
        events: Vec::with_capacity(n),
        final_error: Vec::with_capacity(n),
        final_error_std: Vec::with_capacity(n),
        diverged: Vec::with_capacity(n),
        diverged_time: Vec::with_capacity(n),
        messages: Vec::with_capacity(n),
        thrust_stats: Vec::with_capacity(n),
        tension_stats: Vec::with_capacity(n),
        saturation: Vec::with_capacity(n),
        rotor_count: widths[RECORD_FIELDS.len() - 2].1,
        rotor_thrust: Vec::new(),
        rotor_stats: Vec::with_capacity(n),
        diagnostics: Vec::new(),
    };
    for r in tallies {
        out.final_error.push(r.final_error.0);
        out.final_error_std.push(r.final_error.1);
        out.diverged.push(r.failure.is_some());
        out.diverged_time.push(match &r.failure {
            Some(Error::Diverged { time, .. } | Error::Interrupted { time, .. }) => *time,
            _ => f64::NAN,
        });
        out.messages.push(r.failure.map(|e| e.to_string()));
        out.events.push(r.events);
        out.thrust_stats.push(r.thrust_stats);
        out.tension_stats.push(r.tension_stats);
        out.saturation.push(r.saturation);
        out.rotor_stats.push(r.rotor_stats);
    }
    for (c, (b, (name, w))) in bufs.into_iter().zip(widths).enumerate() {
        match c {
            c if c < RECORD_FIELDS.len() - 2 => out.columns.push((*name, *w, Column::F64(b))),
            c if c == RECORD_FIELDS.len() - 2 => out.rotor_thrust = if *w > 0 { b } else { Vec::new() },
            _ => out.diagnostics.push((*name, *w, b)),
        }
    }
    out.columns.push(("mode", 1, Column::U8(mode)));
    Ok(out)
}

#[cfg(test)]
mod tests {
    //! The stacked run equals `sim::simulate_many` + `stack_records` bit for bit, on 1 and
    //! 2 threads, with runs that stop early and with diagnostics.
    use super::*;
    use crate::cancel::NEVER;
    use crate::control::{AnyController, Gains, GeometricController};
    use crate::trajectory::Circle;
    use std::sync::Arc;

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn same(a: &Stacked, b: &Stacked) {
        assert_eq!((a.runs, a.samples), (b.runs, b.samples));
        assert_eq!(bits(&a.t), bits(&b.t));
        for ((na, wa, ca), (nb, wb, cb)) in a.columns.iter().zip(&b.columns) {
            assert_eq!((na, wa), (nb, wb));
            match (ca, cb) {
                (Column::F64(x), Column::F64(y)) => assert_eq!(bits(x), bits(y), "{na}"),
                (Column::U8(x), Column::U8(y)) => assert_eq!(x, y, "{na}"),
                _ => panic!("column kinds differ for {na}"),
            }
        }
        assert_eq!(bits(&a.final_error), bits(&b.final_error));
        assert_eq!(bits(&a.final_error_std), bits(&b.final_error_std));
        assert_eq!(a.diverged, b.diverged);
        assert_eq!(bits(&a.diverged_time), bits(&b.diverged_time));
        assert_eq!(a.messages, b.messages);
        assert_eq!((&a.thrust_stats, &a.tension_stats, &a.saturation), (&b.thrust_stats, &b.tension_stats, &b.saturation));
        assert_eq!(a.events, b.events);
    }

    fn systems(n: usize) -> (Vec<Params>, Vec<AnyController>, Vec<HybridState>) {
        let p = Params::paper();
        let traj: Arc<dyn crate::trajectory::Trajectory> = Arc::new(Circle::new(3.0, 0.3));
        let c = AnyController::Geometric(GeometricController::paper(p, traj, Gains::default()).unwrap());
        let x = crate::state::TautState::paper_initial();
        // A few initial states flung out at 300 m/s (these runs leave a small envelope early).
        let x0 = (0..n)
            .map(|i| {
                let mut s = x;
                s.x_l.x += 0.01 * i as f64;
                s.v_l.x += if i % 3 == 2 { 300.0 } else { 0.0 };
                HybridState::Taut(s)
            })
            .collect();
        (vec![p], vec![c], x0)
    }

    #[test]
    fn stacked_equals_runs_then_stack_for_any_threads() {
        let (p, c, x0) = systems(7);
        for (diagnostics, envelope) in [(false, 1e4), (true, 20.0)] {
            let opts = SimOptions { duration: 0.3, record_every: 7, envelope, diagnostics, ..Default::default() };
            let old = crate::stack::stack_records(crate::sim::simulate_many(&p, &c, &x0, &opts, Some(1), &NEVER).unwrap()).unwrap();
            for threads in [1, 2] {
                let new = simulate_many_stacked(&p, &c, &x0, &opts, Some(threads), &NEVER).unwrap();
                same(&old, &new);
                // The far-off systems diverge (with the small envelope), the others run to the end.
                let expected: Vec<bool> = (0..7).map(|i| envelope < 1e4 && i % 3 == 2).collect();
                assert_eq!(new.diverged, expected, "{:?}", new.messages);
                assert_eq!(new.diagnostics.is_empty(), !diagnostics);
                // The diagnostics rows are the single runs' (NaN after a run's end).
                for (k, (name, w, col)) in new.diagnostics.iter().enumerate() {
                    for (i, x) in x0.iter().enumerate() {
                        let single = crate::sim::simulate_from(&p[0], &mut c[0].clone(), x, &opts).unwrap_or_else(|f| f.record);
                        let d = single.diagnostics.as_ref().unwrap();
                        let row = &col[i * new.samples * w..(i + 1) * new.samples * w];
                        assert_eq!(bits(&row[..d.columns[k].len()]), bits(&d.columns[k]), "{name}");
                        assert!(row[d.columns[k].len()..].iter().all(|v| v.is_nan()));
                    }
                }
            }
        }
    }
}

//! Criterion benches of the batch paths: `batch::step_many_params_lanes` (one RK4 step of
//! N systems) on lanes of 4 (the AVX2 kernel where the CPU has it) and one system at a time, at N = 1000 and 10 000, on one and two
//! threads (each pool built once, as `with_threads` caches them; every iteration inside it),
//! and `sim::simulate_many`. Run: `cargo bench --bench batch`. The lane and scalar modes give
//! the same bits (`batch.rs` tests); on a loaded machine compare their instruction counts
//! instead (`examples/batch_count.rs` under callgrind).
//! Also `many::simulate_many_stacked` (what Python's `simulate_many` runs), and
//! `batch_step_inplace_N`: what Python's `Batch.step` runs natively, each iteration one call
//! from outside the pool (`parallel::run_batch` of `batch::step_in_place_with`: threads=1 on
//! the calling thread, threads=2 on the caller and the team's helper, `parallel::team`), so
//! that it pays what Python pays; next to it `threads_2_pool_from_outside`, the same call
//! handed to a 2-thread rayon pool (the path before the team, and what a call that finds the
//! team taken runs). `batch_step_N/lanes_team_2`: `step_many_params_lanes` from outside any
//! pool through `run_batch(Some(2))` (the team), next to `lanes_threads_2` (inside the pool).
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use offsetquad::batch::{step_in_place_with, step_many_params_lanes, with_threads, Inputs};
use offsetquad::cancel::NEVER;
use offsetquad::control::Controller;
use offsetquad::control::{Gains, GeometricController};
use offsetquad::dynamics::hybrid::HybridState;
use offsetquad::sim::{simulate_many, SimOptions};
use offsetquad::test_support::bench_states as states;
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{Params, TautState, STATE_DIM};
use std::hint::black_box;
use std::sync::Arc;

fn bench_step(c: &mut Criterion) {
    let params = vec![Params::paper()];
    let moment = [1e-3, -2e-3, 0.0];
    for n in [1000usize, 10_000] {
        let x = states(n);
        let thrust: Vec<f64> = (0..n).map(|i| 5.7 + 1e-5 * i as f64).collect();
        let mut out = vec![0.0; n * STATE_DIM];
        let mut g = c.benchmark_group(format!("batch_step_{n}"));
        g.throughput(Throughput::Elements(n as u64));
        for (mode, lanes) in [("scalar", false), ("lanes", true)] {
            let mut step = |parallel: bool| {
                let u = Inputs { thrust: &thrust, moment: &moment };
                step_many_params_lanes(&params, black_box(&x), u, 1e-3, &mut out, parallel, lanes, &NEVER).unwrap()
            };
            g.bench_function(format!("{mode}_serial"), |b| b.iter(|| step(false)));
            for k in [1usize, 2] {
                g.bench_function(format!("{mode}_threads_{k}"), |b| with_threads(Some(k), || b.iter(|| step(true))).unwrap());
            }
            if lanes {
                g.bench_function("lanes_team_2", |b| b.iter(|| offsetquad::parallel::run_batch(Some(2), true, &mut step).unwrap()));
            }
        }
        g.finish();
        // Python's Batch.step: in place, from outside the pool (the states reset each
        // iteration, a copy that the serial and threaded rows both pay).
        let mut g = c.benchmark_group(format!("batch_step_inplace_{n}"));
        g.throughput(Throughput::Elements(n as u64));
        let (mut y, mut next) = (x.clone(), vec![0.0; n * STATE_DIM]);
        for k in [1usize, 2] {
            g.bench_function(format!("threads_{k}_from_outside"), |b| {
                b.iter(|| {
                    y.copy_from_slice(&x);
                    let u = Inputs { thrust: &thrust, moment: &moment };
                    let step = |par| step_in_place_with(&params, &mut y, &mut next, u, 1e-3, par, &NEVER).unwrap();
                    offsetquad::parallel::run_batch(Some(k), true, step).unwrap()
                })
            });
        }
        g.bench_function("threads_2_pool_from_outside", |b| {
            b.iter(|| {
                y.copy_from_slice(&x);
                let u = Inputs { thrust: &thrust, moment: &moment };
                with_threads(Some(2), || step_in_place_with(&params, &mut y, &mut next, u, 1e-3, true, &NEVER).unwrap()).unwrap()
            })
        });
        g.finish();
    }
}

fn bench_simulate_many(c: &mut Criterion) {
    let p = Params::paper();
    let n = 8;
    let opts = SimOptions { duration: 4.0, record_every: 100, ..SimOptions::default() };
    let x0 = vec![HybridState::Taut(TautState::paper_initial())];
    let protos: Vec<GeometricController> = (0..n)
        .map(|i| {
            let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.05 * i as f64));
            GeometricController::paper(p, traj, Gains::default()).unwrap()
        })
        .collect();
    let mut g = c.benchmark_group("simulate_many_8x4s");
    g.sample_size(10);
    g.throughput(Throughput::Elements((n * 4000) as u64));
    for k in [1usize, 2] {
        // Tables built once, outside: the runs' copies share them, so this times the closed loops only.
        let mut ctrls = protos.clone();
        for c in ctrls.iter_mut() {
            c.prepare(0.0, opts.dt, 4000, &NEVER);
        }
        g.bench_function(format!("threads_{k}"), |b| b.iter(|| simulate_many(&[p], &ctrls, &x0, &opts, Some(k), &NEVER).unwrap().len()));
    }
    g.finish();
}

/// `many::simulate_many_stacked` (what Python's `oq.simulate_many` runs): N = 1000 systems
/// sharing one C_O, 0.25 s each, the default recording (every step) and `record_every=1000`,
/// on 1 and 2 threads (issue 15 items 2 and 6: the two recordings' ratio, the thread scaling).
fn bench_simulate_many_stacked(c: &mut Criterion) {
    let p = Params::paper();
    let n = 1000;
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
    let ctrl = [GeometricController::paper(p, traj, Gains::default()).unwrap()];
    // N entries: the number of systems is the longest argument list.
    let x0 = vec![HybridState::Taut(TautState::paper_initial()); n];
    let mut g = c.benchmark_group("simulate_many_stacked_1000x0.25s");
    g.sample_size(10);
    g.throughput(Throughput::Elements((n * 250) as u64));
    for record_every in [1usize, 1000] {
        let opts = SimOptions { duration: 0.25, record_every, ..SimOptions::default() };
        for k in [1usize, 2] {
            g.bench_function(format!("record_every_{record_every}_threads_{k}"), |b| {
                b.iter(|| offsetquad::many::simulate_many_stacked(&[p], &ctrl, &x0, &opts, Some(k), &NEVER).unwrap().runs)
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_step, bench_simulate_many, bench_simulate_many_stacked);
criterion_main!(benches);

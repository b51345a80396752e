//! Criterion benches of the controller side: the paper's flat map with and without the
//! offset, the exact flat map's evaluation, one controller call served from the precomputed
//! feed-forward table (what `sim::simulate` does), one closed-loop step with that table,
//! and a whole 40 s paper run. Run: `cargo bench --bench control`.
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use nalgebra::Vector3;
use offsetquad::control::{Controller, Gains, GeometricController};
use offsetquad::exact::{ExactFlatMap, ExactOptions};
use offsetquad::flatness::{flat_reference_at, flat_reference_fixed_point};
use offsetquad::sim::{simulate, SimOptions};
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{step_taut, Params, TautState};
use std::hint::black_box;
use std::sync::Arc;

const DT: f64 = 1e-3;
const STEPS: usize = 40_000; // 40 s at 1 ms

fn bench(c: &mut Criterion) {
    let p = Params::paper();
    let circle = Circle::new(3.0, 0.3);
    let traj: Arc<dyn Trajectory> = Arc::new(circle);

    // The flat map of control.md §1 at a time inside the run (Newton: 3 steps and one pass
    // of jets with the offset, one pass without), and the fixed-point iteration it replaced
    // (7-10 passes), side by side.
    let mut t = 0.0;
    c.bench_function("flat_map_offset", |b| {
        b.iter(|| {
            t += DT;
            flat_reference_at(black_box(&p), &circle, black_box(t), false)
        })
    });
    let mut t = 0.0;
    c.bench_function("flat_map_offset_fixed_point", |b| {
        b.iter(|| {
            t += DT;
            flat_reference_fixed_point(black_box(&p), &circle.derivatives(black_box(t)), &circle.yaw_direction(t), &p.offset)
        })
    });
    let mut t = 0.0;
    c.bench_function("flat_map_zero_offset", |b| {
        b.iter(|| {
            t += DT;
            flat_reference_at(black_box(&p), &circle, black_box(t), true)
        })
    });
    // The trajectory's derivatives alone (part of both flat-map numbers above).
    let mut t = 0.0;
    c.bench_function("trajectory_derivatives", |b| {
        b.iter(|| {
            t += DT;
            circle.derivatives(black_box(t))
        })
    });

    // The exact map (control.md §7): solved once outside the timing, evaluated per call.
    let (exact, _) = ExactFlatMap::solve(&p, &circle, &ExactOptions::default()).expect("exact map");
    let derivs = circle.derivatives(12.345);
    let mut t = 12.345;
    c.bench_function("exact_map_eval_with_derivatives", |b| {
        b.iter(|| {
            t += 1e-9;
            exact.eval_with_derivatives(black_box(t), black_box(&derivs))
        })
    });

    // One controller call with the feed-forward from the table `prepare` builds (grid
    // times k dt, exactly as the simulator evaluates them): the control law alone.
    let mut s = TautState::paper_initial();
    s.omega = Vector3::new(0.0, 0.4, 0.0);
    s.big_omega = Vector3::new(0.3, -0.1, 0.2);
    let mut ctrl = GeometricController::paper(p, traj.clone(), Gains::default()).unwrap();
    ctrl.prepare(0.0, DT, STEPS, &offsetquad::cancel::NEVER);
    let mut k = 0usize;
    c.bench_function("controller_table", |b| {
        b.iter(|| {
            k = (k + 1) % STEPS;
            ctrl.compute(black_box(k as f64 * DT), black_box(&s), Some(DT)).unwrap()
        })
    });

    // One closed-loop step as `sim::simulate` runs it: table controller + RK4 step.
    let x0 = TautState::paper_initial();
    let mut x = x0;
    let mut k = 0usize;
    c.bench_function("closed_loop_step_table", |b| {
        b.iter(|| {
            let (f, m) = ctrl.compute(k as f64 * DT, &x, Some(DT)).unwrap();
            x = step_taut(&p, &x, f, &m, DT);
            k += 1;
            if k == STEPS {
                x = x0;
                k = 0;
                ctrl.reset();
            }
            black_box(&x);
        })
    });

    // A whole 40 s paper run (C_O, r1, 0.3 Hz, every step recorded).
    let mut g = c.benchmark_group("simulate_40s");
    g.sample_size(10);
    let opts = SimOptions::default();
    // The controller keeps its table between runs (prepare reuses a fitting table): the
    // loop and the recording only.
    let mut warm = GeometricController::paper(p, traj.clone(), Gains::default()).unwrap();
    g.bench_function("table_reused", |b| {
        b.iter(|| {
            warm.reset();
            simulate(&p, &mut warm, &x0, &opts).unwrap().len()
        })
    });
    // A fresh controller per run: its 40 001-entry table is filled while the loop runs (a
    // helper on the pool ahead of the loop, control/table.rs).
    let fresh = GeometricController::paper(p, traj.clone(), Gains::default()).unwrap();
    g.bench_function("fresh_controller", |b| {
        b.iter_batched(|| fresh.clone(), |mut c| simulate(&p, &mut c, &x0, &opts).unwrap().len(), BatchSize::LargeInput)
    });
    let sparse = SimOptions { record_every: 1000, ..SimOptions::default() };
    g.bench_function("table_reused_record_every_1000", |b| {
        b.iter(|| {
            warm.reset();
            simulate(&p, &mut warm, &x0, &sparse).unwrap().len()
        })
    });
    g.finish();

    // issue 15: 256 controllers in one call (1 thread, then the pool), and the vector env's
    // whole step (controller, 10 RK4 substeps, tension, desired state) for 256 copies.
    use offsetquad::control::AnyController;
    use offsetquad::controller_batch::{env_row, ActionMode, ControllerBatch, EnvStepper};
    let n = 256;
    let proto = AnyController::Geometric(GeometricController::paper(p, traj.clone(), Gains::default()).unwrap());
    let states: Vec<f64> = (0..n).flat_map(|_| TautState::paper_initial().to_array()).collect();
    let times: Vec<f64> = (0..n).map(|i| 1e-3 * i as f64).collect();
    let mut batch = ControllerBatch::new(&proto, n).unwrap();
    let mut out = vec![0.0; 4 * n];
    for parallel in [false, true] {
        c.bench_function(if parallel { "controller_batch_256_pool" } else { "controller_batch_256_serial" }, |b| {
            b.iter(|| batch.compute(&times, &states, Some(0.01), &mut out, parallel, &offsetquad::cancel::NEVER).unwrap())
        });
    }
    let env = EnvStepper {
        plant: p,
        traj: traj.clone(),
        dt: 0.01,
        substeps: 10,
        mode: ActionMode::Residual([1.0, 0.02, 0.02, 0.01]),
        f_hover: (p.quad_mass + p.load_mass) * p.gravity,
        m_trim: Vector3::zeros(),
        max_thrust: 20.0,
    };
    let (actions, active) = (vec![0.0; 4 * n], vec![true; n]);
    let mut rows = vec![0.0; env_row::WIDTH * n];
    c.bench_function("env_step_256_pool", |b| {
        b.iter(|| env.step(&mut batch, &states, &times, &actions, &active, &mut rows, true, &offsetquad::cancel::NEVER).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

//! The driver of `benches/profile.py`: runs one named call `n` times, so that callgrind's
//! instruction count per call is `(count at 3n - count at n) / 2n` (setup cancels out).
//! `cargo run --release --example profile_count -- MODE N`; MODE is one of `flat_map_offset`,
//! `flat_map_zero_offset`, `controller_paper` (C_O at an arbitrary time, flat map on the fly),
//! `closed_loop_step_table` (table C_O + RK4 + projection), `step_taut`, and the parts of the
//! closed-loop step: `controller_table` (table C_O alone), `taut_derivative` (one derivative),
//! `rk4_taut` (RK4 without projection), `project` (the projection alone), `sim_step_sparse`
//! (one step of `sim::run_into`, `record_every = 1000`), `many_sparse` (one system-step of
//! `many::simulate_many_stacked`, 0.25 s runs, `record_every = 1000`) and `env_step` (one
//! `EnvStepper::step` row: on-the-fly C_O, 10 RK4 substeps, tension, desired state).
use nalgebra::Vector3;
use offsetquad::control::{Controller, Gains, GeometricController};
use offsetquad::flatness::flat_reference_at;
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{step_taut, Params, TautState};
use std::hint::black_box;
use std::sync::Arc;

const DT: f64 = 1e-3;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map_or("flat_map_offset", String::as_str);
    let n: usize = args.get(2).map_or(2000, |a| a.parse().expect("N: an integer"));
    let p = Params::paper();
    let circle = Circle::new(3.0, 0.3);
    let traj: Arc<dyn Trajectory> = Arc::new(circle);
    let mut s = TautState::paper_initial();
    s.omega = Vector3::new(0.0, 0.4, 0.0);
    s.big_omega = Vector3::new(0.3, -0.1, 0.2);
    match mode {
        "flat_map_offset" | "flat_map_zero_offset" => {
            for k in 0..n {
                black_box(flat_reference_at(black_box(&p), &circle, 12.345 + k as f64 * DT, mode == "flat_map_zero_offset"));
            }
        }
        "controller_paper" => {
            let mut c = GeometricController::paper(p, traj, Gains::default()).unwrap();
            for k in 0..n {
                black_box(c.compute(12.345 + k as f64 * DT, black_box(&s), None).unwrap());
            }
        }
        "closed_loop_step_table" => {
            let mut c = GeometricController::paper(p, traj, Gains::default()).unwrap();
            assert!(n <= 40_000, "N <= 40000 (the table of a 40 s run)");
            c.prepare(0.0, DT, 40_000, &offsetquad::cancel::NEVER);
            let mut x = TautState::paper_initial();
            for k in 0..n {
                let (f, m) = c.compute(k as f64 * DT, &x, Some(DT)).unwrap();
                x = step_taut(&p, &x, f, &m, DT);
            }
            black_box(x);
        }
        "step_taut" => {
            let (f, m) = p.hover_input();
            let mut x = s;
            for _ in 0..n {
                x = step_taut(black_box(&p), &x, f, &m, DT);
            }
            black_box(x);
        }
        "controller_table" => {
            let mut c = GeometricController::paper(p, traj, Gains::default()).unwrap();
            assert!(n <= 40_000, "N <= 40000 (the table of a 40 s run)");
            c.prepare(0.0, DT, 40_000, &offsetquad::cancel::NEVER);
            for k in 0..n {
                black_box(c.compute(k as f64 * DT, black_box(&s), Some(DT)).unwrap());
            }
        }
        "taut_derivative" => {
            let (f, m) = p.hover_input();
            for _ in 0..n {
                black_box(offsetquad::taut_derivative(black_box(&p), black_box(&s), f, &m));
            }
        }
        "rk4_taut" => {
            let (f, m) = p.hover_input();
            let pc = p.cast::<f64>();
            for _ in 0..n {
                black_box(offsetquad::dynamics::taut::rk4_taut(black_box(&pc), black_box(&s), f, &m, DT));
            }
        }
        "project" => {
            let (f, m) = p.hover_input();
            let y = offsetquad::dynamics::taut::rk4_taut(&p.cast::<f64>(), &s, f, &m, DT);
            for _ in 0..n {
                black_box(black_box(&y).project());
            }
        }
        "sim_step_sparse" => {
            use offsetquad::sim::{run_into, SimOptions, SimRecord};
            let mut c = GeometricController::paper(p, traj, Gains::default()).unwrap();
            let opts = SimOptions { duration: n as f64 * DT, record_every: 1000, ..SimOptions::default() };
            // A table longer than the run (it fits, so run_into keeps it): its build is the
            // same for every N and cancels out of the count per step.
            assert!(n < 40_000, "N < 40000 (the table of a 40 s run)");
            c.prepare(0.0, DT, 40_000, &offsetquad::cancel::NEVER);
            let mut rec = SimRecord::default();
            let x0 = offsetquad::HybridState::Taut(TautState::paper_initial());
            run_into(&p, &mut c, &x0, &opts, &offsetquad::cancel::NEVER, &mut rec).unwrap();
            black_box(rec.len());
        }
        "many_sparse" => {
            // `many::simulate_many_stacked` of N systems of 0.25 s (250 steps each) sharing one
            // C_O, `record_every = 1000`, one thread: per call, N = 250 system-steps with each
            // run's own work (clone, reset, record, rows) included.
            use offsetquad::sim::SimOptions;
            let ctrl = [GeometricController::paper(p, traj, Gains::default()).unwrap()];
            let x0 = vec![offsetquad::HybridState::Taut(TautState::paper_initial()); n / 250];
            let opts = SimOptions { duration: 0.25, record_every: 1000, ..SimOptions::default() };
            let out = offsetquad::many::simulate_many_stacked(&[p], &ctrl, &x0, &opts, Some(1), &offsetquad::cancel::NEVER).unwrap();
            black_box(out.runs);
        }
        "env_step" => {
            use offsetquad::control::AnyController;
            use offsetquad::controller_batch::{env_row, ActionMode, ControllerBatch, EnvStepper};
            let proto = AnyController::Geometric(GeometricController::paper(p, traj.clone(), Gains::default()).unwrap());
            let mut batch = ControllerBatch::new(&proto, 1).unwrap();
            let env = EnvStepper {
                plant: p,
                traj,
                dt: 0.01,
                substeps: 10,
                mode: ActionMode::Residual([1.0, 0.02, 0.02, 0.01]),
                f_hover: (p.quad_mass + p.load_mass) * p.gravity,
                m_trim: Vector3::zeros(),
                max_thrust: 20.0,
            };
            let mut x = TautState::paper_initial().to_array().to_vec();
            let mut row = vec![0.0; env_row::WIDTH];
            for k in 0..n {
                let t = [k as f64 * 0.01];
                env.step(&mut batch, &x, &t, &[0.0; 4], &[true], &mut row, false, &offsetquad::cancel::NEVER).unwrap();
                x.copy_from_slice(&row[..24]);
            }
            black_box(&row);
        }
        other => panic!("unknown mode {other}"),
    }
}

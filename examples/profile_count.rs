//! The driver of `benches/profile.py`: runs one named call `n` times, so that callgrind's
//! instruction count per call is `(count at 3n - count at n) / 2n` (setup cancels out).
//! `cargo run --release --example profile_count -- MODE N`; MODE is one of `flat_map_offset`,
//! `flat_map_zero_offset`, `controller_paper` (C_O at an arbitrary time, flat map on the fly),
//! `closed_loop_step_table` (table C_O + RK4 + projection), `step_taut`.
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
        other => panic!("unknown mode {other}"),
    }
}

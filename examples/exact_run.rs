//! The exact offset controller (control.md §7) on the paper's f = 0.3 Hz circle with gains C1.
//! `cargo run --release --example exact_run`
use nalgebra::Vector3;
use offsetquad::control::{Gains, GeometricController};
use offsetquad::sim::{simulate, SimOptions};
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{Params, TautState};
use std::sync::Arc;

fn main() {
    for (name, r) in [("r1", Vector3::new(0.05, 0.05, -0.05)), ("r2", Vector3::new(0.0, 0.0, -0.05))] {
        let p = Params::paper().with_offset(r).unwrap();
        for dt in [2e-3, 1e-3, 5e-4] {
            let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
            let mut c = GeometricController::exact(p, traj, Gains::exact()).unwrap();
            let rec = simulate(&p, &mut c, &TautState::paper_initial(), &SimOptions { dt, ..SimOptions::default() })
                .map_err(|e| e.error)
                .unwrap();
            let (e, s) = rec.final_error(5.0);
            let tmin = rec.tension.iter().zip(&rec.t).filter(|(_, t)| **t > 10.0).map(|(x, _)| *x).fold(f64::INFINITY, f64::min);
            println!("{name} dt={dt}: exact C_O {e:.3e} ± {s:.1e}, min tension after 10 s {tmin:.3}");
        }
    }
}

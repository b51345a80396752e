//! Runs the paper's f = 0.3 Hz experiment with C_O and C_Z and prints the final errors.
//! `cargo run --release --example paper_run`
use nalgebra::Vector3;
use offsetquad::control::{Gains, GeometricController};
use offsetquad::sim::{simulate, SimOptions};
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{Params, TautState};
use std::sync::Arc;

fn main() {
    for (name, r) in [("r1", Vector3::new(0.05, 0.05, -0.05)), ("r2", Vector3::new(0.0, 0.0, -0.05))] {
        let p = Params::paper().with_offset(r).unwrap();
        for f in [0.0, 0.3] {
            let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, f));
            let t0 = std::time::Instant::now();
            let mut co = GeometricController::paper(p, traj.clone(), Gains::default()).unwrap();
            let a = simulate(&p, &mut co, &TautState::paper_initial(), &SimOptions::default()).map_err(|e| e.error).unwrap();
            let mut cz = GeometricController::zero_offset(p, traj, Gains::default()).unwrap();
            let b = simulate(&p, &mut cz, &TautState::paper_initial(), &SimOptions::default()).map_err(|e| e.error).unwrap();
            let (ea, sa) = a.final_error(5.0);
            let (eb, sb) = b.final_error(5.0);
            println!("{name} f={f}: C_O {ea:.3e} ± {sa:.1e}   C_Z {eb:.3e} ± {sb:.1e}   ({:.2} s for both)", t0.elapsed().as_secs_f64());
        }
    }
}

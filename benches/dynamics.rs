//! Criterion benches of the per-step work: one taut derivative, one RK4 step with
//! projection, one controller evaluation, one closed-loop step. Run: `cargo bench`.
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use offsetquad::control::{Controller, Gains, GeometricController};
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{step_taut, taut_derivative, Params, TautState};
use std::hint::black_box;
use std::sync::Arc;

fn bench(c: &mut Criterion) {
    let p = Params::paper();
    let mut s = TautState::paper_initial();
    s.omega = Vector3::new(0.0, 0.4, 0.0);
    s.big_omega = Vector3::new(0.3, -0.1, 0.2);
    let m = Vector3::new(1e-3, -2e-3, 5e-4);
    c.bench_function("derivative", |b| b.iter(|| taut_derivative(black_box(&p), black_box(&s), black_box(6.0), black_box(&m))));
    c.bench_function("rk4_step", |b| b.iter(|| step_taut(black_box(&p), black_box(&s), black_box(6.0), black_box(&m), 1e-3)));
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
    let mut ctrl = GeometricController::paper(p, traj, Gains::default()).unwrap();
    let mut t = 0.0;
    c.bench_function("controller_paper", |b| {
        b.iter(|| {
            t += 1e-3;
            ctrl.compute(black_box(t), black_box(&s), None).unwrap()
        })
    });
    let mut x = s;
    let mut t = 0.0;
    c.bench_function("closed_loop_step", |b| {
        b.iter(|| {
            let (f, mm) = ctrl.compute(t, &x, None).unwrap();
            x = step_taut(&p, &x, f, &mm, 1e-3);
            t += 1e-3;
            if t > 30.0 {
                x = s;
                t = 0.0;
            }
            black_box(&x);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

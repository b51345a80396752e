//! The stepping path allocates nothing: a counting global allocator sees zero allocations
//! during thousands of RK4 steps, controller evaluations (paper and exact variants, C_Z,
//! with and without a feed-forward table) and hybrid steps with events.
#![allow(unsafe_code)]

use nalgebra::Vector3;
use offsetquad::control::{Controller, Gains, GeometricController};
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{advance, step_taut, HybridOptions, HybridState, Params, TautState};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let r = f();
    COUNTING.store(false, Ordering::SeqCst);
    (r, ALLOCATIONS.load(Ordering::SeqCst))
}

/// 1 m along e1 in 2 s by the degree-7 smoothstep `35u⁴ − 84u⁵ + 70u⁶ − 20u⁷`, at rest outside [0, 2] s.
struct Ramp;

impl Trajectory for Ramp {
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        let u = (t / 2.0).clamp(0.0, 1.0);
        let mut c = [0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0];
        let mut d = [Vector3::zeros(); 7];
        for (k, dk) in d.iter_mut().enumerate() {
            if k == 0 || (0.0 < u && u < 1.0) {
                dk.x = c.iter().rev().fold(0.0, |acc, ci| acc * u + ci) / 2f64.powi(k as i32);
            }
            c = core::array::from_fn(|i| if i + 1 < 8 { c[i + 1] * (i + 1) as f64 } else { 0.0 });
        }
        d
    }

    fn rest_interval(&self) -> Option<(f64, f64)> {
        Some((0.0, 2.0))
    }
}

#[test]
fn closed_loop_steps_controllers_and_hybrid_steps_do_not_allocate() {
    let p = Params::paper();
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
    let controllers = [
        ("C_O paper", GeometricController::paper(p, traj.clone(), Gains::default()).unwrap()),
        ("C_Z", GeometricController::zero_offset(p, traj.clone(), Gains::default()).unwrap()),
        ("C_O exact", GeometricController::exact(p, traj.clone(), Gains::exact()).unwrap()),
    ];
    let dt = 1e-3;
    // The exact variant on a finite (rest-to-rest) reference: the finite-horizon map.
    let ramp: Arc<dyn Trajectory> = Arc::new(Ramp);
    let finite = GeometricController::exact(p, ramp, Gains::exact()).unwrap();
    let mut controllers: Vec<(&str, GeometricController)> = controllers.into_iter().chain([("C_O exact, finite", finite)]).collect();
    for (name, c) in controllers.iter_mut() {
        for tabulated in [false, true] {
            c.reset();
            if tabulated {
                c.prepare(0.0, dt, 3000, &offsetquad::cancel::NEVER); // allocates once, outside the counted loop
            }
            let mut x = TautState::paper_initial();
            let (_, n) = count(|| {
                for k in 0..3000 {
                    let (f, m) = c.compute(k as f64 * dt, &x, Some(dt)).unwrap();
                    x = step_taut(&p, &x, f, &m, dt);
                }
            });
            assert_eq!(n, 0, "{name} (table: {tabulated}): {n} allocations in 3000 closed-loop steps");
        }
    }

    // The hybrid cable from the paper's initial state goes slack and snaps taut in these steps.
    let mut c = GeometricController::paper(p, traj, Gains::default()).unwrap();
    let mut x = HybridState::Taut(TautState::paper_initial());
    let opts = HybridOptions::default();
    let mut events = 0usize;
    let (_, n) = count(|| {
        for k in 0..3000 {
            let t = k as f64 * dt;
            let (f, m) = c.compute(t, &x.taut_view(&p), Some(dt)).unwrap();
            x = advance(&p, &x, &offsetquad::Input::new(f, m), t, dt, &opts, &mut |_| events += 1).unwrap();
        }
    });
    assert!(events >= 2, "expected slack/taut events, saw {events}");
    assert_eq!(n, 0, "{n} allocations in 3000 hybrid steps with {events} events");
    let _ = Vector3::<f64>::zeros();
}

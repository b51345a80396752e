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

#[test]
fn closed_loop_steps_controllers_and_hybrid_steps_do_not_allocate() {
    let p = Params::paper();
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
    let mut controllers = [
        ("C_O paper", GeometricController::paper(p, traj.clone(), Gains::default()).unwrap()),
        ("C_Z", GeometricController::zero_offset(p, traj.clone(), Gains::default()).unwrap()),
        ("C_O exact", GeometricController::exact(p, traj.clone(), Gains::exact()).unwrap()),
    ];
    let dt = 1e-3;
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

#[test]
fn the_vehicle_stage_rotors_dryden_wind_and_drag_do_not_allocate() {
    use offsetquad::vehicle::aero::step_taut_external;
    use offsetquad::vehicle::{Drag, Dryden, External, RotorState, RotorStats, Rotors, Wind, WindState};
    let p = Params::paper();
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
    let mut c = GeometricController::paper(p, traj, Gains::default()).unwrap();
    let rotors = Rotors::quad_x(0.2, 2.0, 0.02, 0.03).unwrap();
    let dryden = Dryden::new(Vector3::new(3.0, 1.0, 0.0), Vector3::repeat(0.8), Vector3::repeat(20.0), 1).unwrap();
    let drag = Drag::new(Vector3::repeat(0.1), Vector3::repeat(0.05), 0.01, 1.225).unwrap();
    let mut wind = WindState::new(&Wind::Dryden(dryden));
    let mut rs = RotorState::new();
    let mut stats = RotorStats::new();
    let mut x = TautState::paper_initial();
    let dt = 1e-3;
    let (_, n) = count(|| {
        for k in 0..3000 {
            let t = k as f64 * dt;
            let (f, m) = c.compute(t, &x, Some(dt)).unwrap();
            let (fb, mb) = rs.control(&rotors, &mut stats, t, f, &m, dt);
            x = step_taut_external(&p, &x, fb, &mb, Some(&drag), &wind.velocity(), &External::default(), dt).0;
            wind.advance(dt);
        }
    });
    assert!(stats.saturated > 0, "the limits were exercised");
    assert_eq!(n, 0, "{n} allocations in 3000 steps with rotors, Dryden wind and drag");
}

//! Evaluating a minimum-snap trajectory allocates nothing (the solve allocates at
//! construction only), nor does a closed loop on it (C_O paper, C_Z), nor `reference_state`.
#![allow(unsafe_code)]

use nalgebra::Vector3;
use offsetquad::control::{Controller, Gains, GeometricController};
use offsetquad::min_snap::MinSnap;
use offsetquad::trajectory::Trajectory;
use offsetquad::{step_taut, Params};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    // Const-initialised, no destructor: reading it never allocates. Only the counting thread
    // counts (the test harness's own threads may allocate meanwhile).
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    COUNTING.try_with(|c| c.get()).unwrap_or(false)
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.load(Ordering::SeqCst))
}

#[test]
fn min_snap_evaluation_and_a_closed_loop_on_it_do_not_allocate() {
    let pts = vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.7, 1.4), Vector3::new(2.0, 0.7, 1.4), Vector3::new(3.0, 0.0, 1.0)];
    let traj = Arc::new(MinSnap::new(pts, vec![0.0, 2.8, 5.3, 8.2], true).unwrap());
    let (sum, n) = count(|| (0..20000).map(|k| traj.derivatives(-1.0 + k as f64 * 5e-4)[6].norm()).sum::<f64>());
    assert!(sum.is_finite());
    assert_eq!(n, 0, "{n} allocations in 20000 MinSnap evaluations");

    let p = Params::paper();
    let shared: Arc<dyn Trajectory> = traj;
    let dt = 1e-3;
    for (name, mut c) in [
        ("C_O paper", GeometricController::paper(p, shared.clone(), Gains::default()).unwrap()),
        ("C_Z", GeometricController::zero_offset(p, shared.clone(), Gains::default()).unwrap()),
    ] {
        let mut x = c.reference_state(0.0).unwrap();
        let (_, n) = count(|| {
            for k in 0..10000 {
                let (f, m) = c.compute(k as f64 * dt, &x, Some(dt)).unwrap();
                x = step_taut(&p, &x, f, &m, dt);
                let _ = c.reference_state(k as f64 * dt).unwrap();
            }
        });
        assert_eq!(n, 0, "{name}: {n} allocations in 10000 closed-loop steps on a MinSnap");
    }
}

//! The stepping path allocates nothing: a counting global allocator sees zero allocations
//! during thousands of RK4 steps, controller evaluations (paper and exact variants, C_Z,
//! with and without a feed-forward table) and hybrid steps with events; the batched
//! controllers and the vector environment's step (issue 15).
#![allow(unsafe_code)]

use nalgebra::Vector3;
use offsetquad::control::{Controller, Gains, GeometricController};
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{advance, step_taut, HybridOptions, HybridState, Params, TautState};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;

struct Counting;

thread_local! {
    // Per thread: the test harness's own threads (printing results of other tests) are not
    // counted; every counted path here runs on the test's thread.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    if COUNTING.try_with(|c| c.get()).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
    }
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    ALLOCATIONS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.with(|a| a.get()))
}

use offsetquad::test_support::Ramp;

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
    // And on a waypoint path (MinSnap order 7, C⁶ rest ends): its evaluation is a search and Horner.
    let pts = vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.7, 1.4), Vector3::new(2.0, 0.7, 1.4), Vector3::new(3.0, 0.0, 1.0)];
    let snap: Arc<dyn Trajectory> = Arc::new(offsetquad::min_snap::MinSnap::with_order(pts, vec![0.0, 2.7, 5.3, 8.0], true, 7).unwrap());
    let waypoint = GeometricController::exact(p, snap.clone(), Gains::exact()).unwrap();
    let paper_waypoint = GeometricController::paper(p, snap, Gains::default()).unwrap();
    let mut controllers: Vec<(&str, GeometricController)> = controllers
        .into_iter()
        .chain([("C_O exact, finite", finite), ("C_O exact, MinSnap order 7", waypoint), ("C_O paper, MinSnap order 7", paper_waypoint)])
        .collect();
    for (name, c) in controllers.iter_mut() {
        // No table; one reserved by `prepare_ahead` and filled while the loop runs (by a
        // helper and by the loop itself, which fills what the helper has not reached, into
        // the buffers reserved beforehand); then that table completed by `prepare`.
        for tabulated in ["none", "ahead", "full"] {
            c.reset();
            let mut ahead = None;
            match tabulated {
                "full" => c.prepare(0.0, dt, 3000, &offsetquad::cancel::NEVER), // allocates once, outside the counted loop
                "ahead" => ahead = Some(c.prepare_ahead(0.0, dt, 3000, &offsetquad::cancel::NEVER)),
                _ => {}
            }
            let mut x = TautState::paper_initial();
            let (_, n) = count(|| {
                for k in 0..3000 {
                    let (f, m) = c.compute(k as f64 * dt, &x, Some(dt)).unwrap();
                    x = step_taut(&p, &x, f, &m, dt);
                }
            });
            assert_eq!(n, 0, "{name} (table: {tabulated}): {n} allocations in 3000 closed-loop steps");
            drop(ahead);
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
fn controller_batch_and_env_step_do_not_allocate() {
    // issue 15: the batched controllers and the vector env's step, serial (the path of one
    // thread), with preallocated outputs; the flat map (Newton) is inside every call.
    use offsetquad::control::AnyController;
    use offsetquad::controller_batch::{env_row, ActionMode, ControllerBatch, EnvStepper};
    let p = Params::paper();
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
    let proto = AnyController::Geometric(GeometricController::paper(p, traj.clone(), Gains::default()).unwrap());
    let n = 40;
    let x: Vec<f64> = (0..n).flat_map(|_| TautState::paper_initial().to_array()).collect();
    let times: Vec<f64> = (0..n).map(|i| 1e-3 * i as f64).collect();
    let mut batch = ControllerBatch::new(&proto, n).unwrap();
    let mut out = vec![0.0; 4 * n];
    let env = EnvStepper {
        plant: p,
        traj,
        dt: 0.01,
        substeps: 10,
        mode: ActionMode::Residual([1.0, 0.02, 0.02, 0.01]),
        f_hover: 5.7,
        m_trim: Vector3::zeros(),
        max_thrust: 17.0,
    };
    let actions = vec![0.1; 4 * n];
    let active: Vec<bool> = (0..n).map(|i| i % 7 != 0).collect();
    let mut rows = vec![0.0; env_row::WIDTH * n];
    // One call of each first: lazy one-time initialisations (thread-locals) are not the loop.
    batch.compute(&times, &x, Some(0.01), &mut out, false, &offsetquad::cancel::NEVER).unwrap();
    env.step(&mut batch, &x, &times, &actions, &active, &mut rows, false, &offsetquad::cancel::NEVER).unwrap();
    let (_, allocs) = count(|| {
        for _ in 0..20 {
            batch.compute(&times, &x, Some(0.01), &mut out, false, &offsetquad::cancel::NEVER).unwrap();
            env.step(&mut batch, &x, &times, &actions, &active, &mut rows, false, &offsetquad::cancel::NEVER).unwrap();
        }
    });
    assert_eq!(allocs, 0, "ControllerBatch::compute / EnvStepper::step allocated {allocs} times");
    assert!(out.iter().chain(rows.iter()).all(|v| v.is_finite()));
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

#[test]
fn the_external_batch_step_does_not_allocate() {
    use offsetquad::vehicle::batch::ExternalBatch;
    use offsetquad::vehicle::{Disturbance, Drag, Dryden, External, Shape, Wind};
    let p = [Params::paper()];
    let dryden = Dryden::new(Vector3::new(3.0, 1.0, 0.0), Vector3::repeat(0.8), Vector3::repeat(20.0), 1).unwrap();
    let drag = Drag::new(Vector3::repeat(0.1), Vector3::repeat(0.05), 0.01, 1.225).unwrap();
    let dist = Disturbance::new(Shape::Constant, External { force_load: Vector3::new(0.1, 0.0, 0.0), ..Default::default() }).unwrap();
    let n = 4;
    let mut b = ExternalBatch::new(n, Some(&Wind::Dryden(dryden)), Some(drag), Some(dist)).unwrap();
    let mut states: Vec<f64> = (0..n).flat_map(|_| TautState::paper_initial().to_array()).collect();
    let (f, h) = p[0].hover_input();
    let thrust = vec![f; n];
    let moment: Vec<f64> = (0..n).flat_map(|_| h.iter().copied().collect::<Vec<_>>()).collect();
    let (r, allocs) = count(|| (0..500).try_for_each(|_| b.step(&p, &mut states, &thrust, &moment, 1e-3)));
    r.unwrap();
    assert_eq!(allocs, 0, "ExternalBatch::step allocated {allocs} times in 500 steps");
    assert!(states.iter().all(|v| v.is_finite()));
}

#[test]
fn a_whole_run_into_a_reused_record_does_not_allocate() {
    // simulate_many's workers run system after system through one record (offsetquad::many):
    // the second run of the same length, taut or hybrid, with diagnostics (every step builds
    // the law's full output) or sparse without (the steps between samples only its input),
    // allocates nothing.
    use offsetquad::sim::{run_into, Cable, SimOptions, SimRecord};
    let p = Params::paper();
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
    let hybrid = || Cable::Hybrid(HybridOptions::default());
    for (cable, diagnostics, record_every) in [(Cable::Taut, true, 1), (hybrid(), true, 1), (Cable::Taut, false, 10), (hybrid(), false, 10)]
    {
        let opts = SimOptions { duration: 2.0, diagnostics, record_every, cable, ..Default::default() };
        let mut c = GeometricController::paper(p, traj.clone(), Gains::default()).unwrap();
        let (x0, mut rec) = (HybridState::Taut(TautState::paper_initial()), SimRecord::default());
        run_into(&p, &mut c, &x0, &opts, &offsetquad::cancel::NEVER, &mut rec).unwrap();
        let first = rec.clone();
        let (r, n) = count(|| run_into(&p, &mut c, &x0, &opts, &offsetquad::cancel::NEVER, &mut rec));
        r.unwrap();
        assert_eq!(n, 0, "{cable:?}: {n} allocations in a 2 s run into a reused record");
        assert_eq!(rec, first, "the reused record holds the same run");
    }
}

#[test]
fn batch_steps_on_lanes_do_not_allocate() {
    // issue 15: the lane path of the batch step (the AVX2 build where the CPU has it, the
    // portable build, and its scalar mode), shared and per-system parameters, N = 103 (lane
    // groups, a remainder, two chunks), serial (the counter sees the test's thread only; the
    // parallel path runs the same chunk body).
    use offsetquad::batch::{step_in_place_with, step_many_params_kernel, step_many_params_lanes, Inputs};
    use offsetquad::lanes::Kernel;
    let n = 103;
    let mut x: Vec<f64> = (0..n).flat_map(|_| TautState::paper_initial().to_array()).collect();
    let plants: Vec<Params> = (0..n).map(|i| Params::paper().with_offset(Vector3::new(0.0, 1e-3 * i as f64, -0.05)).unwrap()).collect();
    let thrust: Vec<f64> = (0..n).map(|i| 5.7 + 1e-3 * i as f64).collect();
    let moment = [1e-3, -2e-3, 0.0];
    let mut next = vec![0.0; x.len()];
    let never = &offsetquad::cancel::NEVER;
    let ((), allocations) = count(|| {
        for k in 0..200 {
            let u = Inputs { thrust: &thrust, moment: &moment };
            let params = if k % 2 == 0 { &plants[..1] } else { &plants[..] };
            step_many_params_lanes(params, &x, u, 1e-3, &mut next, false, k % 3 != 0, never).unwrap();
            step_many_params_kernel(params, &x, u, 1e-3, &mut next, false, Some(Kernel::Portable), never).unwrap();
            step_in_place_with(params, &mut x, &mut next, u, 1e-3, false, never).unwrap();
        }
    });
    assert_eq!(allocations, 0, "{allocations} allocations in 600 batch steps");
}

#[test]
fn batch_steps_on_the_team_do_not_allocate() {
    // issue 15 goal 6: a parallel batch from outside any pool (what Python's Batch.step
    // and oq.step run): the caller and the team's helpers share the chunks. After a first
    // call (which starts the helpers and the global pool's size), no call allocates on the
    // caller's thread (the counter sees that thread only; the helpers run the same chunk
    // body, counted serially above). Calls that find the team taken by another test use
    // the pool instead, which does not allocate on the caller either.
    use offsetquad::batch::{step_in_place_with, step_many, Inputs};
    use offsetquad::parallel::run_batch;
    let n = 1000;
    let mut x: Vec<f64> = (0..n).flat_map(|_| TautState::paper_initial().to_array()).collect();
    let (p, thrust, moment) = ([Params::paper()], vec![5.7; n], [1e-3, -2e-3, 0.0]);
    let (mut next, mut out) = (vec![0.0; x.len()], vec![0.0; x.len()]);
    let never = &offsetquad::cancel::NEVER;
    let u = Inputs { thrust: &thrust, moment: &moment };
    for k in [Some(2), Some(3), None] {
        run_batch(k, true, |par| step_many(&p[0], &x, u, 1e-3, &mut out, par, never)).unwrap().unwrap();
    }
    let ((), allocations) = count(|| {
        for it in 0..300 {
            let k = [Some(2), Some(3), None][it % 3];
            run_batch(k, true, |par| step_in_place_with(&p, &mut x, &mut next, u, 1e-6, par, never)).unwrap().unwrap();
            run_batch(k, true, |par| step_many(&p[0], &x, u, 1e-6, &mut out, par, never)).unwrap().unwrap();
        }
    });
    assert_eq!(allocations, 0, "{allocations} allocations in 600 batch steps on the team");
    // From inside a pool (criterion's rows, simulate_many's runs): the pool's threads claim
    // the chunks through `rayon::join` (stack jobs); counted on the pool thread that calls.
    let pool = offsetquad::parallel::with_threads(Some(2), || {
        step_many(&p[0], &x, u, 1e-3, &mut out, true, never).unwrap();
        count(|| {
            for _ in 0..300 {
                step_in_place_with(&p, &mut x, &mut next, u, 1e-6, true, never).unwrap();
                step_many(&p[0], &x, u, 1e-6, &mut out, true, never).unwrap();
            }
        })
        .1
    })
    .unwrap();
    assert_eq!(pool, 0, "{pool} allocations in 600 batch steps on a pool");
}

#[test]
fn the_flat_map_solvers_do_not_allocate() {
    // Both routes of the y-solver (cheap steps alone at 0.3 Hz; Newton after them at 0.5 Hz,
    // where the steps contract by ~0.3), with and without the record, the fixed point on jets
    // and the zero-offset map.
    use offsetquad::flatness::{flat_reference_fixed_point, flat_reference_unrecorded, flat_reference_with_offset};
    let p = Params::paper();
    let mut jacobians = 0;
    for f in [0.3, 0.5] {
        let traj = Circle::new(3.0, f);
        let derivs: Vec<_> = (0..500).map(|k| traj.derivatives(k as f64 * 7e-3)).collect();
        let (_, n) = count(|| {
            for d in &derivs {
                jacobians += flat_reference_with_offset(&p, d, &Vector3::x(), &p.offset).1.jacobians;
                flat_reference_unrecorded(&p, d, &Vector3::x(), &p.offset);
                flat_reference_fixed_point(&p, d, &Vector3::x(), &p.offset);
                flat_reference_with_offset(&p, d, &Vector3::x(), &Vector3::zeros());
            }
        });
        assert_eq!(n, 0, "{n} allocations in 2000 flat maps at {f} Hz");
    }
    assert!(jacobians > 0, "the Newton route was not exercised");
}

//! The vehicle stage in the closed loop: unlimited rotors without lag are the paper's loop
//! bit for bit, saturation is tallied, the lag converges to the continuous first-order lag.
use super::*;
use crate::control::{Gains, GeometricController};
use crate::dynamics::hybrid::HybridOptions;
use crate::dynamics::{step_taut, taut_derivative};
use crate::params::Params;
use crate::sim::{simulate, Cable, SimOptions};
use crate::state::TautState;
use crate::trajectory::Circle;
use nalgebra::Vector3;
use std::sync::Arc;

fn controller(p: Params) -> GeometricController {
    GeometricController::paper(p, Arc::new(Circle::new(3.0, 0.3)), Gains::default()).unwrap()
}

#[test]
fn unlimited_rotors_without_lag_reproduce_the_paper_loop_bit_for_bit() {
    let p = Params::paper();
    let free = Rotors::new(
        Rotors::quad_x(0.2, 1.0, 0.02, 0.0).unwrap().positions(),
        &[1.0, -1.0, 1.0, -1.0],
        f64::INFINITY,
        f64::NEG_INFINITY,
        0.02,
        0.0,
    )
    .unwrap();
    for cable in [Cable::Taut, Cable::Hybrid(HybridOptions::default())] {
        let base = SimOptions { duration: 6.0, cable, ..Default::default() };
        let a = simulate(&p, &mut controller(p), &TautState::paper_initial(), &base).unwrap();
        let opts = SimOptions { vehicle: Vehicle { rotors: Some(free), ..Default::default() }, ..base };
        let b = simulate(&p, &mut controller(p), &TautState::paper_initial(), &opts).unwrap();
        assert_eq!(a.states, b.states, "{cable:?}");
        assert_eq!((a.thrust, a.moment, a.events), (b.thrust.clone(), b.moment.clone(), b.events.clone()));
        let st = b.rotor_stats.unwrap();
        // The paper run commands negative thrust: flagged, but nothing saturates.
        assert_eq!((st.samples, st.saturated), (b.len(), 0));
        assert!(st.negative > 0 && st.min_command < 0.0);
        assert_eq!(b.rotor_thrust.len(), 4 * b.len());
        // The recorded rotor thrusts are the mixer's: their wrench is the recorded input.
        for i in [0, 1000, b.len() - 1] {
            let (f, m) = free.wrench(&b.rotor_thrust[4 * i..4 * i + 4]);
            let scale = b.thrust[i].abs() + 1.0;
            assert!((f - b.thrust[i]).abs() < crate::test_support::rounding_bound(16.0, scale, 4.0), "{f} {}", b.thrust[i]);
            assert!(
                (m - Vector3::from_column_slice(&b.moment[3 * i..3 * i + 3])).norm()
                    < crate::test_support::rounding_bound(16.0, scale, 4.0)
            );
        }
    }
}

#[test]
fn limited_rotors_saturate_the_paper_run_and_bound_every_rotor() {
    let p = Params::paper();
    let hover = p.total_mass() * p.gravity / 4.0;
    let r = Rotors::quad_x(0.2, 2.0 * hover, 0.02, 0.0).unwrap();
    let opts = SimOptions { duration: 6.0, vehicle: Vehicle { rotors: Some(r), ..Default::default() }, ..Default::default() };
    let rec = simulate(&p, &mut controller(p), &TautState::paper_initial(), &opts).unwrap();
    let st = rec.rotor_stats.unwrap();
    assert!(st.saturated > 0 && st.saturated < st.samples, "{st:?}");
    assert!(rec.rotor_thrust.iter().all(|t| (0.0..=2.0 * hover).contains(t)));
    // The body received what the rotors make: the recorded thrust is within 4 T_max.
    assert!(rec.thrust.iter().all(|f| (0.0..=8.0 * hover + 1e-12).contains(f)));
}

/// The exact continuous lag as reference: RK4 on the taut state with the rotor thrusts of
/// the closed form `T(s) = c + (T0 − c) e^{−s/τ}` at each stage time (fine steps).
fn continuous_lag(p: &Params, r: &Rotors, x0: &TautState, t0: [f64; MAX_ROTORS], cmd: [f64; MAX_ROTORS], dur: f64, h: f64) -> TautState {
    let tau = r.time_constant();
    let n = (dur / h).round() as usize;
    let wrench_at = |s: f64| {
        let mut th = [0.0; MAX_ROTORS];
        for i in 0..r.count() {
            th[i] = cmd[i] + (t0[i] - cmd[i]) * (-s / tau).exp();
        }
        r.wrench(&th)
    };
    let mut x = *x0;
    for k in 0..n {
        let s = k as f64 * h;
        let (w0, wh, w1) = (wrench_at(s), wrench_at(s + 0.5 * h), wrench_at(s + h));
        let d = |y: &TautState, w: (f64, Vector3<f64>)| taut_derivative(p, y, w.0, &w.1).0;
        let k1 = d(&x, w0);
        let k2 = d(&x.axpy(0.5 * h, &k1), wh);
        let k3 = d(&x.axpy(0.5 * h, &k2), wh);
        let k4 = d(&x.axpy(h, &k3), w1);
        x = x.axpy(h / 6.0, &k1).axpy(h / 3.0, &k2).axpy(h / 3.0, &k3).axpy(h / 6.0, &k4).project();
    }
    x
}

#[test]
fn the_held_mean_lag_converges_to_the_continuous_lag_at_second_order() {
    let p = Params::paper();
    let r = Rotors::quad_x(0.2, f64::INFINITY, 0.02, 0.03).unwrap();
    let hover = p.total_mass() * p.gravity / 4.0;
    // Rotors started unequal, commanded to hover: a roll transient through the lag.
    let t0 = [1.3 * hover, 0.7 * hover, 0.9 * hover, 1.1 * hover, 0.0, 0.0, 0.0, 0.0];
    let x0 = TautState::hover(Vector3::zeros(), 0.0);
    let dur = 0.2;
    let reference = continuous_lag(&p, &r, &x0, t0, [hover; MAX_ROTORS], dur, 1e-5);
    let err = |h: f64| {
        let mut st = RotorState::running(&t0[..4]);
        let mut stats = RotorStats::new();
        let (f, m) = r.wrench(&[hover; 4]);
        let mut x = x0;
        for k in 0..(dur / h).round() as usize {
            let (fb, mb) = st.control(&r, &mut stats, k as f64 * h, f, &m, h);
            x = step_taut(&p, &x, fb, &mb, h);
        }
        (x.x_l - reference.x_l).norm() + (x.rot - reference.rot).norm() * 0.2
    };
    let (e1, e2, e3) = (err(4e-3), err(2e-3), err(1e-3));
    assert!(e1 > 1e-9, "the transient is visible: {e1:e}");
    // Second order: halving h divides the error by ~4.
    for (a, b) in [(e1, e2), (e2, e3)] {
        assert!(a / b > 3.0 && a / b < 5.0, "ratios {:.3} {:.3} (errors {e1:e} {e2:e} {e3:e})", e1 / e2, e2 / e3);
    }
}

/// Thrust `f0` until 0.1 s, `1.2 f0` after; no moment.
struct StepThrust(f64);

impl crate::control::Controller for StepThrust {
    fn law(&self, t: f64, _s: &TautState, _m: &crate::control::Memory) -> crate::error::Result<crate::control::LawOutput> {
        let thrust = if t < 0.1 - 1e-9 { self.0 } else { 1.2 * self.0 };
        Ok(crate::control::LawOutput {
            thrust,
            moment: Vector3::zeros(),
            w2c: None,
            errors: Default::default(),
            internals: Default::default(),
        })
    }
    fn memory(&self) -> crate::control::Memory {
        Default::default()
    }
    fn set_memory(&mut self, _m: crate::control::Memory, _e: crate::control::TrackingErrors) {}
}

#[test]
fn zero_lag_rotor_thrusts_follow_the_command_and_lagged_ones_approach_it() {
    let p = Params::paper();
    let hover = p.total_mass() * p.gravity;
    for tau in [0.0, 0.05] {
        let r = Rotors::quad_x(0.2, 10.0, 0.02, tau).unwrap();
        let opts = SimOptions { duration: 0.5, vehicle: Vehicle { rotors: Some(r), ..Default::default() }, ..Default::default() };
        let mut c = StepThrust(hover);
        let rec = simulate(&p, &mut c, &TautState::hover(Vector3::zeros(), 0.0), &opts).unwrap();
        let k = 300; // t = 0.3 s, 0.2 s after the step
        let expect = 1.2 * hover / 4.0 - if tau > 0.0 { 0.2 * hover / 4.0 * (-0.2f64 / tau).exp() } else { 0.0 };
        assert!((rec.rotor_thrust[4 * k] - expect).abs() < 1e-9 * hover, "tau {tau}: {} vs {expect}", rec.rotor_thrust[4 * k]);
    }
}

/// The presentation checks: a non-finite command or time is refused naming it; the
/// description counts the terms (singular for one) and says when a callback rides along.
#[test]
fn presentation_checks() {
    assert_eq!(Rotors::check_command(2.0, [0.0, 1.0, 0.0]).unwrap(), (2.0, Vector3::new(0.0, 1.0, 0.0)));
    assert!(Rotors::check_command(f64::NAN, [0.0; 3]).unwrap_err().to_string().starts_with("thrust must be finite"));
    assert!(Rotors::check_command(1.0, [0.0, f64::INFINITY, 0.0]).unwrap_err().to_string().starts_with("moment[1] must be finite"));
    let one = Disturbance::new(Shape::Constant, External { force_quad: Vector3::new(1.0, 0.0, 0.0), ..External::default() }).unwrap();
    assert_eq!(one.at_checked(3.0).unwrap(), one.at(3.0));
    assert!(one.at_checked(f64::INFINITY).is_err());
    assert_eq!(one.describe(false), "Disturbance(1 term)");
    assert_eq!(one.plus(&one).unwrap().describe(true), "Disturbance(2 terms, callback)");
    // Two finite terms whose sum overflows: refused, not an inf force.
    let huge = Disturbance::new(Shape::Constant, External { force_quad: Vector3::new(1e308, 0.0, 0.0), ..External::default() }).unwrap();
    assert!(huge.at_checked(0.0).is_ok());
    assert!(huge
        .plus(&huge)
        .unwrap()
        .at_checked(0.0)
        .unwrap_err()
        .to_string()
        .starts_with("disturbance must be terms whose sum stays finite"));
}

/// Drag in a wind that overflows the quadratic term is refused naming `wind`; a finite
/// wind gives exactly the unchecked forces.
#[test]
fn drag_forces_checked() {
    let (p, s) = (Params::paper(), TautState::hover(Vector3::zeros(), 0.0));
    let d = Drag::new(Vector3::repeat(0.1), Vector3::repeat(0.05), 0.01, Drag::SEA_LEVEL_DENSITY).unwrap();
    assert_eq!(d.forces_checked(&p, &s, [3.0, 0.0, 0.0]).unwrap(), d.forces(&p, &s, &Vector3::new(3.0, 0.0, 0.0)));
    for w in [[1e160, 0.0, 0.0], [0.0, -1e200, 0.0], [f64::MAX, f64::MAX, 0.0]] {
        assert!(d.forces_checked(&p, &s, w).unwrap_err().to_string().starts_with("wind must be small enough"), "{w:?}");
    }
    assert!(d.forces_checked(&p, &s, [f64::NAN, 0.0, 0.0]).unwrap_err().to_string().starts_with("wind[0] must be finite"));
}

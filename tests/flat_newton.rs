//! The paper's runs with the flat map solved by Newton (the library's) and by the
//! fixed-point iteration it replaced (issue 15): the feed-forward agrees to rounding at
//! every sample, and the closed loops stay together to far below the paper's precision.
use nalgebra::Vector3;
use offsetquad::control::geometric::{PaperMap, ReferenceMap};
use offsetquad::control::{Gains, GeometricController, Variant, W2};
use offsetquad::flatness::{flat_reference_fixed_point, flat_reference_with_offset, FlatReference, FIXED_POINT_TOL};
use offsetquad::sim::{simulate, SimOptions, FINAL_WINDOW};
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{Params, TautState};
use std::sync::Arc;

/// The paper's flat map solved by the fixed-point iteration (the pre-Newton solver).
struct FixedPointMap {
    model: Params,
    traj: Arc<dyn Trajectory>,
}

impl ReferenceMap for FixedPointMap {
    fn at(&self, t: f64) -> FlatReference {
        flat_reference_fixed_point(&self.model, &self.traj.derivatives(t), &self.traj.yaw_direction(t), &self.model.offset).0
    }
}

#[test]
fn paper_runs_with_newton_and_with_the_fixed_point_agree() {
    let p = Params::paper();
    for f in [0.1, 0.3, 0.5] {
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, f));
        let newton = PaperMap { model: p, traj: traj.clone() };
        let fixed = FixedPointMap { model: p, traj: traj.clone() };
        let (mut worst, mut unconverged, mut max_steps) = (0.0f64, 0, 0);
        for k in 0..4000 {
            let t = k as f64 * 1e-2;
            let (a, b) = (newton.at(t), fixed.at(t));
            let d = (a.rot_d - b.rot_d).amax().max((a.omega_d - b.omega_d).amax()).max((a.x_q - b.x_q).amax());
            let (d_traj, b1d) = (traj.derivatives(t), traj.yaw_direction(t));
            let (_, fp) = flat_reference_fixed_point(&p, &d_traj, &b1d, &p.offset);
            let (_, nw) = flat_reference_with_offset(&p, &d_traj, &b1d, &p.offset);
            assert!(nw.newton, "f = {f}, t = {t}: Newton fell back ({nw:?})");
            max_steps = max_steps.max(nw.passes);
            let last = fp.change[fp.passes - 1];
            if last < FIXED_POINT_TOL {
                // The flatness tests' bound (two passes' rounding, ≤ 1e-14).
                assert!(d <= 1e-14, "f = {f}, t = {t}: feed-forward differs by {d:e}");
                worst = worst.max(d);
            } else {
                // The fixed point stopped at MAX_PASSES short of convergence (it contracts by
                // only ~0.3 per pass, unevenly, at 0.5 Hz): its remaining error, of the order
                // of its last change, is what separates it from Newton's solution (which one
                // more pass leaves in place: flatness.rs, newton_solution_is_a_fixed_point).
                unconverged += 1;
                assert!(d <= 10.0 * last, "f = {f}, t = {t}: {d:e} vs {fp:?}");
            }
        }
        eprintln!("f = {f} Hz: {unconverged} of 4000 samples where the fixed point stops short; elsewhere ≤ {worst:.1e}; Newton ≤ {max_steps} steps");
        for w2 in [W2::Estimate, W2::Previous] {
            let run = |map: Arc<dyn ReferenceMap>| {
                let mut c = GeometricController::with_map(p, traj.clone(), map, Gains::default(), Variant::Paper).unwrap();
                c.set_w2(w2).unwrap();
                simulate(&p, &mut c, &TautState::paper_initial(), &SimOptions::default())
            };
            let (a, b) =
                (run(Arc::new(PaperMap { model: p, traj: traj.clone() })), run(Arc::new(FixedPointMap { model: p, traj: traj.clone() })));
            let (a, b) = match (a, b) {
                (Ok(a), Ok(b)) => (a, b),
                (a, b) => {
                    // Only the chaotic case below may diverge (the paper variant at 0.5 Hz).
                    assert!(unconverged > 0 && w2 == W2::Previous, "f = {f}, {w2:?}: a run failed");
                    let why = |r: &Result<_, offsetquad::sim::SimFailure>| r.as_ref().err().map(|e| e.error.to_string());
                    eprintln!("f = {f} Hz, {w2:?}: Newton {:?}, fixed point {:?}", why(&a), why(&b));
                    continue;
                }
            };
            let dx = a.states.iter().zip(&b.states).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            let (ea, eb) = (a.final_error(FINAL_WINDOW), b.final_error(FINAL_WINDOW));
            let de = (ea.0 - eb.0).abs().max((ea.1 - eb.1).abs());
            eprintln!("f = {f} Hz, {w2:?}: states {dx:.1e}, final error {:.6e} vs {:.6e} ({de:.1e})", ea.0, eb.0);
            if unconverged > 0 {
                // The old feed-forward carried the fixed point's remainder (~1e-5). With the
                // feedback-free estimate the final error moves in its 5th digit; the paper
                // variant (W2 previous) at 0.5 Hz alternates and grows (final error ~1-13 m,
                // the Fig. 5 regime where C_O fails): its run is chaotic, and any change of
                // the last bits (another libm) moves it as much. Reported, not compared.
                if w2 == W2::Estimate {
                    assert!(de < 1e-3 * ea.0.max(eb.0), "f = {f}: final errors {ea:?} vs {eb:?}");
                }
                continue;
            }
            match w2 {
                // A stable discrete loop: a 1e-15 change of the feed-forward stays ~1e-15.
                W2::Estimate => assert!(dx < 1e-9, "f = {f}: the runs differ by {dx:e}"),
                // The paper variant's loop has gain > 1 in transients (the thrust alternates,
                // README "The paper variant's chatter"): it amplifies any last-bit change, as
                // it would a different libm. The final error (control.md §6) keeps 4 digits.
                W2::Previous => assert!(de < 1e-4 * ea.0.max(eb.0), "f = {f}: final errors {ea:?} vs {eb:?}"),
            }
        }
    }
    let _ = Vector3::<f64>::zeros();
}

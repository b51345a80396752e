//! The finite-horizon exact flat map: the periodic solution is recovered in the interior of a
//! long finite stretch of the circle; on a rest-to-rest manoeuvre `b3 × F = 0` between the
//! nodes (F from the trajectory's jets and a finite difference of R_d r), Newton converges
//! quadratically, the collocation converges with the nodes, and the closed loop started on
//! the reference tracks to O(dt²).
use super::*;
use crate::control::{Controller, Gains, GeometricController};
use crate::exact::{ExactFlatMap, ExactOptions};
use crate::sim::{simulate, SimOptions};
use crate::state::TautState;
use crate::trajectory::Circle;
use std::sync::Arc;

/// Table II of the paper.
const R1: Vector3<f64> = Vector3::new(0.05, 0.05, -0.05);
/// Remark 7.
const R2: Vector3<f64> = Vector3::new(0.0, 0.0, -0.05);

fn params(r: Vector3<f64>) -> Params {
    Params::paper().with_offset(r).unwrap()
}

/// The degree-15 smoothstep S(u) (S' = 51480 u⁷(1 − u)⁷, S(0) = 0, S(1) = 1, C⁷ at both
/// ends against the constants) and its derivatives of order 0-6 in u; for u > 1/2 through
/// S(u) = 1 − S(1 − u) (the power series then has terms below 80: rounding ~1e-14).
fn smoothstep(u: f64) -> [f64; 7] {
    let mut out = [0.0; 7];
    if u <= 0.0 {
        return out;
    }
    if u >= 1.0 {
        out[0] = 1.0;
        return out;
    }
    if u > 0.5 {
        let s = smoothstep(1.0 - u);
        return core::array::from_fn(|k| {
            if k == 0 {
                1.0 - s[0]
            } else if k % 2 == 1 {
                s[k]
            } else {
                -s[k]
            }
        });
    }
    // S(u) = Σ_i a_i u^(8+i), a_i = 51480 C(7, i) (−1)^i / (8 + i).
    const BINOM: [f64; 8] = [1.0, 7.0, 21.0, 35.0, 35.0, 21.0, 7.0, 1.0];
    for (i, b) in BINOM.iter().enumerate() {
        let a = 51480.0 * b * if i % 2 == 0 { 1.0 } else { -1.0 } / (8 + i) as f64;
        let e = 8 + i;
        // d^k/du^k u^e = e!/(e−k)! u^(e−k).
        let mut c = a;
        for (k, o) in out.iter_mut().enumerate() {
            *o += c * u.powi((e - k) as i32);
            c *= (e - k) as f64;
        }
    }
    out
}

/// Legs `x(t) = p0 + Σ_i S((t − start_i)/T_i) (p_{i+1} − p_i)`: overlapping legs change
/// direction without stopping; at rest before the first start and after the last end.
struct Legs {
    points: Vec<Vector3<f64>>,
    starts: Vec<f64>,
    durations: Vec<f64>,
}

impl Legs {
    /// Four waypoints, about 3 m of path, 8 s: legs [0, 4], [2, 6], [4, 8] s.
    fn manoeuvre() -> Self {
        Legs {
            points: vec![
                Vector3::new(0.0, 0.0, 1.0),
                Vector3::new(1.2, 0.4, 1.3),
                Vector3::new(1.6, -0.7, 1.0),
                Vector3::new(0.6, -1.4, 1.4),
            ],
            starts: vec![0.0, 2.0, 4.0],
            durations: vec![4.0; 3],
        }
    }
}

impl Trajectory for Legs {
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        let mut d = [Vector3::zeros(); 7];
        d[0] = self.points[0];
        for i in 0..self.starts.len() {
            let h = self.durations[i];
            let s = smoothstep((t - self.starts[i]) / h);
            let step = self.points[i + 1] - self.points[i];
            for (k, dk) in d.iter_mut().enumerate() {
                *dk += step * (s[k] / h.powi(k as i32));
            }
        }
        d
    }

    fn rest_interval(&self) -> Option<(f64, f64)> {
        let end = (0..self.starts.len()).map(|i| self.starts[i] + self.durations[i]).fold(f64::NEG_INFINITY, f64::max);
        Some((self.starts[0], end))
    }
}

/// The circle blended to rest: `x = c + β(t)(x_circle(t) − c)` with c the circle's centre
/// and β rising by a smoothstep on [0, ramp], 1 on [ramp, ramp + span], falling on the next
/// `ramp` seconds. Equal to the circle (all derivatives) on [ramp, ramp + span].
struct BlendedCircle {
    circle: Circle,
    ramp: f64,
    span: f64,
}

impl BlendedCircle {
    fn beta(&self, t: f64) -> [f64; 7] {
        let up = smoothstep(t / self.ramp);
        let down = smoothstep((t - self.ramp - self.span) / self.ramp);
        core::array::from_fn(|k| (up[k] - down[k]) / self.ramp.powi(k as i32))
    }
}

impl Trajectory for BlendedCircle {
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        let (b, x) = (self.beta(t), self.circle.derivatives(t));
        let c = self.circle.center;
        // Leibniz: (β (x − c))⁽ᵏ⁾ = Σ_i C(k, i) β⁽ⁱ⁾ (x − c)⁽ᵏ⁻ⁱ⁾.
        let y: [Vector3<f64>; 7] = core::array::from_fn(|k| if k == 0 { x[0] - c } else { x[k] });
        core::array::from_fn(|k| {
            let mut binom = 1.0;
            let mut acc = if k == 0 { c } else { Vector3::zeros() };
            for i in 0..=k {
                acc += y[k - i] * (binom * b[i]);
                binom = binom * (k - i) as f64 / (i + 1) as f64;
            }
            acc
        })
    }

    fn rest_interval(&self) -> Option<(f64, f64)> {
        Some((0.0, 2.0 * self.ramp + self.span))
    }
}

fn solve(p: &Params, traj: &dyn Trajectory, opts: &FiniteOptions) -> (FiniteExactFlatMap, FiniteSolveInfo) {
    FiniteExactFlatMap::solve(p, traj, opts).unwrap_or_else(|e| panic!("solve failed: {e}"))
}

fn fmt(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(" → ")
}

#[test]
fn the_test_references_are_smooth_and_at_rest_outside() {
    // Each derivative is the central difference of the one below it, and the references
    // are constant outside their rest intervals.
    let refs: [Box<dyn Trajectory>; 2] =
        [Box::new(Legs::manoeuvre()), Box::new(BlendedCircle { circle: Circle::new(3.0, 0.3), ramp: 3.0, span: 10.0 })];
    let h = 1e-5;
    for traj in &refs {
        let (t0, t1) = traj.rest_interval().unwrap();
        for t in [t0 + 0.3, 0.5 * (t0 + t1) + 0.17, t1 - 0.4, t0 + 2.9] {
            let (dp, d0, dm) = (traj.derivatives(t + h), traj.derivatives(t), traj.derivatives(t - h));
            for k in 1..7 {
                let fd = (dp[k - 1] - dm[k - 1]) / (2.0 * h);
                let err = (fd - d0[k]).norm() / d0[k].norm().max(1.0);
                assert!(err < 1e-5, "order {k} at t = {t}: {err:e}");
            }
        }
        for t in [t0 - 1.0, t1 + 1.0] {
            let d = traj.derivatives(t);
            assert!(d[1..].iter().all(|v| v.amax() == 0.0));
        }
    }
}

#[test]
fn the_rest_rate_is_the_linearisation_of_the_hover() {
    // λ² from the formula equals the growth of a small tilt: the residual b3 × F of
    // θ(t) = ε e^{λt} (a tilt about e1) vanishes to O(ε²) at the hover, checked with the
    // same nonlinear F as the solver (G constant, R_d r differentiated exactly).
    for r in [R1, R2] {
        let p = params(r);
        let lam = rest_rate(&p).unwrap();
        let expected = (p.total_mass() * p.gravity / (p.quad_mass * 0.05)).sqrt();
        assert!((lam - expected).abs() < 1e-12 * lam);
        let eps = 1e-6;
        // θ = (ε e^{λt}, 0, 0) at t = 0: R = exp(hat(θ)) ≈ I + hat(θ), θ̈ = λ² θ:
        // (R r)'' ≈ hat(θ̈) r to first order.
        let theta = Vector3::new(eps, 0.0, 0.0);
        let b3 = (Matrix3::identity() + hat(&theta)).column(2).into_owned();
        let g = Vector3::new(0.0, 0.0, p.total_mass() * p.gravity);
        let f = g - hat(&(theta * lam * lam)) * r * p.quad_mass;
        let res = b3.cross(&f).norm() / g.norm();
        assert!(res < 10.0 * eps * eps, "linearised residual {res:e} (bound 10 ε²)");
        eprintln!("r = {r:?}: λ = {lam:.4} 1/s, margin M = 40/λ = {:.3} s", 40.0 / lam);
    }
    assert!(rest_rate(&params(Vector3::new(0.0, 0.0, 0.05))).is_err());
    assert_eq!(rest_rate(&params(Vector3::zeros())).unwrap(), f64::INFINITY);
}

#[test]
fn a_long_finite_stretch_of_the_circle_is_the_periodic_solution_inside() {
    // The circle (0.3 Hz, 3 m) blended to rest over 3 s ramps around 3 full periods: in the
    // middle, farther than 2.5 s from the ramps, the finite solution is the periodic one.
    // The difference decays like e^{−λ d} away from the ramps (λ ≥ 15 s⁻¹, d ≥ 2.5 s: < 1e-16)
    // so what remains is the two discretisations' error: the acceptance bound is 1e-9.
    for (name, r) in [("r1", R1), ("r2", R2)] {
        let p = params(r);
        let circle = Circle::new(3.0, 0.3);
        let period = 1.0 / 0.3;
        let traj = BlendedCircle { circle, ramp: 3.0, span: 3.0 * period };
        let (fin, info) = solve(&p, &traj, &FiniteOptions::default());
        let (per, _) = ExactFlatMap::solve(&p, &circle, &ExactOptions::default()).unwrap();
        let (mut er, mut ew, mut ewd, mut ef) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let (lo, hi) = (traj.ramp + 2.5, traj.ramp + traj.span - 2.5);
        let mut t = lo;
        while t <= hi {
            let d = circle.derivatives(t);
            assert_eq!(d, traj.derivatives(t));
            let (a, b) = (fin.eval_with_derivatives(t, &d), per.eval_with_derivatives(t, &d));
            er = er.max((a.rot_d - b.rot_d).amax());
            ew = ew.max((a.omega_d - b.omega_d).amax());
            ewd = ewd.max((a.omega_d_dot - b.omega_d_dot).amax());
            ef = ef.max((a.thrust_d - b.thrust_d).abs());
            t += 0.0137;
        }
        eprintln!(
            "{name}: finite vs periodic on [{lo:.2}, {hi:.2}] s: R_d {er:.1e}, Ω_d {ew:.1e}, Ω̇_d {ewd:.1e}, f_d {ef:.1e} N; \
             {} pieces, {} nodes, Newton {}, tail {:.0e}",
            info.pieces,
            info.nodes,
            fmt(&info.residual_history),
            info.spectral_tail
        );
        assert!(er.max(ew).max(ewd).max(ef) <= 1e-9, "{name}: {er:e} {ew:e} {ewd:e} {ef:e} (bound 1e-9)");
    }
}

#[test]
#[ignore]
fn scan_resolution() {
    let p = params(R1);
    let circle = Circle::new(3.0, 0.3);
    let period = 1.0 / 0.3;
    let traj = BlendedCircle { circle, ramp: 3.0, span: 3.0 * period };
    let (per, _) = ExactFlatMap::solve(&p, &circle, &ExactOptions { samples: 256, ..ExactOptions::default() }).unwrap();
    for (nodes, h) in [(33, 0.5), (33, 0.25), (25, 0.5), (25, 0.25), (17, 0.25), (17, 0.125), (65, 1.0)] {
        let opts = FiniteOptions { nodes, max_piece: h, ..FiniteOptions::default() };
        let (fin, info) = solve(&p, &traj, &opts);
        let (mut er, mut ewd) = (0.0f64, 0.0f64);
        let mut t = 5.5;
        while t <= 10.5 {
            let d = circle.derivatives(t);
            let (a, b) = (fin.eval_with_derivatives(t, &d), per.eval_with_derivatives(t, &d));
            er = er.max((a.rot_d - b.rot_d).amax());
            ewd = ewd.max((a.omega_d_dot - b.omega_d_dot).amax());
            t += 0.0137;
        }
        eprintln!(
            "nodes {nodes} h {h}: R {er:.1e} Ωdot {ewd:.1e}; nodes {}, tail {:.0e}, tol {:.0e}, newton {}",
            info.nodes,
            info.spectral_tail,
            info.tol,
            fmt(&info.residual_history)
        );
    }
}

/// The 24-entry state on the controller's flat reference at t: x_L^d, v_L^d, q_d,
/// ω_d = q_d × q̇_d, R_d, Ω_d (issue 17 item 2's `reference_state`).
fn reference_state(c: &GeometricController, t: f64) -> TautState {
    let f = c.reference(t);
    TautState { x_l: f.x_l, v_l: f.v_l, q: f.q_d, omega: f.q_d.cross(&f.q_d_dot), rot: f.rot_d, big_omega: f.omega_d }
}

/// Max tracking error ‖x_L − x_L^d‖ (m) and min tension (N) of a 10 s run at step dt from
/// the exact reference's state at t = 0.
fn run(c: &mut GeometricController, x0: &TautState, dt: f64) -> (f64, f64) {
    let p = *c.model();
    let opts = SimOptions { duration: 10.0, dt, ..SimOptions::default() };
    let rec = simulate(&p, c, x0, &opts).unwrap_or_else(|e| panic!("{e:?}"));
    let err = rec.load_error.iter().copied().fold(0.0, f64::max);
    (err, rec.tension.iter().copied().fold(f64::INFINITY, f64::min))
}

#[test]
fn started_on_the_reference_the_exact_controller_tracks_a_manoeuvre_to_order_dt_squared() {
    // Issue 17 item 3: 4 waypoints, ~3 m, 8 s, rest to rest, gains C1. From the reference
    // state the exact controller's error is the sampled loop's O(dt²) (hold compensation makes
    // the half-step delay second order): ≤ 1e-5 m at 1 ms, ratio ≈ 4 per halving. The paper
    // variant from the same state is ≥ 100× worse (its flat map drops terms of O(1)).
    for (name, r) in [("r1", R1), ("r2", R2)] {
        let p = params(r);
        let traj: Arc<dyn Trajectory> = Arc::new(Legs::manoeuvre());
        let mut exact = GeometricController::exact(p, traj.clone(), Gains::exact()).unwrap();
        let x0 = reference_state(&exact, 0.0);
        let errs: Vec<(f64, f64)> = [2e-3, 1e-3, 5e-4].iter().map(|&dt| run(&mut exact, &x0, dt)).collect();
        let mut paper = GeometricController::paper(p, traj, Gains::exact()).unwrap();
        let (e_paper, _) = run(&mut paper, &x0, 1e-3);
        let (e1, tmin) = errs[1];
        let ratios = [errs[0].0 / errs[1].0, errs[1].0 / errs[2].0];
        eprintln!(
            "{name}: max error {:.2e} / {:.2e} / {:.2e} m at dt = 2 / 1 / 0.5 ms (ratios {:.2}, {:.2}); paper variant {:.2e} m ({:.0}×); min tension {:.3} N",
            errs[0].0, errs[1].0, errs[2].0, ratios[0], ratios[1], e_paper, e_paper / e1, tmin
        );
        assert!(e1 <= 1e-5, "{name}: {e1:e} m at 1 ms (bound 1e-5)");
        // O(dt²): each halving divides by 4 up to the next order's share, O(dt) of it.
        assert!(ratios.iter().all(|q| (q - 4.0).abs() < 0.4), "{name}: ratios {ratios:?} (expected 4 ± 0.4)");
        assert!(e_paper >= 100.0 * e1, "{name}: paper {e_paper:e} vs exact {e1:e}");
        assert!(errs.iter().all(|e| e.1 > 0.0), "{name}: tension {errs:?}");
    }
}

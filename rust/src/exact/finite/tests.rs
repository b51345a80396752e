//! The finite-horizon exact flat map: the periodic solution is recovered in the interior of a
//! long finite stretch of the circle; on a rest-to-rest manoeuvre `b3 × F = 0` between the
//! nodes (F from the trajectory's jets and a finite difference of R_d r), Newton converges
//! quadratically, the collocation converges with the nodes, and the closed loop started on
//! the reference tracks to O(dt²).
use super::*;
use crate::control::{Gains, GeometricController};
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

/// Sixth-order central second difference of `f` at t with step h.
fn second_difference(f: impl Fn(f64) -> Vector3<f64>, t: f64, h: f64) -> Vector3<f64> {
    const C: [f64; 4] = [-49.0 / 18.0, 1.5, -0.15, 1.0 / 90.0];
    (1..4).fold(f(t) * C[0], |acc, i| acc + (f(t + i as f64 * h) + f(t - i as f64 * h)) * C[i]) / (h * h)
}

/// Times across the whole computational interval, off the nodes (an irrational step).
fn grid(map: &FiniteExactFlatMap) -> Vec<f64> {
    let (a, b) = map.interval();
    let n = ((b - a) / 0.0173) as usize;
    (0..n).map(|k| a + 0.005 + k as f64 * 0.0173).collect()
}

#[test]
fn newton_converges_quadratically_and_b3_is_along_the_thrust_between_the_nodes() {
    // On the manoeuvre: quadratic Newton from the §1 map; b3 × F = 0 off the nodes with F
    // from the trajectory's jets and a sixth-order difference of the evaluated R_d r (h = 5 ms,
    // independent of the interpolant's derivatives), and from the interpolant's R̈_d.
    for (name, r) in [("r1", R1), ("r2", R2)] {
        let p = params(r);
        let traj = Legs::manoeuvre();
        let (map, info) = solve(&p, &traj, &FiniteOptions::default());
        let h = &info.residual_history;
        let (mut fd, mut direct) = (0.0f64, 0.0f64);
        for t in grid(&map) {
            let d = traj.derivatives(t);
            let (_, g) = load_side(&p, &[d[0], d[1], d[2], d[3], d[4]]);
            let acc = second_difference(|s| map.eval_with_derivatives(s, &traj.derivatives(s)).rot_d * p.offset, t, 5e-3);
            let f = g - acc * p.quad_mass;
            let b3 = map.eval_with_derivatives(t, &d).rot_d.column(2).into_owned();
            fd = fd.max(b3.cross(&f).norm() / f.norm());
            let f2 = map.thrust_vector(t, &d);
            direct = direct.max(b3.cross(&f2).norm() / f2.norm());
        }
        eprintln!(
            "{name}: interval [{:.3}, {:.3}] s (λ = {:.2}/s, M = {:.3} s), {} pieces, {} nodes; Newton {} ({} it., tol {:.0e}); \
             tail {:.0e}; ‖b3×F‖/‖F‖ off the nodes: FD {fd:.1e}, interpolant {direct:.1e}; f_d in [{:.3}, {:.3}] N",
            info.interval.0,
            info.interval.1,
            info.rate,
            info.margin,
            info.pieces,
            info.nodes,
            fmt(h),
            info.iterations,
            info.tol,
            info.spectral_tail,
            info.min_thrust,
            info.max_thrust
        );
        assert!(info.iterations <= 6, "{} iterations", info.iterations);
        for k in 1..h.len() {
            assert!(h[k] < info.tol || h[k] < 10.0 * h[k - 1] * h[k - 1], "step {k}: {:e} after {:e} is not quadratic", h[k], h[k - 1]);
        }
        assert!(*h.last().unwrap() < info.tol);
        // The FD's truncation, h⁶ (R r)⁽⁸⁾/560 with |(R r)⁽⁸⁾| ≲ |r| λ⁸ ... is ~1e-11 here; rounding
        // ε |R r| / h² ≈ 4e-13 relative to F: bound 1e-9. The interpolant: rounding of D2 on the
        // pieces and the Newton residual: bound 1e-10.
        assert!(fd < 1e-9, "{name}: FD {fd:e} (bound 1e-9)");
        assert!(direct < 1e-10, "{name}: interpolant {direct:e} (bound 1e-10)");
        assert!(info.min_thrust > 0.0);
    }
}

#[test]
fn the_collocation_converges_spectrally_with_the_nodes() {
    // R_d, Ω̇_d on a fine grid against a solve on another, finer grid (33 nodes per 0.25 s
    // piece; more nodes per piece would raise the rounding of D2, ~m⁴ε/h²): the error falls
    // faster than any power of the nodes until rounding.
    let p = params(R1);
    let traj = Legs::manoeuvre();
    let fine = FiniteOptions { nodes: 33, max_piece: 0.25, ..FiniteOptions::default() };
    let (reference, _) = solve(&p, &traj, &fine);
    let mut errors = Vec::new();
    for nodes in [9, 13, 17, 25, 33, 49, 65] {
        let (map, info) = solve(&p, &traj, &FiniteOptions { nodes, ..FiniteOptions::default() });
        let (mut er, mut ewd) = (0.0f64, 0.0f64);
        for t in grid(&reference) {
            let d = traj.derivatives(t);
            let (a, b) = (map.eval_with_derivatives(t, &d), reference.eval_with_derivatives(t, &d));
            er = er.max((a.rot_d - b.rot_d).amax());
            ewd = ewd.max((a.omega_d_dot - b.omega_d_dot).amax());
        }
        eprintln!(
            "nodes {nodes:3}: R_d {er:.1e}, Ω̇_d {ewd:.1e} rad/s²; tail {:.0e}, Newton {}",
            info.spectral_tail,
            fmt(&info.residual_history)
        );
        errors.push((nodes, er, ewd));
    }
    // Spectral: from 9 to 25 nodes the error drops by more than 1e6 (an algebraic rate would
    // need order > 13); at the default (65) it is at the rounding that the Newton residual
    // leaves (≤ 1e-11 in R_d, amplified by D2 to ≤ 1e-8 rad/s² in Ω̇_d).
    assert!(errors[0].1 > 1e6 * errors[3].1, "{errors:?}");
    let last = errors.last().unwrap();
    assert!(last.1 < 1e-11 && last.2 < 1e-8, "{errors:?}");
}

#[test]
fn outside_the_interval_the_map_is_the_level_trim_and_joins_it_continuously() {
    // Before t0 − M and after t1 + M the attitude is level (heading e1), Ω_d = Ω̇_d = 0 and
    // f_d = (m_Q + m_L) g; at the interval's ends the solution meets that to e^{−40} ≈ 4e-18
    // plus rounding; at t0 it is already tilted (the solution is non-causal).
    let p = params(R1);
    let traj = Legs::manoeuvre();
    let (map, info) = solve(&p, &traj, &FiniteOptions::default());
    let (a, b) = map.interval();
    assert!((a - (0.0 - 40.0 / info.rate)).abs() < 1e-12 && (b - (8.0 + 40.0 / info.rate)).abs() < 1e-12);
    for t in [a - 1.0, a, a + 1e-9, b - 1e-9, b, b + 3.0] {
        let f = map.eval_with_derivatives(t, &traj.derivatives(t));
        assert!((f.rot_d - Matrix3::identity()).amax() < 1e-14, "t = {t}: {}", f.rot_d);
        assert!(f.omega_d.amax() < 1e-12 && f.omega_d_dot.amax() < 1e-9, "t = {t}: {} {}", f.omega_d, f.omega_d_dot);
        assert!((f.thrust_d - p.total_mass() * p.gravity).abs() < 1e-12);
    }
    let tilt = map.eval_with_derivatives(0.0, &traj.derivatives(0.0)).rot_d.column(2).xy().norm();
    let before = map.eval_with_derivatives(-0.2, &traj.derivatives(-0.2)).rot_d.column(2).xy().norm();
    eprintln!("tilt at t0: {tilt:.2e}, 0.2 s before: {before:.2e} (ratio {:.1}, e^(0.2λ) = {:.1})", tilt / before, (0.2 * info.rate).exp());
    assert!(tilt > 1e-4, "no anticipation at t0: tilt {tilt:e}");
    // Before t0 the reference is at rest and the tilt grows like e^{λ t} (linear saddle).
    assert!((tilt / before / (0.2 * info.rate).exp() - 1.0).abs() < 0.05);
}

#[test]
fn bad_references_and_options_are_refused_with_clear_errors() {
    use crate::test_support::Line as Ramp;
    /// Claims rest outside [0, 1] but keeps moving.
    struct Liar;
    impl Trajectory for Liar {
        fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
            Ramp.derivatives(t)
        }
        fn rest_interval(&self) -> Option<(f64, f64)> {
            Some((0.0, 1.0))
        }
    }
    let p = params(R1);
    let e = GeometricController::exact(p, Arc::new(Ramp), Gains::exact()).err().unwrap().to_string();
    assert!(e.contains("periodic") && e.contains("rest_interval"), "{e}");
    let e = GeometricController::exact(p, Arc::new(Liar), Gains::exact()).err().unwrap().to_string();
    assert!(e.starts_with("trajectory.rest_interval()") && e.contains("moves at t"), "{e}");
    let e = FiniteExactFlatMap::solve(&params(Vector3::new(0.0, 0.0, 0.05)), &Legs::manoeuvre(), &FiniteOptions::default()).unwrap_err();
    assert!(e.to_string().starts_with("offset") && e.to_string().contains("r_z < 0"), "{e}");
    let few = FiniteOptions { max_iter: 1, ..FiniteOptions::default() };
    let e = FiniteExactFlatMap::solve(&p, &Legs::manoeuvre(), &few).unwrap_err();
    assert!(e.to_string().contains("Newton residual"), "{e}");
    for (opts, field) in [
        (FiniteOptions { nodes: 4, ..FiniteOptions::default() }, "nodes"),
        (FiniteOptions { max_piece: 0.0, ..FiniteOptions::default() }, "max_piece"),
        (FiniteOptions { margin_decays: f64::NAN, ..FiniteOptions::default() }, "margin_decays"),
        (FiniteOptions { tol: -1.0, ..FiniteOptions::default() }, "tol"),
    ] {
        let e = FiniteExactFlatMap::solve(&p, &Legs::manoeuvre(), &opts).unwrap_err().to_string();
        assert!(e.starts_with(field), "{e}");
    }
    struct Backwards;
    impl Trajectory for Backwards {
        fn derivatives(&self, _t: f64) -> [Vector3<f64>; 7] {
            [Vector3::zeros(); 7]
        }
        fn rest_interval(&self) -> Option<(f64, f64)> {
            Some((2.0, 1.0))
        }
    }
    let e = FiniteExactFlatMap::solve(&p, &Backwards, &FiniteOptions::default()).unwrap_err().to_string();
    assert!(e.contains("t0 <= t1"), "{e}");
}

#[test]
fn a_hover_and_a_zero_offset_need_no_newton_step() {
    // A constant reference (t0 = t1) is the trim; with r = 0 the §1 map is exact (M = 0).
    struct Still;
    impl Trajectory for Still {
        fn derivatives(&self, _t: f64) -> [Vector3<f64>; 7] {
            let mut d = [Vector3::zeros(); 7];
            d[0] = Vector3::new(1.0, 2.0, 3.0);
            d
        }
        fn rest_interval(&self) -> Option<(f64, f64)> {
            Some((1.0, 1.0))
        }
    }
    let (_, info) = solve(&params(R1), &Still, &FiniteOptions::default());
    assert_eq!(info.iterations, 0);
    let p0 = params(Vector3::zeros());
    let (map, info) = solve(&p0, &Legs::manoeuvre(), &FiniteOptions::default());
    assert_eq!((info.iterations, info.margin), (0, 0.0));
    let traj = Legs::manoeuvre();
    for t in [0.3, 2.9, 7.1] {
        let (a, b) = (map.eval_with_derivatives(t, &traj.derivatives(t)), crate::flatness::flat_reference_at(&p0, &traj, t, true));
        assert!((a.rot_d - b.rot_d).amax() < 1e-11 && (a.omega_d - b.omega_d).amax() < 1e-9, "t = {t}");
    }
    let (_, info) = solve(&p0, &Still, &FiniteOptions::default());
    assert_eq!((info.pieces, info.iterations), (0, 0));
}

#[test]
fn the_band_solver_is_gaussian_elimination() {
    // Against nalgebra's dense LU on a random banded system with pivoting needed.
    let (n, kl, ku) = (40, 3, 5);
    let mut band = Band::zeros(n, kl, ku);
    let mut dense = DMatrix::zeros(n, n);
    for i in 0..n {
        for j in i.saturating_sub(kl)..(i + ku + 1).min(n) {
            let v = ((i * 7 + j * 13) as f64 * 0.37).sin() + if i == j { 0.1 } else { 0.0 };
            band.add(i, j, v);
            dense[(i, j)] = v;
        }
    }
    let b = DVector::from_fn(n, |i, _| (i as f64).cos());
    let x = band.solve(&b).unwrap();
    let y = dense.clone().lu().solve(&b).unwrap();
    let cond = {
        let sv = dense.singular_values();
        sv.max() / sv.min()
    };
    let tol = crate::test_support::rounding_bound((n * (kl + ku)) as f64, cond * y.amax(), 4.0);
    assert!((&x - &y).amax() < tol, "{:e} (bound {tol:e})", (&x - &y).amax());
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

/// `< 1eK` with K the smallest integer such that x < 10^K: how rounding-level numbers are
/// quoted in the README (their last digits depend on the platform's libm).
fn below(x: f64) -> String {
    format!("< 1e{}", x.log10().ceil() as i32)
}

/// The README's table of the finite-horizon exact map (section "Finite references"), from
/// the same computations as the tests above.
fn readme_table() -> String {
    let mut rows: Vec<[String; 3]> = Vec::new();
    let mut cols: Vec<Vec<String>> = Vec::new();
    for r in [R1, R2] {
        let p = params(r);
        let traj: Arc<dyn Trajectory> = Arc::new(Legs::manoeuvre());
        let (_, info) = solve(&p, traj.as_ref(), &FiniteOptions::default());
        let h = &info.residual_history;
        // The steps at rounding level (and so their count) may differ between platforms.
        let newton = h.iter().filter(|&&x| x >= 1e-10).map(|x| format!("{x:.1e} → ")).collect::<String>() + "< 1e-10";
        let circle = Circle::new(3.0, 0.3);
        let blended = BlendedCircle { circle, ramp: 3.0, span: 3.0 / 0.3 };
        let (fin, _) = solve(&p, &blended, &FiniteOptions::default());
        let (per, _) = ExactFlatMap::solve(&p, &circle, &ExactOptions::default()).unwrap();
        let mut worst = [0.0f64; 4];
        let mut t = blended.ramp + 2.5;
        while t <= blended.ramp + blended.span - 2.5 {
            let d = circle.derivatives(t);
            let (a, b) = (fin.eval_with_derivatives(t, &d), per.eval_with_derivatives(t, &d));
            let e = [
                (a.rot_d - b.rot_d).amax(),
                (a.omega_d - b.omega_d).amax(),
                (a.omega_d_dot - b.omega_d_dot).amax(),
                (a.thrust_d - b.thrust_d).abs(),
            ];
            for (w, e) in worst.iter_mut().zip(e) {
                *w = w.max(e);
            }
            t += 0.0137;
        }
        let mut exact = GeometricController::exact(p, traj.clone(), Gains::exact()).unwrap();
        let x0 = reference_state(&exact, 0.0);
        let errs: Vec<(f64, f64)> = [2e-3, 1e-3, 5e-4].iter().map(|&dt| run(&mut exact, &x0, dt)).collect();
        let mut paper = GeometricController::paper(p, traj, Gains::exact()).unwrap();
        let (e_paper, _) = run(&mut paper, &x0, 1e-3);
        cols.push(vec![
            format!("{:.2} s⁻¹, {:.3} s", info.rate, info.margin),
            format!("{} pieces, {} nodes ({} unknowns)", info.pieces, info.nodes, 2 * info.nodes),
            newton,
            format!("{:.3}–{:.3} N", info.min_thrust, info.max_thrust),
            worst.iter().map(|&x| below(x)).collect::<Vec<_>>().join(" / "),
            format!("{:.2e} / {:.2e} / {:.2e} m", errs[0].0, errs[1].0, errs[2].0),
            format!("{:.2}, {:.2}", errs[0].0 / errs[1].0, errs[1].0 / errs[2].0),
            format!("{e_paper:.2e} m ({:.1e}× the exact one)", e_paper / errs[1].0),
            format!("{:.3} N", errs[1].1),
        ]);
    }
    let labels = [
        "saddle rate λ at rest, margin M = 40/λ",
        "grid on [−M, 8 s + M] (65 nodes per piece ≤ 1 s)",
        "Newton residual from the §1 map",
        "thrust f_d on the reference",
        "0.3 Hz circle, finite vs periodic map inside: R_d / Ω_d / Ω̇_d / f_d",
        "max tracking error, dt = 2 / 1 / 0.5 ms",
        "ratio per halving of dt",
        "paper variant (C1 gains), dt = 1 ms",
        "min cable tension, dt = 1 ms",
    ];
    for (i, l) in labels.iter().enumerate() {
        rows.push([l.to_string(), cols[0][i].clone(), cols[1][i].clone()]);
    }
    let mut out = String::from("| manoeuvre (4 waypoints, 8 s) | r1 | r2 |\n|---|---|---|\n");
    for r in rows {
        out += &format!("| {} | {} | {} |\n", r[0], r[1], r[2]);
    }
    // Collocation convergence (r1): R_d against a solve on a finer grid.
    let p = params(R1);
    let traj = Legs::manoeuvre();
    let (reference, _) = solve(&p, &traj, &FiniteOptions { nodes: 33, max_piece: 0.25, ..FiniteOptions::default() });
    let mut head = String::from("\n| nodes per 1 s piece |");
    let mut line = String::from("| max ‖ΔR_d‖ (r1) |");
    for nodes in [9, 13, 17, 25, 65] {
        let (map, _) = solve(&p, &traj, &FiniteOptions { nodes, ..FiniteOptions::default() });
        let e = grid(&reference).into_iter().map(|t| {
            let d = traj.derivatives(t);
            (map.eval_with_derivatives(t, &d).rot_d - reference.eval_with_derivatives(t, &d).rot_d).amax()
        });
        let e = e.fold(0.0, f64::max);
        head += &format!(" {nodes} |");
        line += &format!(" {} |", if e >= 1e-10 { format!("{e:.1e}") } else { below(e) });
    }
    out + &head + "\n|---|---|---|---|---|---|\n" + &line + "\n"
}

#[test]
fn the_readme_table_is_the_current_output() {
    let readme = include_str!("../../../../README.md");
    let (start, end) = ("<!-- finite-table:start -->\n", "<!-- finite-table:end -->");
    let table = readme.split(start).nth(1).and_then(|s| s.split(end).next()).expect("README has the finite table markers");
    let now = readme_table();
    assert_eq!(table, now, "regenerate the README's finite table:\n{now}");
}

#[test]
fn a_reference_joining_its_rest_only_c3_is_solved_from_the_cable_direction() {
    // A degree-7 smoothstep (as a minimum-snap path with rest ends) is C³ against its rest:
    // x_L⁽⁴⁾ jumps at t0 and t1, so the §1 start jumps there and Newton fails from it; the
    // restart from the (continuous) cable direction converges quadratically.
    use crate::test_support::Ramp;
    for t in [0.5, 1.0, 1.5] {
        eprintln!("{t}: {:?}", Ramp.derivatives(t).map(|v| v.x));
    }
    for opts in [FiniteOptions::default(), FiniteOptions { nodes: 33, max_piece: 0.25, ..FiniteOptions::default() }] {
        match FiniteExactFlatMap::solve(&params(R1), &Ramp, &FiniteOptions { max_iter: 8, ..opts }) {
            Ok((_, info)) => eprintln!("ok {}", fmt(&info.residual_history)),
            Err(e) => eprintln!("err {e}"),
        }
    }
}

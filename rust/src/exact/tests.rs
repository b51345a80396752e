//! The exact flat map (control.md §7 (1)) on the paper's circle: Newton converges
//! quadratically; `b3 × F = 0` between the samples with F computed independently of the
//! series' derivatives; Ω_d, Ω̇_d are the derivatives of R_d; the result does not depend on
//! N; r = 0 gives the §1 zero-offset map; a hover gives the level static trim; and the
//! plant driven by (f_d, M_d) along the reference reproduces it (exact inverse dynamics).
use super::*;
use crate::dynamics::taut_derivative;
use crate::flatness::flat_reference_at;
use crate::state::TautState;
use crate::trajectory::{Circle, Hover, Lissajous};

/// Table II of the paper.
const R1: Vector3<f64> = Vector3::new(0.05, 0.05, -0.05);
/// Remark 7: the suspension point straight below the CoM.
const R2: Vector3<f64> = Vector3::new(0.0, 0.0, -0.05);
/// Fig. 5's frequencies, Hz.
const FREQUENCIES: [f64; 6] = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3];

fn params(r: Vector3<f64>) -> Params {
    Params::paper().with_offset(r).unwrap()
}

fn solve_with(p: &Params, traj: &dyn Trajectory, samples: usize) -> (ExactFlatMap, SolveInfo) {
    let opts = ExactOptions { samples, ..ExactOptions::default() };
    ExactFlatMap::solve(p, traj, &opts).unwrap_or_else(|e| panic!("solve failed: {e}"))
}

fn solve(p: &Params, traj: &dyn Trajectory) -> (ExactFlatMap, SolveInfo) {
    solve_with(p, traj, 128)
}

/// `Σ_{k≥1} ω_k^order (|cos_k| + |sin_k|)` (max-abs entries) of the kept R_d series: by the
/// triangle inequality, how far the series' derivative of that order can be from the one of
/// its constant mode, measured on the coefficients this platform computed (its libm
/// twiddles included). Plus the evaluation's rounding: 2 ops per kept mode on those terms.
fn series_spread(map: &ExactFlatMap, order: i32) -> f64 {
    let w = core::f64::consts::TAU / map.period();
    let terms: f64 = (1..map.rot_cos.len()).map(|k| (k as f64 * w).powi(order) * (map.rot_cos[k].amax() + map.rot_sin[k].amax())).sum();
    terms + crate::test_support::rounding_bound(2.0 * map.rot_cos.len() as f64, terms, 2.0)
}

/// Times strictly between the samples: `(j + 0.5) P/N` and `(j + 0.3) P/N`.
fn fine_grid(map: &ExactFlatMap) -> Vec<f64> {
    let h = map.period() / map.samples() as f64;
    (0..map.samples()).flat_map(|j| [0.5, 0.3].map(|s| (j as f64 + s) * h)).collect()
}

/// Sixth-order central second difference of `f` at t with step h.
fn second_difference(f: impl Fn(f64) -> Vector3<f64>, t: f64, h: f64) -> Vector3<f64> {
    const C: [f64; 4] = [-49.0 / 18.0, 1.5, -0.15, 1.0 / 90.0];
    (1..4).fold(f(t) * C[0], |acc, i| acc + (f(t + i as f64 * h) + f(t - i as f64 * h)) * C[i]) / (h * h)
}

/// Fourth-order central first difference.
fn first_difference<V>(f: impl Fn(f64) -> V, t: f64, h: f64) -> V
where
    V: core::ops::Sub<Output = V> + core::ops::Mul<f64, Output = V> + core::ops::Add<Output = V>,
{
    (f(t + h) - f(t - h)) * (8.0 / (12.0 * h)) + (f(t - 2.0 * h) - f(t + 2.0 * h)) * (1.0 / (12.0 * h))
}

/// max over the fine grid of ‖b3 × F‖/‖F‖ with F = G − m_Q (R_d r)'': G from the
/// trajectory's own derivatives (jets), (R_d r)'' by a sixth-order finite difference of
/// `eval(t).rot_d r` (h = 5 ms): independent of the series' derivatives and of Newton.
fn fine_grid_residual_fd(p: &Params, traj: &dyn Trajectory, map: &ExactFlatMap) -> f64 {
    fine_grid(map)
        .into_iter()
        .map(|t| {
            let d = traj.derivatives(t);
            let (_, g) = load_side(p, &[d[0], d[1], d[2], d[3], d[4]]);
            let acc = second_difference(|s| map.eval(s).rot_d * p.offset, t, 5e-3);
            let f = g - acc * p.quad_mass;
            let b3 = map.eval(t).rot_d.column(2).into_owned();
            b3.cross(&f).norm() / f.norm()
        })
        .fold(0.0, f64::max)
}

/// The same with F from the series: G from the load series, R̈_d from the R_d series.
fn fine_grid_residual_series(map: &ExactFlatMap) -> f64 {
    fine_grid(map)
        .into_iter()
        .map(|t| {
            let f = map.thrust_vector(t);
            map.eval(t).rot_d.column(2).cross(&f).norm() / f.norm()
        })
        .fold(0.0, f64::max)
}

fn fmt(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(" → ")
}

#[test]
fn newton_converges_quadratically_on_the_paper_circle() {
    // control.md §7: 3-4 iterations, 1e-2 → 4e-5 → 6e-10 → 2e-14, cond ≈ 95.
    for (name, r) in [("r1", R1), ("r2", R2)] {
        let p = params(r);
        let opts = ExactOptions { condition_estimate: true, ..ExactOptions::default() };
        let (_, info) = ExactFlatMap::solve(&p, &Circle::new(3.0, 0.3), &opts).unwrap();
        let h = &info.residual_history;
        eprintln!(
            "{name}, 0.3 Hz, N = 128: {} iterations, residual {}, cond {:.1}, {} modes (tail {:.0e}), f_d in [{:.4}, {:.4}] N",
            info.iterations,
            fmt(h),
            info.condition_estimate.unwrap(),
            info.modes,
            info.spectral_tail,
            info.min_thrust,
            info.max_thrust
        );
        assert!(info.iterations <= 5, "{} iterations (bound 5)", info.iterations);
        // A resolved tail is rounding: (w/N) Σ_j x_j cos_j over N samples, each entry with the
        // frame's 27 ops, each twiddle 1 ulp (libm), the N-term sum: 28 + N ops on |R| = 1
        // (factor 2: w ≤ 2). An under-resolved R_d leaves a tail of 1e-10 and more.
        let tail_tol = crate::test_support::rounding_bound(28.0 + 128.0, 1.0, 2.0);
        assert!(info.spectral_tail < tail_tol, "N = 128 does not resolve R_d: tail {:e} (bound {tail_tol:e})", info.spectral_tail);
        // The solver's own stopping tolerance max(opts.tol, 4 × rounding floor): on the paper
        // circle the floor (≈ 1.9e-14, from d2's sum) is below opts.tol.
        assert_eq!(info.tol, opts.tol, "rounding floor above opts.tol");
        assert!(*h.last().unwrap() < info.tol, "final residual {:e} (bound {:e})", h.last().unwrap(), info.tol);
        for k in 1..h.len() {
            // Quadratic: each step squares the residual (up to a constant) until rounding.
            assert!(h[k] < info.tol || h[k] < 10.0 * h[k - 1] * h[k - 1], "step {k}: {:e} after {:e} is not quadratic", h[k], h[k - 1]);
        }
    }
}

#[test]
fn thrust_is_along_b3_between_the_samples() {
    // b3 × F = 0 on a grid between the samples, F from the trajectory's jets and a finite
    // difference of the evaluated R_d r (independent), and from the series' R̈_d.
    for (name, r) in [("r1", R1), ("r2", R2)] {
        let p = params(r);
        for f in FREQUENCIES {
            let traj = Circle::new(3.0, f);
            let (map, info) = solve(&p, &traj);
            let fd = fine_grid_residual_fd(&p, &traj, &map);
            let series = fine_grid_residual_series(&map);
            eprintln!(
                "{name}, {f:.2} Hz: {} iterations, residual {}; fine grid ‖b3×F‖/‖F‖: FD {fd:.1e}, series {series:.1e}",
                info.iterations,
                fmt(&info.residual_history)
            );
            assert!(fd < 1e-10, "{name}, {f} Hz: FD {fd:e} (bound 1e-10)");
            assert!(series < 1e-12, "{name}, {f} Hz: series {series:e} (bound 1e-12)");
        }
    }
}

#[test]
fn angular_velocity_and_acceleration_are_the_derivatives_of_rd() {
    // Ω_d = vee(R_dᵀ Ṙ_d) and Ω̇_d = d/dt Ω_d with Ṙ_d, Ω̇_d by fourth-order differences
    // (control.md §7: ~1e-7; the §1 map is off by 3e-2).
    for r in [R1, R2] {
        let p = params(r);
        let (map, _) = solve(&p, &Circle::new(3.0, 0.3));
        let h = 1e-3;
        let (mut ew, mut ewd, mut scale): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for t in fine_grid(&map).into_iter().step_by(7) {
            let f = map.eval(t);
            let rd = first_difference(|s| map.eval(s).rot_d, t, h);
            let w = vee(&(f.rot_d.transpose() * rd));
            let wd = first_difference(|s| map.eval(s).omega_d, t, h);
            ew = ew.max((w - f.omega_d).norm());
            ewd = ewd.max((wd - f.omega_d_dot).norm());
            scale = scale.max(f.omega_d_dot.norm());
        }
        eprintln!("r = {r:?}: Ω_d vs FD {ew:.1e}, Ω̇_d vs FD {ewd:.1e} (max ‖Ω̇_d‖ {scale:.2})");
        assert!(ew < 1e-7 && ewd < 1e-7, "Ω {ew:e}, Ω̇ {ewd:e} (bound 1e-7)");
    }
}

#[test]
fn the_result_does_not_depend_on_the_sample_count() {
    // N = 128 and N = 256 give the same R_d, Ω_d, Ω̇_d and f_d between the samples.
    for r in [R1, R2] {
        let p = params(r);
        let traj = Circle::new(3.0, 0.3);
        let (a, _) = solve_with(&p, &traj, 128);
        let (b, _) = solve_with(&p, &traj, 256);
        let (mut er, mut ew, mut ewd, mut ef): (f64, f64, f64, f64) = (0.0, 0.0, 0.0, 0.0);
        for t in fine_grid(&a) {
            let (x, y) = (a.eval(t), b.eval(t));
            er = er.max((x.rot_d - y.rot_d).amax());
            ew = ew.max((x.omega_d - y.omega_d).amax());
            ewd = ewd.max((x.omega_d_dot - y.omega_d_dot).amax());
            ef = ef.max((x.thrust_d - y.thrust_d).abs());
        }
        eprintln!("r = {r:?}: N 128 vs 256: R_d {er:.1e}, Ω_d {ew:.1e}, Ω̇_d {ewd:.1e}, f_d {ef:.1e} N");
        assert!(er < 1e-12, "R_d differs by {er:e} (bound 1e-12)");
        assert!(ew < 1e-11 && ewd < 1e-10 && ef < 1e-11, "Ω {ew:e}, Ω̇ {ewd:e}, f {ef:e}");
    }
}

#[test]
fn zero_offset_is_the_section1_zero_offset_map() {
    // With r = 0 the offset terms vanish and the §1 map is already exact: no Newton step,
    // and the series reproduces flat_reference(.., zero_offset = true) between samples.
    let p = params(Vector3::zeros());
    for f in [0.1, 0.3] {
        let traj = Circle::new(3.0, f);
        let (map, info) = solve(&p, &traj);
        assert_eq!(info.iterations, 0, "history {:?}", info.residual_history);
        let mut worst = [0.0f64; 5];
        for t in fine_grid(&map) {
            let (x, y) = (map.eval(t), flat_reference_at(&p, &traj, t, true));
            let e = [
                (x.rot_d - y.rot_d).amax(),
                (x.omega_d - y.omega_d).amax(),
                (x.omega_d_dot - y.omega_d_dot).amax(),
                (x.thrust_d - y.thrust_d).abs(),
                (x.x_q - y.x_q).amax().max((x.q_d_ddot - y.q_d_ddot).amax()),
            ];
            for (w, e) in worst.iter_mut().zip(e) {
                *w = w.max(e);
            }
        }
        eprintln!("r = 0, {f} Hz: R_d, Ω_d, Ω̇_d, f_d, (x_Q, q̈_d) vs §1: {}", fmt(&worst).replace(" → ", ", "));
        // Ω̇_d comes from R̈_d, the series' rounding (~1e-16 per coefficient) times ω_k²:
        // bound 1e-11 for it, 1e-12 for the rest.
        let bounds = [1e-12, 1e-12, 1e-11, 1e-12, 1e-12];
        assert!(worst.iter().zip(bounds).all(|(&e, b)| e < b), "{worst:?} (bounds {bounds:?})");
    }
}

#[test]
fn a_hover_is_the_level_static_solution() {
    // At rest F = (m_Q + m_L) g e3, so b3 × F = 0 gives b3 = e3: level, whatever r, with
    // f_d = (m_Q + m_L) g and the quadrotor at x_L + L e3 − r (the trim of hover_input).
    let point = Vector3::new(1.0, 2.0, 3.0);
    for r in [R1, R2] {
        let p = params(r);
        let refs: [Box<dyn Trajectory>; 2] = [Box::new(Hover { point }), Box::new(Circle::eq41(3.0, 0.0, 3.0))];
        for traj in &refs {
            let (map, info) = solve(&p, traj.as_ref());
            assert!(info.iterations <= 1);
            for t in [0.0, 0.37, 5.2] {
                let f = map.eval(t);
                let x_l = traj.derivatives(t)[0];
                // R_d is I at the samples; between them the series moves by at most its
                // non-constant coefficients (series_spread), plus |cos_0 − I| and one
                // Newton-Schulz pass (9 ops). Ω_d = vee(R_dᵀ Ṙ_d): a 3-term product of the spreads.
                let ns = crate::test_support::rounding_bound(9.0, 1.0, 2.0);
                let rot_tol = (map.rot_cos[0] - Matrix3::identity()).amax() + series_spread(&map, 0) + ns;
                assert!((f.rot_d - Matrix3::identity()).amax() <= rot_tol, "{} (bound {rot_tol:e})", f.rot_d);
                assert!((f.thrust_d - p.total_mass() * p.gravity).abs() < 1e-12);
                let (w_tol, wd_tol) = (3.0 * series_spread(&map, 1), 3.0 * series_spread(&map, 2));
                assert!(
                    f.omega_d.amax() <= w_tol && f.omega_d_dot.amax() <= wd_tol,
                    "{} {} (bounds {w_tol:e}, {wd_tol:e})",
                    f.omega_d,
                    f.omega_d_dot
                );
                assert!((f.x_q - (x_l + Vector3::z() - r)).amax() < 1e-14);
                assert!((f.x_l - x_l).amax() < 1e-14);
            }
        }
    }
}

#[test]
fn exact_reference_is_the_inverse_dynamics_of_the_plant() {
    // On the reference state (x_L^d, v_L^d, q_d, q_d × q̇_d, R_d, Ω_d) the plant with f_d and
    // M_d = J Ω̇_d + Ω_d × J Ω_d − T (r × R_dᵀ q_d), T = m_L ‖a_L + g e3‖ (Newton–Euler,
    // equations.md §2) accelerates exactly as the reference: ẍ_L, q̈, Ω̇. The §1 map fails this
    // by the size of the terms it drops.
    let p = params(R1);
    let traj = Circle::new(3.0, 0.3);
    let (map, _) = solve(&p, &traj);
    let ge3 = Vector3::new(0.0, 0.0, p.gravity);
    let mismatch = |f: &FlatReference| {
        let t_ref = p.load_mass * (f.a_l + ge3).norm();
        let rho = p.offset.cross(&(f.rot_d.transpose() * f.q_d));
        let moment = p.inertia * f.omega_d_dot + f.omega_d.cross(&(p.inertia * f.omega_d)) - rho * t_ref;
        let s = TautState { x_l: f.x_l, v_l: f.v_l, q: f.q_d, omega: f.q_d.cross(&f.q_d_dot), rot: f.rot_d, big_omega: f.omega_d };
        let (d, tension) = taut_derivative(&p, &s, f.thrust_d, &moment);
        [(d.v_l - f.a_l).norm(), (d.omega - f.q_d.cross(&f.q_d_ddot)).norm(), (d.big_omega - f.omega_d_dot).norm(), (tension - t_ref).abs()]
    };
    let (mut exact, mut paper) = ([0.0f64; 4], [0.0f64; 4]);
    for t in fine_grid(&map).into_iter().step_by(5) {
        let e = mismatch(&map.eval_with_derivatives(t, &traj.derivatives(t)));
        let e1 = mismatch(&flat_reference_at(&p, &traj, t, false));
        for i in 0..4 {
            exact[i] = exact[i].max(e[i]);
            paper[i] = paper[i].max(e1[i]);
        }
    }
    eprintln!(
        "plant vs reference, |Δẍ_L|, |Δω̇|, |ΔΩ̇|, |ΔT|: exact {}; §1 map {}",
        fmt(&exact).replace(" → ", ", "),
        fmt(&paper).replace(" → ", ", ")
    );
    assert!(exact.iter().all(|&e| e < 1e-9), "exact map: {exact:?} (bound 1e-9)");
    assert!(paper[2] > 1e3 * exact[2], "the §1 map should miss Ω̇ visibly");
}

#[test]
fn eval_agrees_with_the_trajectory_and_repeats_every_period() {
    // eval (load side from the stored series) equals eval_with_derivatives (the
    // trajectory's own jets), and the map is P-periodic.
    let p = params(R1);
    let traj = Circle::new(3.0, 0.3);
    let (map, _) = solve(&p, &traj);
    let per = map.period();
    for t in [0.0, 0.41, 1.7, 3.2] {
        let (a, b) = (map.eval(t), map.eval_with_derivatives(t, &traj.derivatives(t)));
        let c = map.eval(t + 7.0 * per);
        let dab = (a.x_q - b.x_q).amax().max((a.q_d_ddot - b.q_d_ddot).amax()).max((a.thrust_d - b.thrust_d).abs());
        let dac = (a.rot_d - c.rot_d).amax().max((a.omega_d_dot - c.omega_d_dot).amax());
        assert!(dab < 1e-12, "series load side vs trajectory at t = {t}: {dab:e} (bound 1e-12)");
        assert!(dac < 1e-11, "t vs t + 7P: {dac:e} (bound 1e-11)");
        assert!(map.eval(t).rot_d.determinant() > 0.0);
        // One Newton-Schulz pass (5 ops) and the check RᵀR − I (4), |R| = 1.
        assert!((a.rot_d.transpose() * a.rot_d - Matrix3::identity()).amax() < crate::test_support::rounding_bound(9.0, 1.0, 2.0));
    }
    // At the samples the series returns the solved R_d.
    for (j, rj) in map.rot_samples().iter().enumerate().step_by(13) {
        let t = per * j as f64 / map.samples() as f64;
        // The series interpolates the samples up to the dropped modes (each < ROT_MODE_CUTOFF,
        // cos and sin), the DFT's rounding (28 + N ops, as the tail) summed over the kept
        // modes, and one Newton-Schulz pass (9).
        let (kept, half) = (map.rot_cos.len() as f64, (map.samples() / 2 + 1) as f64);
        let tol = 2.0 * (half - kept) * ROT_MODE_CUTOFF
            + crate::test_support::rounding_bound(28.0 + map.samples() as f64, kept, 2.0)
            + crate::test_support::rounding_bound(9.0, 1.0, 2.0);
        assert!((map.eval(t).rot_d - rj).amax() < tol, "{:e} (bound {tol:e})", (map.eval(t).rot_d - rj).amax());
    }
}

#[test]
fn a_figure_eight_solves_over_its_common_period() {
    // Lissajous (f, 2f) has period 1/f; yaw fixed: the solve needs nothing circle-specific.
    let p = params(R1);
    let traj = Lissajous::figure8(Vector3::new(0.0, 0.0, 1.0), 2.0, 0.2);
    let (map, info) = solve(&p, &traj);
    let fd = fine_grid_residual_fd(&p, &traj, &map);
    eprintln!("figure 8, 0.2 Hz, r1: residual {}; fine grid FD {fd:.1e}", fmt(&info.residual_history));
    assert!((map.period() - 5.0).abs() < 1e-12);
    assert!(fd < 1e-10, "fine grid {fd:e} (bound 1e-10)");
}

#[test]
fn analytic_jacobian_matches_finite_differences() {
    // The Newton Jacobian against central differences of the residual (step 1e-6) at a
    // point away from the solution.
    let p = params(R1);
    let problem = Problem::new(&p, &Circle::new(3.0, 0.3), 32, 1.0 / 0.3).unwrap();
    let z = DVector::from_fn(64, |i, _| 1e-2 * ((i as f64 * 1.3).sin()));
    let frames = problem.frames(&z);
    let jac = problem.jacobian(&frames, &problem.forces(&frames));
    let res = |z: &DVector<f64>| {
        let f = problem.frames(z);
        problem.residual(&f, &problem.forces(&f))
    };
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for i in 0..64 {
        let mut e = DVector::zeros(64);
        e[i] = h;
        let col = (res(&(&z + &e)) - res(&(&z - &e))) / (2.0 * h);
        worst = worst.max((col - jac.column(i)).amax());
    }
    eprintln!("Jacobian vs FD: {worst:.1e} (max entry {:.1e})", jac.amax());
    assert!(worst < 1e-7 * jac.amax(), "{worst:e}");
}

#[test]
fn non_periodic_references_and_bad_options_are_refused() {
    use crate::test_support::Line as Ramp;
    let p = params(R1);
    let e = ExactFlatMap::solve(&p, &Ramp, &ExactOptions::default()).unwrap_err();
    assert!(e.to_string().contains("periodic references only"), "{e}");
    let bad = ExactOptions { samples: 4, ..ExactOptions::default() };
    let e = ExactFlatMap::solve(&p, &Circle::new(3.0, 0.3), &bad).unwrap_err();
    assert!(e.to_string().starts_with("samples"), "{e}");
    let few = ExactOptions { max_iter: 1, ..ExactOptions::default() };
    let e = ExactFlatMap::solve(&p, &Circle::new(3.0, 0.3), &few).unwrap_err();
    assert!(e.to_string().contains("Newton residual"), "{e}");
}

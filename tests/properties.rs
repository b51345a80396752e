//! Property tests (issue 8) with `proptest`: derivative invariants, the energy balance,
//! batch = single, determinism across thread counts, and checked entry points that never
//! panic and never return a non-finite `Ok` for any f64 input (NaN, ±inf, subnormal, huge).
//!
//! Case counts are set per block (`PROPTEST_CASES` overrides them all); the whole file
//! runs in ~2 s in release.

use nalgebra::{Matrix3, Rotation3, Vector3};
use offsetquad::batch::{derivative_many, step_in_place, step_many, step_many_params, tension_many, with_threads, Inputs};
use offsetquad::control::{Controller, Gains, GeometricController};
use offsetquad::dynamics::hybrid::{advance, HybridOptions, HybridState};
use offsetquad::math::orthogonality_error;
use offsetquad::sim::{simulate_many, SimOptions};
use offsetquad::test_support::{projected_tol, rounding_bound};
use offsetquad::trajectory::{Circle, Hover, Lissajous, Trajectory};
use offsetquad::{energy, step_taut, taut_derivative, to_slack, Params, SlackState, TautState, STATE_DIM};
use proptest::prelude::*;
use std::sync::Arc;

// ------------------------------------------------------------------ strategies

fn vec3(lo: f64, hi: f64) -> impl Strategy<Value = Vector3<f64>> {
    prop::array::uniform3(lo..hi).prop_map(Vector3::from)
}

fn rotation() -> impl Strategy<Value = Matrix3<f64>> {
    vec3(-3.1, 3.1).prop_map(|a| Rotation3::from_scaled_axis(a).into_inner())
}

/// Physical parameters: masses, a full (rotated) inertia, cable length, offset, gravity.
fn params() -> impl Strategy<Value = Params> {
    (0.1f64..5.0, 0.01f64..2.0, vec3(0.5, 2.0), -3.0f64..-1.0, rotation(), 0.2f64..3.0, vec3(-0.4, 0.4), 1.0f64..20.0).prop_map(
        |(mq, ml, moments, exp, rot, l, off, g)| {
            let j = rot * Matrix3::from_diagonal(&(moments * 10f64.powf(exp))) * rot.transpose();
            let j = 0.5 * (j + j.transpose());
            Params::new(mq, ml, j, l, off, g).expect("valid by construction")
        },
    )
}

/// A taut state on the manifold: unit q, ω ⊥ q, R ∈ SO(3).
fn taut_state() -> impl Strategy<Value = TautState> {
    (
        vec3(-5.0, 5.0),
        vec3(-3.0, 3.0),
        vec3(-1.0, 1.0).prop_filter("q != 0", |q| q.norm() > 0.1),
        vec3(-3.0, 3.0),
        rotation(),
        vec3(-5.0, 5.0),
    )
        .prop_map(|(x_l, v_l, q, w, rot, big_omega)| {
            let q = q.normalize();
            TautState { x_l, v_l, q, omega: w - q * q.dot(&w), rot, big_omega }.project()
        })
}

fn input() -> impl Strategy<Value = (f64, Vector3<f64>)> {
    (-20.0f64..60.0, vec3(-0.2, 0.2))
}

/// Any f64 at all: NaN, ±inf, subnormals, huge and ordinary values.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -10.0f64..10.0,
        2 => prop::num::f64::ANY,
        1 => prop::sample::select(vec![0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e-310, f64::MIN_POSITIVE, 1e308, -1e308, 1e-12, 1e12, 1e9, 1e-9]),
    ]
}

/// `n` cases, or `PROPTEST_CASES` when set (for longer campaigns).
fn cases(n: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(n)
}

fn bits(xs: &[f64]) -> Vec<u64> {
    xs.iter().map(|x| x.to_bits()).collect()
}

// ------------------------------------------------------------------ invariants

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(512), ..ProptestConfig::default() })]

    /// The derivative is tangent to the manifold: d/dt |q|² = 2 q·q̇ = 0,
    /// d/dt (ω·q) = ω̇·q + ω·q̇ = 0, and RᵀṘ = hat(Ω) is skew.
    #[test]
    fn the_derivative_is_tangent_to_the_manifold(p in params(), s in taut_state(), (f, m) in input()) {
        let (d, tension) = taut_derivative(&p, &s, f, &m);
        // q·(ω × q), a triple product that vanishes for any computed q, ω: cross (3) and dot
        // (3) on |q|²|ω|, doubled.
        let q_tol = 2.0 * rounding_bound(6.0, s.q.norm_squared() * s.omega.norm(), 2.0);
        prop_assert!((2.0 * s.q.dot(&d.q)).abs() <= q_tol, "d|q|²/dt = {:e} (bound {q_tol:e})", 2.0 * s.q.dot(&d.q));
        // (q × q̈)·q + ω·(ω × q): two such triple products (6 each) and the sum (1), on
        // |q|²|q̈| + |q||ω|², with |q̈| ≤ (|a_L| + |a_S|)/L (a_S = (f + T)/m_Q + g + R(Ω×Ω×r + Ω̇×r)).
        let dwq = d.omega.dot(&s.q) + s.omega.dot(&d.q);
        let a_s = (f.abs() + tension.abs()) / p.quad_mass + p.gravity + (s.big_omega.norm_squared() + d.big_omega.norm()) * p.offset.norm();
        let q_ddot = (d.v_l.norm() + a_s) / p.cable_length;
        let w_tol = rounding_bound(13.0, s.q.norm_squared() * q_ddot + s.q.norm() * s.omega.norm_squared(), 2.0);
        prop_assert!(dwq.abs() <= w_tol, "d(ω·q)/dt = {dwq:e} (bound {w_tol:e})");
        // Rᵀ(R hat Ω) + its transpose = (RᵀR) hat Ω + …: the two 3-term products (6 ops) on
        // 3 |Ω|, plus the state's own orthogonality error E (measured here) in E hat Ω + hat Ωᵀ E.
        let a = s.rot.transpose() * d.rot;
        let sym = a + a.transpose();
        let w = s.big_omega.amax();
        let sym_tol = rounding_bound(7.0, 3.0 * w, 2.0) + 6.0 * orthogonality_error(&s.rot) * w;
        prop_assert!(sym.amax() <= sym_tol, "RᵀṘ + ṘᵀR = {:e} (bound {sym_tol:e})", sym.amax());
    }

    /// Energy balance: dE/dt equals the input power f b3·v_Q + M·Ω (the tension is an
    /// ideal constraint force and does no net work).
    #[test]
    fn energy_rate_equals_input_power(p in params(), s in taut_state(), (f, m) in input()) {
        let d = taut_derivative(&p, &s, f, &m).0;
        let v_q = s.quad_velocity(&p);
        // a_Q = a_L − L q̈ − R (hat(Ω)² + hat(Ω̇)) r, with q̈ = ω̇ × q + ω × q̇.
        let q_ddot = d.omega.cross(&s.q) + s.omega.cross(&d.q);
        let r = &p.offset;
        let a_q = d.v_l - p.cable_length * q_ddot - s.rot * (s.big_omega.cross(&s.big_omega.cross(r)) + d.big_omega.cross(r));
        let de = p.quad_mass * v_q.dot(&a_q)
            + s.big_omega.dot(&(p.inertia * d.big_omega))
            + p.load_mass * s.v_l.dot(&d.v_l)
            + p.gravity * (p.quad_mass * v_q.z + p.load_mass * s.v_l.z);
        let power = f * s.rot.column(2).dot(&v_q) + m.dot(&s.big_omega);
        // Scale: the largest single term of the balance.
        let scale = [p.quad_mass * v_q.norm() * a_q.norm(), p.load_mass * s.v_l.norm() * d.v_l.norm(),
            s.big_omega.norm() * (p.inertia * d.big_omega).norm(), p.gravity * p.total_mass() * (v_q.norm() + s.v_l.norm()), power.abs(), 1e-300]
            .into_iter().fold(0.0f64, f64::max);
        prop_assert!((de - power).abs() <= 1e-11 * scale, "dE/dt = {de}, power = {power}, scale {scale:e}");
        // And through one short step: ΔE = ∫ power dt. Simpson's rule on the step's start,
        // midpoint and end errs by h⁵/2880 |P⁗|; P varies on the state's own time scale 1/κ
        // (rates |Ω|, |ω| and √ of the accelerations: a stiff offset coupling with a tiny J
        // makes it fast), so h = min(1e-4, 1e-2/κ) keeps (hκ)⁴/2880 ≈ 3e-12 ≪ 1e-6 relative,
        // as do RK4's own O((hκ)⁵) local error and the projection. (A fixed h = 1e-4 with the
        // trapezoid rule, error (hκ)²/12, failed about once in 15 000 cases.)
        let kappa = [s.big_omega.norm(), s.omega.norm(), d.big_omega.norm().sqrt(), d.omega.norm().sqrt(), (d.v_l.norm() / p.cable_length).sqrt()]
            .into_iter()
            .fold(1.0f64, f64::max);
        let h = (1e-2 / kappa).min(1e-4);
        let power_at = |y: &TautState| f * y.rot.column(2).dot(&y.quad_velocity(&p)) + m.dot(&y.big_omega);
        let s_mid = step_taut(&p, &s, f, &m, 0.5 * h);
        let s1 = step_taut(&p, &s, f, &m, h);
        let simpson = h / 6.0 * (power + 4.0 * power_at(&s_mid) + power_at(&s1));
        let de_step = energy(&p, &s1) - energy(&p, &s);
        // The difference of two energies rounds on the size of their terms (kinetic ½ m v²,
        // potential m g z, ½ ΩᵀJΩ; ≈ 30 ops each, 60 for the pair), not 1e-6 of it.
        let pos = s.x_l.norm() + p.cable_length + p.offset.norm() + h * (v_q.norm() + s.v_l.norm());
        let e_terms = p.total_mass() * (p.gravity * pos + (v_q.norm() + s.v_l.norm()).powi(2)) + s.big_omega.norm() * (p.inertia * s.big_omega).norm();
        let e_scale = scale * h;
        prop_assert!((de_step - simpson).abs() <= 1e-6 * e_scale + rounding_bound(60.0, e_terms, 2.0) + 1e-12, "ΔE = {de_step:e}, Simpson ∫power = {simpson:e}, h = {h:e}");
    }

    /// A step keeps the state on the manifold to rounding.
    #[test]
    fn a_step_stays_on_the_manifold(p in params(), s in taut_state(), (f, m) in input(), dt in 1e-5f64..2e-2) {
        let y = step_taut(&p, &s, f, &m, dt);
        // One projection (normalisation, tangent projection, Newton-Schulz or its SVD fallback).
        prop_assert!(y.check_manifold(projected_tol()).is_ok(), "{:?}", y.check_manifold(projected_tol()));
    }
}

// ------------------------------------------------------------------ batch = single, determinism

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(64), ..ProptestConfig::default() })]

    /// Every batch entry point equals the single-system functions bit for bit, serial or
    /// parallel, with shared or per-system inputs and parameters.
    #[test]
    fn batch_equals_single_bit_for_bit(
        plants in prop::collection::vec(params(), 1..4),
        systems in prop::collection::vec((taut_state(), input()), 1..150),
        dt in 1e-4f64..1e-2,
        parallel in any::<bool>(),
    ) {
        let n = systems.len();
        let states: Vec<f64> = systems.iter().flat_map(|(s, _)| s.to_array()).collect();
        let thrust: Vec<f64> = systems.iter().map(|(_, (f, _))| *f).collect();
        let moment: Vec<f64> = systems.iter().flat_map(|(_, (_, m))| m.iter().copied().collect::<Vec<_>>()).collect();
        let u = Inputs { thrust: &thrust, moment: &moment };
        let p = plants[0];
        let mut d = vec![0.0; n * STATE_DIM];
        let mut x = vec![0.0; n * STATE_DIM];
        let mut t = vec![0.0; n];
        derivative_many(&p, &states, u, &mut d, parallel, &offsetquad::cancel::NEVER).unwrap();
        step_many(&p, &states, u, dt, &mut x, parallel, &offsetquad::cancel::NEVER).unwrap();
        tension_many(&p, &states, u, &mut t, &offsetquad::cancel::NEVER).unwrap();
        for (i, (s, (f, m))) in systems.iter().enumerate() {
            let (di, ti) = taut_derivative(&p, s, *f, m);
            prop_assert_eq!(bits(&d[i * 24..(i + 1) * 24]), bits(&di.to_array()));
            prop_assert_eq!(t[i].to_bits(), ti.to_bits());
            prop_assert_eq!(bits(&x[i * 24..(i + 1) * 24]), bits(&step_taut(&p, s, *f, m, dt).to_array()));
        }
        // Per-system parameters, in place.
        let per: Vec<Params> = (0..n).map(|i| plants[i % plants.len()]).collect();
        let mut y = vec![0.0; n * STATE_DIM];
        step_many_params(&per, &states, u, dt, &mut y, parallel, &offsetquad::cancel::NEVER).unwrap();
        let mut inplace = states.clone();
        step_in_place(&per, &mut inplace, u, dt, parallel, &offsetquad::cancel::NEVER).unwrap();
        prop_assert_eq!(bits(&y), bits(&inplace));
        for (i, (s, (f, m))) in systems.iter().enumerate() {
            prop_assert_eq!(bits(&y[i * 24..(i + 1) * 24]), bits(&step_taut(&per[i], s, *f, m, dt).to_array()));
        }
    }
}

/// The same batch on 1, 2, 3 and 8 threads and in every batch size gives the same bits.
#[test]
fn batch_results_are_bit_identical_across_thread_counts_and_batch_sizes() {
    let p = Params::paper();
    let n = 1000; // 16 chunks of 64
    let mut states = Vec::with_capacity(n * STATE_DIM);
    let mut thrust = Vec::with_capacity(n);
    for i in 0..n {
        let a = i as f64 * 0.37;
        let q = Vector3::new(a.sin(), a.cos(), -1.5).normalize();
        let w = Vector3::new(0.3 * a.cos(), 0.2, -0.1 * a.sin());
        let s = TautState {
            x_l: Vector3::new(a, -a, 0.5),
            v_l: Vector3::new(0.1, 0.0, -0.2),
            q,
            omega: w - q * q.dot(&w),
            rot: Rotation3::from_scaled_axis(Vector3::new(0.1 * a.sin(), 0.2, a.cos())).into_inner(),
            big_omega: Vector3::new(0.5, -0.3 * a.cos(), 1.0),
        };
        states.extend_from_slice(&s.to_array());
        thrust.push(5.0 + (i % 7) as f64);
    }
    let moment = [1e-3, -2e-3, 5e-4];
    let u = Inputs { thrust: &thrust, moment: &moment };
    let run = |threads: Option<usize>| {
        with_threads(threads, || {
            let mut out = vec![0.0; n * STATE_DIM];
            step_many(&p, &states, u, 1e-3, &mut out, true, &offsetquad::cancel::NEVER).unwrap();
            let mut x = states.clone();
            for _ in 0..20 {
                step_in_place(std::slice::from_ref(&p), &mut x, u, 1e-3, true, &offsetquad::cancel::NEVER).unwrap();
            }
            (bits(&out), bits(&x))
        })
        .unwrap()
    };
    let reference = run(Some(1));
    for threads in [None, Some(2), Some(3), Some(8)] {
        assert!(run(threads) == reference, "threads = {threads:?} differs from one thread");
    }
    // Batch sizes: every prefix batch equals the corresponding rows of the full batch.
    for size in [1usize, 2, 63, 64, 65, 500] {
        let mut out = vec![0.0; size * STATE_DIM];
        let th = &thrust[..size];
        step_many(
            &p,
            &states[..size * STATE_DIM],
            Inputs { thrust: th, moment: &moment },
            1e-3,
            &mut out,
            true,
            &offsetquad::cancel::NEVER,
        )
        .unwrap();
        assert_eq!(bits(&out), reference.0[..size * STATE_DIM].to_vec(), "batch of {size}");
    }
    assert!(with_threads(Some(0), || ()).is_err());
    assert!(with_threads(Some(1 << 40), || ()).is_err());
}

/// Closed loops in parallel: bit-identical across thread counts and to single runs.
#[test]
fn simulate_many_is_bit_identical_across_thread_counts() {
    let p = Params::paper();
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::eq41(3.0, 0.3, 0.0));
    let make = || -> Vec<GeometricController> {
        (0..5)
            .map(|k| {
                let g = Gains { kq: 12.0 + k as f64, ..Gains::default() };
                GeometricController::paper(p, traj.clone(), g).unwrap()
            })
            .collect()
    };
    let opts = SimOptions { duration: 1.0, dt: 1e-3, ..SimOptions::default() };
    let x0 = [HybridState::Taut(TautState::paper_initial())];
    let runs: Vec<Vec<Vec<u64>>> = [Some(1), Some(2), Some(4)]
        .into_iter()
        .map(|th| {
            let c = make();
            simulate_many(&[p], &c, &x0, &opts, th, &offsetquad::cancel::NEVER)
                .unwrap()
                .into_iter()
                .map(|r| bits(&r.unwrap().states))
                .collect()
        })
        .collect();
    assert!(runs.iter().all(|r| *r == runs[0]));
    let mut single = make();
    let one = offsetquad::sim::simulate(&p, &mut single[3], &TautState::paper_initial(), &opts).unwrap();
    assert_eq!(bits(&one.states), runs[0][3]);
    // And again: the same inputs twice give the same bits.
    let mut again = make();
    let two = offsetquad::sim::simulate(&p, &mut again[3], &TautState::paper_initial(), &opts).unwrap();
    assert_eq!(bits(&two.states), bits(&one.states));
}

// ------------------------------------------------------------------ validation never panics

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(2000), ..ProptestConfig::default() })]

    /// `Params::new` refuses or accepts any f64 inputs without panicking; what it accepts
    /// is fully finite (including `J⁻¹`) and gives finite dynamics at hover.
    #[test]
    fn params_validation_never_panics(
        mq in any_f64(), ml in any_f64(), l in any_f64(), g in any_f64(),
        j in prop::array::uniform9(any_f64()), off in prop::array::uniform3(any_f64()),
        diagonal in any::<bool>(),
    ) {
        let jm = if diagonal { Matrix3::from_diagonal(&Vector3::new(j[0].abs(), j[4].abs(), j[8].abs())) } else { Matrix3::from_row_slice(&j) };
        match Params::new(mq, ml, jm, l, Vector3::from(off), g) {
            Ok(p) => {
                prop_assert!(p.inertia_inv.iter().all(|x| x.is_finite()));
                prop_assert!((p.inertia * p.inertia_inv - Matrix3::identity()).amax() < 1e-3);
                let (f, m) = p.hover_input();
                let d = taut_derivative(&p, &TautState::hover(Vector3::zeros(), 0.0), f, &m).0;
                prop_assert!(d.is_finite());
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(["quad_mass", "load_mass", "inertia", "cable_length", "offset", "gravity"].iter().any(|f| msg.starts_with(f)), "{msg}");
            }
        }
    }

    /// Flat states of any length and content: `from_slice` never panics, and the checked
    /// batch functions never panic and never return a non-finite `Ok`.
    #[test]
    fn checked_entry_points_never_panic_on_any_state(
        raw in prop::collection::vec(any_f64(), 0..80),
        f in any_f64(), m in prop::array::uniform3(any_f64()), dt in any_f64(), project in any::<bool>(),
    ) {
        if let Ok(s) = TautState::from_slice(&raw) {
            prop_assert_eq!(raw.len(), STATE_DIM);
            prop_assert!(s.is_finite());
        }
        let mut states = raw.clone();
        if project && raw.len() >= STATE_DIM {
            if let Ok(s) = TautState::from_array(&raw[..STATE_DIM]).project_far() {
                states[..STATE_DIM].copy_from_slice(&s.to_array());
            }
        }
        let p = Params::paper();
        let u = Inputs { thrust: std::slice::from_ref(&f), moment: &m };
        let n = states.len() / STATE_DIM;
        let mut out = vec![0.0; states.len()];
        if derivative_many(&p, &states, u, &mut out, false, &offsetquad::cancel::NEVER).is_ok() {
            prop_assert!(out.iter().all(|x| x.is_finite()));
        }
        if step_many(&p, &states, u, dt, &mut out, true, &offsetquad::cancel::NEVER).is_ok() {
            prop_assert!(out.iter().all(|x| x.is_finite()));
        }
        let mut t = vec![0.0; n];
        if tension_many(&p, &states, u, &mut t, &offsetquad::cancel::NEVER).is_ok() {
            prop_assert!(t.iter().all(|x| x.is_finite()));
        }
        // Output buffers of the wrong length are refused.
        let mut wrong = vec![0.0; out.len() + 1];
        prop_assert!(derivative_many(&p, &states, u, &mut wrong, false, &offsetquad::cancel::NEVER).is_err());
    }

    /// `advance` on any taut or slack state, input and options: never panics, never a
    /// non-finite `Ok` or event.
    #[test]
    fn advance_never_panics(
        raw in prop::array::uniform24(any_f64()), f in any_f64(), m in prop::array::uniform3(any_f64()),
        dt in any_f64(), t in any_f64(), e in any_f64(), tol in any_f64(), cs in any_f64(),
        max_events in 0usize..100, slack in any::<bool>(), project in any::<bool>(),
    ) {
        let p = Params::paper();
        let mut s = TautState::from_array(&raw);
        if project {
            s = s.project_far().unwrap_or_else(|_| TautState::paper_initial());
        }
        let x = if slack { HybridState::Slack(SlackState { rot: s.rot, ..SlackState::from_array(&raw) }) } else { HybridState::Taut(s) };
        let opts = HybridOptions { restitution: e, event_tol: tol.abs(), tension_tol: tol.abs(), contact_speed: cs, max_events_per_step: max_events };
        let mut bad_event = false;
        if let Ok(y) = advance(&p, &x, &offsetquad::Input::new(f, Vector3::from(m)), t, dt.abs().min(1.0), &opts, &mut |ev| bad_event |= !(ev.time.is_finite() && ev.impulse.is_finite())) {
            prop_assert!(y.to_array().iter().all(|v| v.is_finite()));
        }
        prop_assert!(!bad_event);
    }

    /// Controllers with any gains on any state: never panic, never a non-finite input.
    #[test]
    fn controllers_never_return_non_finite_inputs(
        gains in prop::array::uniform7(any_f64()), raw in prop::array::uniform24(any_f64()), t in any_f64(),
        project in any::<bool>(), which in 0u8..3,
    ) {
        let p = Params::paper();
        let g = Gains { kx: Vector3::repeat(gains[0]), kv: Vector3::repeat(gains[1]), kq: gains[2], kw: gains[3], k_r: gains[4], k_omega: gains[5], eps: gains[6] };
        let g = g.validate().unwrap_or_default();
        let mut s = TautState::from_array(&raw);
        if project {
            s = s.project_far().unwrap_or_else(|_| TautState::paper_initial());
        }
        let traj: Arc<dyn Trajectory> = match which {
            0 => Arc::new(Circle::eq41(3.0, 0.3, 0.0)),
            1 => Arc::new(Hover { point: Vector3::new(raw[0], raw[1], raw[2]) }),
            _ => Arc::new(Lissajous { center: Vector3::zeros(), amplitude: Vector3::new(raw[3], 1.0, 0.5), frequency: Vector3::new(0.2, 0.4, 0.1), phase: Vector3::zeros() }),
        };
        for mut c in [GeometricController::paper(p, traj.clone(), g).unwrap(), GeometricController::zero_offset(p, traj.clone(), g).unwrap()] {
            if let Ok((f, m)) = c.compute(t, &s, None) {
                prop_assert!(f.is_finite() && m.iter().all(|x| x.is_finite()));
            }
        }
    }
}

// ------------------------------------------------------------------ degenerate cases

/// A trajectory with a heading along e3 (b3c ∥ b1d at hover) or a free-fall reference.
struct Odd {
    heading: Vector3<f64>,
    accel: Vector3<f64>,
}
impl Trajectory for Odd {
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        let mut d = [Vector3::zeros(); 7];
        d[0] = 0.5 * self.accel * t * t;
        d[1] = self.accel * t;
        d[2] = self.accel;
        d
    }
    fn yaw_direction(&self, _t: f64) -> Vector3<f64> {
        self.heading
    }
    fn period(&self) -> Option<f64> {
        Some(1.0)
    }
}

#[test]
fn degenerate_references_are_refused_with_a_named_error() {
    let p = Params::paper();
    let hover = TautState::hover(Vector3::zeros(), 0.0);
    // b3c ∥ b1d: the heading along the thrust direction.
    let t: Arc<dyn Trajectory> = Arc::new(Odd { heading: Vector3::z(), accel: Vector3::zeros() });
    let e = GeometricController::paper(p, t, Gains::default()).unwrap().compute(0.0, &hover, None).unwrap_err();
    assert!(e.to_string().contains("heading b1d"), "{e}");
    // A free-fall reference: the commanded load acceleration is −g e3.
    let t: Arc<dyn Trajectory> = Arc::new(Odd { heading: Vector3::x(), accel: -p.gravity * Vector3::z() });
    let mut c = GeometricController::paper(p, t.clone(), Gains::default()).unwrap();
    let e = c.compute(0.0, &hover, None).unwrap_err();
    assert!(e.to_string().contains("free fall"), "{e}");
    // A NaN time.
    assert!(c.compute(f64::NAN, &hover, None).is_err());
    // The exact flat map on odd references: an error or a solution, never a panic.
    for traj in [
        Arc::new(Odd { heading: Vector3::x(), accel: -p.gravity * Vector3::z() }) as Arc<dyn Trajectory>,
        Arc::new(Odd { heading: Vector3::z(), accel: Vector3::zeros() }),
        Arc::new(Circle::eq41(0.0, 0.0, 0.0)),
        Arc::new(Circle::eq41(1e6, 0.3, 0.0)),
        Arc::new(Circle::eq41(3.0, 50.0, 0.0)),
        Arc::new(Circle::eq41(f64::NAN, 0.3, 0.0)),
        Arc::new(Lissajous {
            center: Vector3::zeros(),
            amplitude: Vector3::new(1.0, 1.0, 0.0),
            frequency: Vector3::new(0.2, 0.3, 0.0),
            phase: Vector3::zeros(),
        }),
    ] {
        if let Ok(mut c) = GeometricController::exact(p, traj, Gains::exact()) {
            if let Ok((f, m)) = c.compute(0.0, &hover, None) {
                assert!(f.is_finite() && m.iter().all(|x| x.is_finite()));
            }
        }
    }
}

#[test]
fn hybrid_steps_from_degenerate_states_stay_finite() {
    let p = Params::paper();
    let o = HybridOptions::default();
    let hover = TautState::hover(Vector3::zeros(), 0.0);
    let mut xs = to_slack(&p, &hover);
    // The load sitting on the suspension point (no cable direction), at rest and moving.
    xs.x_l = xs.x_q + xs.rot * p.offset;
    for v in [Vector3::zeros(), Vector3::new(0.0, 0.0, -3.0), Vector3::new(1.0, 0.0, 0.0)] {
        xs.v_l = v;
        for f in [0.0, 5.0, -5.0, 1e6] {
            for dt in [0.0, 1e-3, 0.1] {
                let mut events = Vec::new();
                let step = advance(&p, &HybridState::Slack(xs), &offsetquad::Input::new(f, Vector3::zeros()), 0.0, dt, &o, &mut |e| {
                    events.push(e)
                });
                // 1e6 N on 0.5 kg for 0.1 s snaps the cable taut at ~1e5 m/s: the taut RK4 step
                // after it leaves SO(3) with no rotation near its R, and says so; every other
                // case steps to a finite state on the manifold.
                let y = match step {
                    Err(e) if f == 1e6 && dt == 0.1 => {
                        assert!(e.to_string().contains("left SO(3)"), "{e}");
                        continue;
                    }
                    r => r.unwrap_or_else(|e| panic!("v = {v:?}, f = {f}, dt = {dt}: {e}")),
                };
                assert!(y.to_array().iter().all(|v| v.is_finite()), "f = {f}, dt = {dt}: {y:?}");
                if let HybridState::Taut(s) = y {
                    s.check_manifold(offsetquad::state::MANIFOLD_TOL).unwrap_or_else(|e| panic!("f = {f}, dt = {dt}: {e}"));
                }
                assert!(events.iter().all(|e| e.time.is_finite() && e.impulse.is_finite()));
            }
        }
    }
    // A cable at full length snapping with a huge separating speed, elastic.
    let mut fast = to_slack(&p, &hover);
    fast.v_l = Vector3::new(0.0, 0.0, -1e6);
    let elastic = HybridOptions { restitution: 1.0, ..o };
    // The snap's impulse at the offset spins the body at ~1e7 rad/s: the step after it
    // leaves SO(3) and says so, rather than returning a finite R that is no rotation.
    match advance(&p, &HybridState::Slack(fast), &offsetquad::Input::new(5.7, Vector3::zeros()), 0.0, 1e-3, &elastic, &mut |_| {}) {
        Ok(HybridState::Taut(s)) => s.check_manifold(offsetquad::state::MANIFOLD_TOL).unwrap(),
        Ok(y) => assert!(y.to_array().iter().all(|v| v.is_finite())),
        Err(e) => assert!(e.to_string().contains("left SO(3)"), "{e}"),
    }
    // Off-manifold and non-finite states are refused.
    let mut bad = hover;
    bad.q *= 2.0;
    assert!(advance(&p, &HybridState::Taut(bad), &offsetquad::Input::new(5.7, Vector3::zeros()), 0.0, 1e-3, &o, &mut |_| {}).is_err());
    bad.q = Vector3::new(f64::NAN, 0.0, -1.0);
    assert!(advance(&p, &HybridState::Taut(bad), &offsetquad::Input::new(5.7, Vector3::zeros()), 0.0, 1e-3, &o, &mut |_| {}).is_err());
}

#[test]
fn absurd_parameters_are_refused_by_name() {
    let j = Matrix3::from_diagonal(&Vector3::new(2e-3, 2e-3, 4e-4));
    let r = Vector3::new(0.05, 0.05, -0.05);
    let cases: [(&str, offsetquad::Result<Params>); 6] = [
        ("quad_mass", Params::new(1e-310, 0.1, j, 1.0, r, 9.81)),
        ("load_mass", Params::new(0.5, 1e-300, j, 1.0, r, 9.81)),
        ("inertia", Params::new(0.5, 0.1, Matrix3::from_diagonal(&Vector3::new(1e-310, 1e-310, 1e-310)), 1.0, r, 9.81)),
        ("inertia", Params::new(0.5, 0.1, Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1e-14)), 1.0, r, 9.81)),
        ("cable_length", Params::new(0.5, 0.1, j, 1e10, r, 9.81)),
        ("gravity", Params::new(0.5, 0.1, j, 1.0, r, f64::INFINITY)),
    ];
    for (field, res) in cases {
        let e = res.unwrap_err().to_string();
        assert!(e.starts_with(field), "{e}");
    }
    let huge = Gains { k_r: 1e300, ..Gains::default() };
    assert!(huge.validate().unwrap_err().to_string().starts_with("kR"));
}

/// `step_in_place` leaves every row unchanged when one system's step overflows, also in
/// parallel, and nested calls from inside a rayon job work.
#[test]
fn step_in_place_is_all_or_nothing_and_reentrant() {
    use rayon::prelude::*;
    let p = Params::paper();
    let n = 300;
    let mut states: Vec<f64> = (0..n).flat_map(|_| TautState::paper_initial().to_array()).collect();
    let mut thrust = vec![5.7; n];
    thrust[200] = 1e308; // overflows in the step
    let before = states.clone();
    let e = step_in_place(&[p], &mut states, Inputs { thrust: &thrust, moment: &[0.0; 3] }, 1e-3, true, &offsetquad::cancel::NEVER)
        .unwrap_err();
    assert!(e.to_string().contains("system 200"), "{e}");
    assert_eq!(bits(&states), bits(&before));
    thrust[200] = 5.7;
    let results: Vec<Vec<u64>> = (0..8)
        .into_par_iter()
        .map(|_| {
            let mut x = before.clone();
            step_in_place(&[p], &mut x, Inputs { thrust: &thrust, moment: &[0.0; 3] }, 1e-3, true, &offsetquad::cancel::NEVER).unwrap();
            bits(&x)
        })
        .collect();
    assert!(results.iter().all(|r| *r == results[0]));
}

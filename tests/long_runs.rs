//! Long runs (issue 8): invariants over 10⁶ steps and a simulated week of hover.
//!
//! * **Free motion.** 10⁶ RK4 steps (dt = 1 ms, 1000 s) of the unforced system (f = 0,
//!   M = 0) from a tumbling, swinging state. The system is in free fall, so the motion
//!   relative to its centre of mass is a free multibody motion: its kinetic energy
//!   `E_rel = ½ m_Q |v_Q − v_c|² + ½ m_L |v_L − v_c|² + ½ ΩᵀJΩ` and the angular momentum
//!   about the centre of mass are conserved exactly, and `v_c = v_c(0) − g t e3`. The
//!   manifold errors `| |q| − 1 |`, `|ω·q|` and `‖RᵀR − I‖` are measured after **every**
//!   step and must stay below 1e-12.
//! * **A week of hover.** With the trim input ([`Params::hover_input`]) the hanging hover
//!   state is an *exact* fixed point of the discrete step for the paper's parameters (both
//!   offsets of the paper and the zero offset): the derivative there is exactly zero in
//!   floating point (the trim moment cancels `T ρ` bit for bit), so `step(x*) == x*`
//!   bitwise for every dt, and since the step is a deterministic function the state stays
//!   put for any number of steps. The test checks the fixed point for several dt and
//!   then still runs the full week — 10⁶ steps of dt = 0.6048 s = 6.048e5 s — checking
//!   bit equality every 10⁴ steps. For random parameters the trim hover is a fixed point
//!   only up to rounding; the derivative there is bounded instead.
//!
//!   The argument must hold on any libm, so it may not rely on sin/cos: at q = −e3 and rest,
//!   `Rᵀq`, `b3 = R e3` and `ρ = r × Rᵀq` are exact for *any* finite yaw entries (products
//!   with 0 and ±1), so the derivative is zero whatever `c, s` are. The projection after the
//!   step, though, runs Newton-Schulz on `R` unless `fl(c² + s²) == 1` exactly, and that does
//!   depend on libm's last bits (`rot_z(0.7)` satisfies it with glibc, but sin(0.7) one ulp
//!   higher does not). So the yaws are literal `(c, s)` pairs checked to have
//!   `c*c + s*s == 1.0` in IEEE arithmetic (no libm: the same bits on every machine).
//!
//! Runtime: ~1 s in release. Debug builds run 10⁴ steps (set `OFFSETQUAD_LONG=1` to force
//! the full length).

use nalgebra::{Matrix3, Vector3};
use offsetquad::math::{orthogonality_error, rot_x, rot_z};
use offsetquad::test_support::{hover_derivative_tol, hover_tension_tol};
use offsetquad::{angular_momentum, step_taut, taut_derivative, Params, TautState};

/// A yaw rotation from literal `(cos, sin)`, exactly orthogonal in floating point (checked).
fn yaw_cs(c: f64, s: f64) -> Matrix3<f64> {
    assert_eq!(c * c + s * s, 1.0, "({c}, {s}) is not exactly orthonormal in f64");
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

fn steps(full: usize) -> usize {
    if cfg!(debug_assertions) && std::env::var_os("OFFSETQUAD_LONG").is_none() {
        full / 100
    } else {
        full
    }
}

fn centre_of_mass(p: &Params, s: &TautState) -> (Vector3<f64>, Vector3<f64>) {
    let m = p.total_mass();
    ((p.quad_mass * s.quad_position(p) + p.load_mass * s.x_l) / m, (p.quad_mass * s.quad_velocity(p) + p.load_mass * s.v_l) / m)
}

fn relative_kinetic_energy(p: &Params, s: &TautState) -> f64 {
    let (_, v_c) = centre_of_mass(p, s);
    0.5 * p.quad_mass * (s.quad_velocity(p) - v_c).norm_squared()
        + 0.5 * p.load_mass * (s.v_l - v_c).norm_squared()
        + 0.5 * s.big_omega.dot(&(p.inertia * s.big_omega))
}

#[test]
fn a_million_free_steps_keep_the_manifold_to_1e_12_and_conserve_energy_and_momentum() {
    let p = Params::paper();
    let q = Vector3::new(0.3, -0.5, -0.8).normalize();
    let w = Vector3::new(0.8, 0.4, -0.6);
    let mut s = TautState {
        x_l: Vector3::new(0.0, 0.0, 0.0),
        v_l: Vector3::new(0.2, -0.1, 0.3),
        q,
        omega: w - q * q.dot(&w),
        rot: rot_z(0.4) * rot_x(0.3),
        big_omega: Vector3::new(0.5, -1.0, 2.0),
    };
    let dt = 1e-3;
    let n = steps(1_000_000);
    let e0 = relative_kinetic_energy(&p, &s);
    let (c0, vc0) = centre_of_mass(&p, &s);
    let _ = vc0;
    let l0 = angular_momentum(&p, &s, &c0);
    let (mut max_q, mut max_wq, mut max_r) = (0.0f64, 0.0f64, 0.0f64);
    let mut max_e = 0.0f64;
    for k in 1..=n {
        s = step_taut(&p, &s, 0.0, &Vector3::zeros(), dt);
        max_q = max_q.max((s.q.norm() - 1.0).abs());
        max_wq = max_wq.max(s.omega.dot(&s.q).abs());
        max_r = max_r.max(orthogonality_error(&s.rot));
        if k % 1000 == 0 {
            max_e = max_e.max((relative_kinetic_energy(&p, &s) - e0).abs() / e0);
        }
    }
    let t = n as f64 * dt;
    let (c, v_c) = centre_of_mass(&p, &s);
    let vc_err = (v_c - (vc0 - p.gravity * t * Vector3::z())).norm();
    // Angular momentum about the (moving) centre of mass (Σ m (x − c) = 0, so the
    // absolute velocities give the same value as the ones relative to v_c).
    let l = angular_momentum(&p, &s, &c);
    let dl = (l - l0).norm() / l0.norm();
    println!(
        "free motion, {n} steps of {dt} s: max ||q|-1| = {max_q:.2e}, max |w.q| = {max_wq:.2e}, \
         max |R^T R - I| = {max_r:.2e}, max rel. drift of E_rel = {max_e:.2e} (E_rel = {e0:.4} J), \
         rel. drift of L_c = {dl:.2e}, |v_c - v_c(0) + g t e3| = {vc_err:.2e} m/s"
    );
    assert!(max_q < 1e-12, "| |q| - 1 | reached {max_q:e}");
    assert!(max_wq < 1e-12, "|omega . q| reached {max_wq:e}");
    assert!(max_r < 1e-12, "|R^T R - I| reached {max_r:e}");
    assert!(max_e < 1e-6, "relative energy drift {max_e:e} (bound 1e-6)");
    assert!(dl < 1e-6, "relative drift of the angular momentum about the CoM {dl:e} (bound 1e-6)");
    assert!(vc_err < 1e-8 * (p.gravity * t), "the centre of mass left free fall by {vc_err:e} m/s");
}

#[test]
fn a_week_of_trim_hover_stays_exactly_put() {
    let base = Params::paper();
    let cases = [
        ("r1 (Table II)", base),
        ("r2 (Remark 7)", base.with_offset(Vector3::new(0.0, 0.0, -0.05)).unwrap()),
        ("zero offset", base.with_offset(Vector3::zeros()).unwrap()),
    ];
    let week = 7.0 * 24.0 * 3600.0;
    let n = steps(1_000_000);
    let dt = week / n as f64;
    for (name, p) in cases {
        let (f, m) = p.hover_input();
        // Yaw 0, ≈ 0.93 rad (0.6, 0.8) and ≈ −2.86 rad (−0.96, −0.28): libm-free rotations.
        for (x_l, (c, s)) in
            [(Vector3::zeros(), (1.0, 0.0)), (Vector3::new(1.0, -2.0, 3.0), (0.6, 0.8)), (Vector3::new(-5.0, 0.5, 10.0), (-0.96, -0.28))]
        {
            let x0 = TautState { rot: yaw_cs(c, s), ..TautState::hover(x_l, 0.0) };
            // The derivative is exactly zero, so one step of any length is the identity.
            let d = taut_derivative(&p, &x0, f, &m).0.to_array();
            assert!(d.iter().all(|v| *v == 0.0), "{name}: derivative at hover {d:?}");
            for h in [1e-3, 1e-2, dt, 10.0] {
                assert_eq!(step_taut(&p, &x0, f, &m, h), x0, "{name}: hover is not a fixed point of a step of {h} s");
            }
            if name != "r1 (Table II)" || c != 0.6 {
                continue;
            }
            // And the week itself (one case: the others are covered by the proof above),
            // checked every 10⁴ steps.
            let mut s = x0;
            for k in 1..=n {
                s = step_taut(&p, &s, f, &m, dt);
                if k % 10_000 == 0 {
                    assert_eq!(s, x0, "{name}: moved after {k} steps");
                }
            }
            assert_eq!(s, x0);
            println!("{name}: a week ({n} steps of {dt} s) of trim hover: the state is bit-identical to the start");
        }
        println!("{name}: trim hover is an exact fixed point of steps of 1e-3, 1e-2, {dt}, 10 s (3 states)");
    }
}

#[test]
fn for_random_parameters_the_trim_hover_is_a_fixed_point_up_to_rounding() {
    use rand::{rngs::StdRng, Rng, SeedableRng};
    let mut rng = StdRng::seed_from_u64(7);
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        let j =
            Matrix3::from_diagonal(&Vector3::new(rng.random_range(1e-4..1e-1), rng.random_range(1e-4..1e-1), rng.random_range(1e-4..1e-1)));
        let off = Vector3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
        let p = Params::new(
            rng.random_range(0.1..5.0),
            rng.random_range(0.01..2.0),
            j,
            rng.random_range(0.2..3.0),
            off,
            rng.random_range(1.0..20.0),
        )
        .unwrap();
        let (f, m) = p.hover_input();
        // rot_z goes through libm; the hover derivative does not see its bits (Rᵀq, b3, ρ exact).
        let x = TautState::hover(Vector3::new(rng.random_range(-5.0..5.0), 0.0, 1.0), rng.random_range(-3.0..3.0));
        let (d, tension) = taut_derivative(&p, &x, f, &m);
        // Bound: the op count of the derivative at hover (test_support::hover_derivative_tol).
        let r = d.to_array().iter().fold(0.0f64, |a, v| a.max(v.abs())) / hover_derivative_tol(&p, f, &m);
        worst = worst.max(r);
        assert!((tension - p.load_mass * p.gravity).abs() <= hover_tension_tol(&p));
    }
    println!("random parameters: max |derivative at trim hover| / its rounding bound = {worst:.2e}");
    assert!(worst <= 1.0, "derivative at hover {worst:e} of its rounding bound");
}

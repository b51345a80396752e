//! Located switching of the hybrid cable: closed-form snap times, convergence of event
//! times with dt, the impact's energy loss through `advance`, and Zeno protection.
use super::*;
use crate::dynamics::impact::effective_inverse_mass;
use crate::dynamics::slack::{cable_direction, suspension_point};
use crate::dynamics::Input;
use crate::math::{e3, rot_x};
use nalgebra::Matrix3;

/// Runs `advance` from `x` for `n` steps of `dt` with a held input; returns the final
/// state and the events.
fn run(p: &Params, x: HybridState, f: f64, m: Vector3<f64>, dt: f64, n: usize, opts: &HybridOptions) -> (HybridState, Vec<Event>) {
    let mut events = Vec::new();
    let mut x = x;
    for k in 0..n {
        x = advance(p, &x, &Input::new(f, m), k as f64 * dt, dt, opts, &mut |e| events.push(e)).unwrap();
        assert!(x.to_array().iter().all(|v| v.is_finite()), "non-finite state at step {k}");
    }
    (x, events)
}

/// Quadrotor level at `x_Q = (0, 0, 2)` and at rest, the load at rest a distance `d`
/// straight below the suspension point (slack, `d < L`).
fn hanging_inside(p: &Params, d: f64) -> SlackState {
    let x_q = Vector3::new(0.0, 0.0, 2.0);
    let x_s = x_q + p.offset;
    SlackState {
        x_l: x_s - d * e3(),
        v_l: Vector3::zeros(),
        x_q,
        v_q: Vector3::zeros(),
        rot: Matrix3::identity(),
        big_omega: Vector3::zeros(),
    }
}

fn opts_tol(event_tol: f64) -> HybridOptions {
    HybridOptions { event_tol, ..HybridOptions::default() }
}

#[test]
fn a_load_dropped_inside_the_cable_sphere_snaps_at_the_free_fall_time() {
    // Quadrotor held by f = m_Q g (it stays put), load in free fall from rest at d below S:
    // the cable snaps when the load has fallen L − d, at t* = sqrt(2 (L − d)/g).
    let p = Params::paper();
    let d = 0.4;
    let t_star = (2.0 * (p.cable_length - d) / p.gravity).sqrt();
    for (tol, bound) in [(1e-9, 1e-9), (1e-13, 1e-12)] {
        let (x, ev) =
            run(&p, HybridState::Slack(hanging_inside(&p, d)), p.quad_mass * p.gravity, Vector3::zeros(), 1e-3, 400, &opts_tol(tol));
        assert_eq!(ev[0].kind, EventKind::Taut);
        let err = (ev[0].time - t_star).abs();
        println!("snap time {} vs closed form {t_star}: error {err:e} (event_tol {tol:e})", ev[0].time);
        assert!(err <= bound, "snap time error {err:e} > {bound:e}");
        // Inelastic snap: P = v_rel / (1/m_L + 1/m_Q + cᵀJ⁻¹c), v_rel = g t*, q = −e3.
        let want = p.gravity * t_star / effective_inverse_mass(&p, &Matrix3::identity(), &-e3());
        assert!((ev[0].impulse - want).abs() < 1e-8 * want, "impulse {} vs {want}", ev[0].impulse);
        // The load then pulls the hovering quadrotor: the cable stays taut.
        assert_eq!(ev.len(), 1, "{ev:?}");
        assert_eq!(x.mode(), Mode::Taut);
    }
}

#[test]
fn dt_zero_applies_the_guards_at_once_with_the_closed_form_energy_loss() {
    // A slack state at full length and separating snaps at the call time; the kinetic
    // energy lost is (1 − e²) v_rel² / (2 m⁻¹_eff), none for e = 1.
    let p = Params::paper();
    let mut xs = hanging_inside(&p, p.cable_length);
    xs.big_omega = Vector3::new(0.4, -0.3, 1.0);
    xs.v_l = Vector3::new(0.5, -0.2, -2.0);
    let q = cable_direction(&p, &xs).unwrap();
    let v_rel = q.dot(&(xs.v_l - suspension_point(&p, &xs).1));
    let m_inv = effective_inverse_mass(&p, &xs.rot, &q);
    for e in [0.0, 0.5, 1.0] {
        let mut ev = Vec::new();
        let opts = HybridOptions { restitution: e, ..HybridOptions::default() };
        let y = advance(&p, &HybridState::Slack(xs), &Input::new(0.0, Vector3::zeros()), 3.0, 0.0, &opts, &mut |x| ev.push(x)).unwrap();
        let drop = slack_energy(&p, &xs) - y.energy(&p);
        let want = (1.0 - e * e) * v_rel * v_rel / (2.0 * m_inv);
        println!("e = {e}: energy drop {drop:.15} J, closed form {want:.15} J");
        // Energies before and after (32 ops each, as in slack's tests), the impact's new
        // velocities (≈ 20 ops, doubled in a square) and the closed form (m⁻¹_eff 12, 6 more):
        // ≈ 120 ops on the kinetic-plus-potential terms (factor 1: eps per op).
        let e_terms = p.total_mass() * p.gravity * (xs.x_l.norm() + xs.x_q.norm()) + slack_energy(&p, &xs).abs() + want;
        let tol = crate::test_support::rounding_bound(120.0, e_terms, 1.0);
        assert!((drop - want).abs() < tol, "e = {e}: drop {drop} vs {want} (bound {tol:e})");
        // The same expression in the same order as impact() on the same inputs: bit-identical.
        assert_eq!(ev[0], Event { time: 3.0, kind: EventKind::Taut, impulse: (1.0 + e) * v_rel / m_inv });
        let want_mode = if e > 0.0 { Mode::Slack } else { Mode::Taut };
        assert_eq!(y.mode(), want_mode, "{ev:?}");
    }
}

#[test]
fn a_held_input_that_makes_the_tension_negative_slackens_the_cable_at_once() {
    let p = Params::paper();
    let x = HybridState::Taut(TautState::hover(Vector3::zeros(), 0.3));
    let mut ev = Vec::new();
    // Any f > 0 keeps a hanging load taut (the quadrotor falls slower than the load
    // would); a negative thrust (the model's input may be) pushes S towards the load.
    assert!(tension(&p, &TautState::hover(Vector3::zeros(), 0.3), -1.0, &Vector3::zeros()) < 0.0);
    let y = advance(&p, &x, &Input::new(-1.0, Vector3::zeros()), 1.5, 1e-3, &HybridOptions::default(), &mut |e| ev.push(e)).unwrap();
    assert_eq!(ev, vec![Event { time: 1.5, kind: EventKind::Slack, impulse: 0.0 }]);
    assert_eq!(y.mode(), Mode::Slack);
}

/// A pendulum swing that climbs over the horizontal: the tension falls through zero.
fn climbing_swing() -> TautState {
    let th: f64 = 100f64.to_radians();
    let q = Vector3::new(th.sin(), 0.0, -th.cos());
    let omega = Vector3::new(0.0, -2.6, 0.0);
    TautState { x_l: q, v_l: omega.cross(&q), q, omega, rot: rot_x(0.1), big_omega: Vector3::new(0.3, 0.5, -0.2) }
}

fn first_event_time(p: &Params, x: HybridState, f: f64, m: Vector3<f64>, dt: f64, duration: f64) -> Event {
    let mut x = x;
    let mut first = None;
    let n = (duration / dt).round() as usize;
    let opts = opts_tol(1e-13);
    for k in 0..n {
        x = advance(p, &x, &Input::new(f, m), k as f64 * dt, dt, &opts, &mut |e| {
            first.get_or_insert(e);
        })
        .unwrap();
        if let Some(e) = first {
            return e;
        }
    }
    panic!("no event in {duration} s");
}

fn assert_converges(name: &str, times: &[(f64, f64)], reference: f64) {
    let errs: Vec<f64> = times.iter().map(|(_, t)| (t - reference).abs()).collect();
    for ((dt, t), e) in times.iter().zip(&errs) {
        println!("{name}: dt = {dt:e}: event at {t:.15} s, error {e:e}");
    }
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!(ratio > 8.0, "{name}: error ratio {ratio} when halving dt, expected ~16 (RK4)");
    }
}

#[test]
fn taut_to_slack_event_times_converge_at_fourth_order() {
    let p = Params::paper();
    let x = HybridState::Taut(climbing_swing());
    let (f, m) = (p.total_mass() * p.gravity, Vector3::new(1e-4, -2e-4, 0.0));
    let t_ref = first_event_time(&p, x, f, m, 1e-3 / 64.0, 1.0).time;
    let times: Vec<(f64, f64)> = [8e-3, 4e-3, 2e-3].iter().map(|&dt| (dt, first_event_time(&p, x, f, m, dt, 1.0).time)).collect();
    assert!(t_ref > 0.02, "the event should be inside the run, at {t_ref}");
    assert_converges("taut -> slack", &times, t_ref);
}

#[test]
fn slack_to_taut_event_times_converge_at_fourth_order() {
    // A spinning, thrusting quadrotor: x_S(t) is not a polynomial, so RK4 errors show.
    let p = Params::paper();
    let mut xs = hanging_inside(&p, 0.5);
    xs.rot = rot_x(0.3);
    xs.big_omega = Vector3::new(2.0, -1.0, 3.0);
    xs.v_l = Vector3::new(0.3, 0.0, -0.5);
    let (f, m) = (1.3 * p.quad_mass * p.gravity, Vector3::new(1e-3, 0.0, -5e-4));
    let x = HybridState::Slack(xs);
    let t_ref = first_event_time(&p, x, f, m, 1e-3 / 64.0, 1.0);
    assert_eq!(t_ref.kind, EventKind::Taut);
    let times: Vec<(f64, f64)> = [16e-3, 8e-3, 4e-3, 2e-3].iter().map(|&dt| (dt, first_event_time(&p, x, f, m, dt, 1.0).time)).collect();
    assert_converges("slack -> taut", &times, t_ref.time);
}

/// Offset along b3 and a straight drop: no spin at impact, every phase is a parabola,
/// so RK4 is exact and event times cannot depend on dt.
fn bouncing_setup() -> (Params, HybridState, f64) {
    let p = Params::paper().with_offset(Vector3::new(0.0, 0.0, -0.05)).unwrap();
    let x = HybridState::Slack(hanging_inside(&p, 0.6));
    (p, x, 1.5 * p.quad_mass * p.gravity)
}

#[test]
fn several_events_in_one_step_are_located_like_with_small_steps() {
    let (p, x, f) = bouncing_setup();
    let opts = HybridOptions { restitution: 0.7, event_tol: 1e-12, ..HybridOptions::default() };
    let (_, coarse) = run(&p, x, f, Vector3::zeros(), 0.1, 10, &opts);
    let (_, fine) = run(&p, x, f, Vector3::zeros(), 1e-3, 1000, &opts);
    assert!(coarse.len() >= 8, "{} events", coarse.len());
    assert_eq!(coarse.len(), fine.len());
    let worst = coarse.iter().zip(&fine).map(|(a, b)| {
        assert_eq!(a.kind, b.kind);
        (a.time - b.time).abs()
    });
    let worst = worst.fold(0.0f64, f64::max);
    println!("{} events; worst time difference dt = 0.1 vs 1e-3: {worst:e} s", coarse.len());
    assert!(worst < 1e-9, "event times differ by {worst:e}");
    assert!(coarse.windows(2).all(|w| w[0].time <= w[1].time), "events out of order");
}

#[test]
fn a_bouncing_load_ends_in_taut_contact_after_finitely_many_impacts() {
    // The bouncing-ball cascade: impacts at v, e v, e² v, ... accumulate in finite time
    // (Zeno). The rule "rebound ≤ contact_speed is inelastic" ends it.
    let (p, x, f) = bouncing_setup();
    let opts = HybridOptions { restitution: 0.8, ..HybridOptions::default() };
    let start = std::time::Instant::now();
    let (y, ev) = run(&p, x, f, Vector3::zeros(), 1e-3, 3000, &opts);
    let taut: Vec<&Event> = ev.iter().filter(|e| e.kind == EventKind::Taut).collect();
    println!("{} impacts, last at {:.6} s; wall {:?}", taut.len(), taut.last().unwrap().time, start.elapsed());
    assert_eq!(y.mode(), Mode::Taut);
    // Between impacts the gap accelerates at a = g + (f/m_Q − g) = f/m_Q; the first snap
    // comes at sqrt(2 (L − d)/a) with v0 = sqrt(2 a (L − d)), then bounces of
    // 2 e^n v0 / a accumulate at t_Z = t1 + 2 e v0 / (a (1 − e)).
    let (a, e) = (f / p.quad_mass, opts.restitution);
    let t1 = (2.0 * 0.4 / a).sqrt();
    let t_zeno = t1 + 2.0 * e * (2.0 * a * 0.4).sqrt() / (a * (1.0 - e));
    let last = *ev.last().unwrap();
    println!("contact at {:.9} s, Zeno accumulation time {t_zeno:.9} s", last.time);
    assert!(last.kind == EventKind::Taut && last.time < t_zeno && t_zeno - last.time < 2e-3, "{last:?}");
    assert!((taut[0].time - t1).abs() < 1e-9, "first snap {} vs {t1}", taut[0].time);
    // About ln(contact_speed / v0) / ln(e) impacts, v0 = g t* ≈ 2.8 m/s.
    assert!((25..45).contains(&taut.len()), "{} impacts", taut.len());
    for w in taut.windows(2) {
        let ratio = w[1].impulse / w[0].impulse;
        assert!(ratio < 0.81, "impulses should fall by e each bounce, ratio {ratio}");
    }
    // Events alternate and the mode after each is its kind.
    assert!(ev.windows(2).all(|w| w[0].kind != w[1].kind), "events must alternate");
}

#[test]
fn without_the_inelastic_rule_the_event_cap_still_ends_each_step() {
    // contact_speed = 0 disables rules 2-3 for impacts: the cascade reaches the event
    // resolution and the per-step cap (rule 4) is what bounds the work.
    let (p, x, f) = bouncing_setup();
    let opts = HybridOptions { restitution: 0.8, contact_speed: 0.0, max_events_per_step: 16, ..HybridOptions::default() };
    let start = std::time::Instant::now();
    let (mut x, mut total, mut most, mut worst_gap) = (x, 0usize, 0usize, f64::NEG_INFINITY);
    for k in 0..3000 {
        let mut n = 0;
        x = advance(&p, &x, &Input::new(f, Vector3::zeros()), k as f64 * 1e-3, 1e-3, &opts, &mut |_| n += 1).unwrap();
        (total, most) = (total + n, most.max(n));
        worst_gap = worst_gap.max(cable_vector(&p, &x.slack_view(&p)).norm() - p.cable_length);
    }
    let wall = start.elapsed();
    println!(
        "{total} events in 3 s simulated (at most {most} in a step), wall {wall:?}; final mode {:?}; largest gap beyond L {worst_gap:e} m",
        x.mode()
    );
    assert_eq!(most, 16, "the cap should have been reached");
    assert!(wall.as_secs_f64() < 30.0);
    assert!(worst_gap < 1e-4, "the cable was left {worst_gap:e} m beyond its length");
    assert!(x.to_array().iter().all(|v| v.is_finite()));
}

#[test]
fn a_freely_falling_system_with_zero_tension_never_chatters() {
    // f = M = 0 from hover: T = 0 up to rounding for ever; the hysteresis keeps it taut.
    let p = Params::paper();
    let (_, ev) =
        run(&p, HybridState::Taut(TautState::hover(Vector3::zeros(), 0.0)), 0.0, Vector3::zeros(), 1e-3, 1000, &HybridOptions::default());
    assert!(ev.is_empty(), "{} events: {:?}", ev.len(), &ev[..ev.len().min(4)]);
}

#[test]
fn an_input_that_flips_the_tension_sign_every_step_switches_at_most_twice_per_step() {
    let p = Params::paper();
    let (fh, mh) = p.hover_input();
    let mut x = HybridState::Taut(TautState::hover(Vector3::zeros(), 0.0));
    let mut n = 0usize;
    for k in 0..400 {
        let f = if k % 2 == 0 { -0.5 * p.quad_mass * p.gravity } else { 1.5 * fh };
        let mut per_step = 0;
        x = advance(&p, &x, &Input::new(f, mh), k as f64 * 1e-3, 1e-3, &HybridOptions::default(), &mut |_| per_step += 1).unwrap();
        assert!(per_step <= 3, "{per_step} events in step {k}");
        n += per_step;
    }
    assert!(n > 0 && x.to_array().iter().all(|v| v.is_finite()));
}

#[test]
fn options_and_arguments_are_validated() {
    let p = Params::paper();
    let x = HybridState::Taut(TautState::hover(Vector3::zeros(), 0.0));
    let bad = HybridOptions { restitution: 1.2, ..HybridOptions::default() };
    let e = advance(&p, &x, &Input::new(1.0, Vector3::zeros()), 0.0, 1e-3, &bad, &mut |_| {}).unwrap_err().to_string();
    assert_eq!(e, "restitution must be in [0, 1] (0 inelastic, 1 elastic), got 1.2");
    let e =
        advance(&p, &x, &Input::new(1.0, Vector3::zeros()), 0.0, -1e-3, &HybridOptions::default(), &mut |_| {}).unwrap_err().to_string();
    assert!(e.starts_with("dt must be"), "{e}");
    let e = advance(&p, &x, &Input::new(f64::NAN, Vector3::zeros()), 0.0, 1e-3, &HybridOptions::default(), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("thrust must be finite"), "{e}");
}

#[test]
fn the_hermite_probe_finds_an_interior_maximum() {
    // p(θ) = −0.1 + θ − θ² peaks at θ = 0.5 with p = 0.15; ends at −0.1.
    let th = hermite_max(-0.1, 1.0, -0.1, -1.0).unwrap();
    assert!((th - 0.5).abs() < 1e-12, "{th}");
    assert!(hermite_max(-0.1, 0.1, -0.1, -0.1).is_none());
}

#[test]
fn a_slack_state_beyond_the_cable_length_is_refused() {
    // The load 5 L below the suspension point: snapping taut would teleport the quadrotor.
    let p = Params::paper();
    let mut xs = crate::dynamics::slack::to_slack(&p, &TautState::hover(Vector3::zeros(), 0.0));
    for (factor, ok) in [(0.5, true), (1.0, true), (1.0005, true), (1.002, false), (5.0, false)] {
        xs.x_l = xs.x_q + xs.rot * p.offset - Vector3::new(0.0, 0.0, factor * p.cable_length);
        let r = advance(&p, &HybridState::Slack(xs), &Input::new(5.7, Vector3::zeros()), 0.0, 1e-3, &HybridOptions::default(), &mut |_| {});
        assert_eq!(r.is_ok(), ok, "factor {factor}: {r:?}");
        if let Err(e) = r {
            assert!(e.to_string().contains("|x_L - x_S|"), "{e}");
        }
    }
}

/// `advance_in_pieces` takes every step that `advance` takes the same, bit for bit (the
/// state and the events), and takes steps that `advance` refuses for a slack flight beyond
/// the cable's reach (a long step from a fast swing or spin: helper-75's item) in pieces:
/// then the result is a slack state within the reach or a taut one, its events are in
/// time order inside the step, and where halves were enough it is `advance` chained over
/// the two halves, bits and events. Many members: random taut and slack starts, thrusts,
/// moments and step lengths (the generator of the Python test that found the refusals).
#[test]
fn steps_in_pieces_equal_advance_where_it_succeeds_and_resolve_its_flight_refusals() {
    use rand::{Rng, SeedableRng};
    let p = Params::paper();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let opts = HybridOptions::default();
    let (mut same, mut split, mut inward, mut both, mut worst) = (0, 0, 0, 0, 0.0f64);
    for trial in 0..1500 {
        let v =
            |rng: &mut rand::rngs::StdRng, s: f64| Vector3::new(rng.random_range(-s..s), rng.random_range(-s..s), rng.random_range(-s..s));
        let mut v = |s: f64| v(&mut rng, s);
        let x = if trial % 2 == 0 {
            let q = (v(1.0) + Vector3::new(0.0, 0.0, -1.5)).normalize();
            let w = v(5.0);
            let rot = nalgebra::Rotation3::new(v(2.0)).into_inner();
            HybridState::Taut(TautState { x_l: v(10.0), v_l: v(6.0), q, omega: w - q * q.dot(&w), rot, big_omega: v(20.0) })
        } else {
            let d = v(1.0).x.abs() * 0.499 + 0.5;
            let mut s = hanging_inside(&p, d);
            s.v_l += v(6.0);
            HybridState::Slack(s)
        };
        let u = Input::new(p.quad_mass * p.gravity * (1.5 * v(1.0).x + 1.5), v(5.0));
        let dt = [0.2, 0.1, 0.05, 0.02][trial % 4];
        let mut whole_events = Vec::new();
        let whole = advance(&p, &x, &u, 0.0, dt, &opts, &mut |e| whole_events.push(e));
        let mut events = Vec::new();
        let pieces = advance_in_pieces(&p, &x, &u, 0.0, dt, &opts, &mut events);
        // No impact pushes: an impulse below -m_L contact_speed would be an impact located
        // while the load moved inward (a contact, |v_rel| <= contact_speed, may be slightly).
        let pull = |events: &[Event]| events.iter().all(|e| e.kind == EventKind::Slack || e.impulse >= -p.load_mass * opts.contact_speed);
        assert!(pull(&events) && (whole.is_err() || pull(&whole_events)), "trial {trial}: {whole_events:?} {events:?}");
        match (whole, pieces) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a.to_array().map(f64::to_bits), b.to_array().map(f64::to_bits), "trial {trial}");
                assert_eq!(whole_events, events, "trial {trial}");
                same += 1;
            }
            (Err(e), Ok(y)) => {
                let why = e.to_string();
                assert!(why.starts_with("dt must be short enough to locate the taut event"), "trial {trial}: {why}");
                assert!(why.contains(&format!("got {dt} s")), "the refusal names the step's dt: {why}");
                inward += usize::from(why.contains("moving inward"));
                if let HybridState::Slack(s) = &y {
                    assert!(beyond_reach(&p, s).is_none(), "trial {trial}: the load beyond the reach");
                }
                assert!(events.windows(2).all(|w| w[0].time <= w[1].time), "trial {trial}: {events:?}");
                assert!(events.iter().all(|e| (0.0..=dt).contains(&e.time)), "trial {trial}: {events:?}");
                split += 1;
                // Against the same interval in 4096 steps (each taken in pieces if need be).
                let (n, mut z) = (4096, x);
                for k in 0..n {
                    let h = dt / n as f64;
                    z = advance_in_pieces(&p, &z, &u, k as f64 * h, h, &opts, &mut Vec::new()).unwrap();
                }
                let d = disagreement(&p, &y, &z);
                println!("trial {trial} dt {dt}: {} events, {d:.2e} from the fine run", events.len());
                worst = worst.max(d);
                // Each kept piece's error is about 1/15 of its disagreement (<= PIECE_TOL) with
                // the piece taken whole; at most 2^MAX_SPLIT_DEPTH pieces add up. (With e = 0
                // here: a bouncing cascade can amplify them, helper-78 found 1.5e-3 at e = 0.9.)
                assert!(d <= PIECE_TOL * f64::from(1u32 << MAX_SPLIT_DEPTH), "trial {trial}: {d:e} from the fine run");
            }
            (Ok(_), Err(e)) => panic!("trial {trial}: advance takes the step, in pieces refused: {e}"),
            (Err(a), Err(b)) => {
                let (a, b) = (a.to_string(), b.to_string());
                // Refused for the same reason, unless the refusal was one that pieces may
                // resolve (then the pieces' own: overflow, or naming dt).
                assert!(a == b || a.starts_with("dt must be short enough to locate"), "trial {trial}: {a} / {b}");
                both += 1;
            }
        }
    }
    println!("{same} steps the same, {split} refusals taken in pieces ({inward} inward), {both} refused by both; worst {worst:.2e}");
    assert!(same > 300 && split >= 5 && inward >= 1, "{same} {split} {inward}");
}

#[test]
fn a_split_step_is_accurate_or_refused_not_nonsense() {
    // Hostile trial helper-77: a slack load 0.5 m below the suspension point thrown sideways
    // at 100-1000 m/s, e = 0.9, steps of 0.05-0.5 s. Split into plain halves, such a step
    // came back finite with its energy grown by 1e12; checked pieces either agree with the
    // interval in 4096 steps or refuse, naming dt.
    let p = Params { offset: Vector3::zeros(), ..Params::paper() };
    let opts = HybridOptions { restitution: 0.9, ..HybridOptions::default() };
    let u = Input::new((p.quad_mass + p.load_mass) * p.gravity, Vector3::zeros());
    let (mut kept, mut refused) = (0, 0);
    for (speed, dt) in [(300.0, 0.2), (100.0, 0.5), (1000.0, 0.05), (30.0, 0.2), (10.0, 0.5)] {
        let mut s = hanging_inside(&p, 0.5);
        s.v_l.x = speed;
        let x = HybridState::Slack(s);
        match advance_in_pieces(&p, &x, &u, 0.0, dt, &opts, &mut Vec::new()) {
            Ok(y) => {
                let (n, mut z) = (4096, x);
                for k in 0..n {
                    let h = dt / n as f64;
                    z = advance_in_pieces(&p, &z, &u, k as f64 * h, h, &opts, &mut Vec::new()).unwrap();
                }
                let d = disagreement(&p, &y, &z);
                println!("{speed} m/s over {dt} s: {d:.2e} from the fine run");
                assert!(d <= PIECE_TOL * f64::from(1u32 << MAX_SPLIT_DEPTH), "{speed} m/s, dt {dt}: {d:e}");
                kept += 1;
            }
            Err(e) => {
                let why = e.to_string();
                println!("{speed} m/s over {dt} s: {why}");
                assert!(why.starts_with("dt must be short enough") && why.ends_with(&format!("got {dt} s")), "{why}");
                refused += 1;
            }
        }
    }
    println!("{kept} kept, {refused} refused");
}

// The fuzz body shared by the libFuzzer target (`fuzz/fuzz_targets/dynamics.rs`) and the
// stable, libFuzzer-free driver (`tests/fuzz_stable.rs`). Included with `#[path]`, so it
// must only use the public API of `offsetquad`.
//
// Arbitrary bytes are read as a stream of f64s (each one a tag byte and 8 bytes: raw bits,
// a small value, a special value or a log-scaled value) that feed parameters, states,
// inputs, options, gains and references into every checked entry point: the batch
// functions, `advance`, the controllers and `simulate`. The contract checked: nothing
// panics, and every `Ok` result is finite.

#![allow(dead_code)]

use nalgebra::{Matrix3, Vector3};
use offsetquad::batch::{derivative_many, step_in_place, step_many, tension_many, Inputs};
use offsetquad::control::{
    AttitudeReference, Controller, Gains, GeometricController, LoadAttitudeController, LoadAttitudeReference, QuadAttitudeController,
};
use offsetquad::dynamics::hybrid::{advance, HybridOptions, HybridState};
use offsetquad::sim::{simulate_from, Cable, SimOptions};
use offsetquad::trajectory::{Circle, Hover, Lissajous, Trajectory};
use offsetquad::{Params, SlackState, TautState, STATE_DIM};
use std::sync::Arc;

/// Special values that break numerical code.
const SPECIAL: [f64; 16] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    1e-310,
    1e308,
    -1e308,
    f64::MIN_POSITIVE,
    1e-12,
    1e12,
    f64::EPSILON,
    1e9,
    1e-9,
];

/// Reads f64s from fuzz bytes; past the end it keeps returning small deterministic values.
pub struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Reader { data, pos: 0 }
    }

    pub fn byte(&mut self) -> u8 {
        let b = self.data.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        b
    }

    fn bits(&mut self) -> u64 {
        let mut b = [0u8; 8];
        for x in &mut b {
            *x = self.byte();
        }
        u64::from_le_bytes(b)
    }

    /// One f64: raw bits (1/8), a special value (1/8), log-scaled (1/4) or in [-2, 2] (1/2).
    pub fn f64(&mut self) -> f64 {
        let tag = self.byte();
        let bits = self.bits();
        let unit = (bits >> 11) as f64 / (1u64 << 53) as f64; // [0, 1)
        match tag % 8 {
            0 => f64::from_bits(bits),
            1 => SPECIAL[(bits % SPECIAL.len() as u64) as usize],
            2 | 3 => {
                let sign = if bits & 1 == 0 { 1.0 } else { -1.0 };
                sign * 10f64.powf(-12.0 + 24.0 * unit)
            }
            _ => 4.0 * unit - 2.0,
        }
    }

    /// A positive value near `typical` most of the time, anything some of the time.
    pub fn positive(&mut self, typical: f64) -> f64 {
        let x = self.f64();
        if self.byte() % 4 == 0 {
            x
        } else {
            typical * (1.0 + 0.5 * x.abs().min(1.0))
        }
    }

    pub fn vec3(&mut self) -> Vector3<f64> {
        Vector3::new(self.f64(), self.f64(), self.f64())
    }

    pub fn state(&mut self) -> [f64; STATE_DIM] {
        core::array::from_fn(|_| self.f64())
    }
}

fn finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

/// Parameters from the stream: usually valid-looking, sometimes garbage. Checks that an
/// `Ok` is fully finite (the inverse inertia too) and falls back to the paper's values.
pub fn params(r: &mut Reader<'_>) -> Params {
    let mode = r.byte() % 4;
    let (mq, ml, l, g) = (r.positive(0.5), r.positive(0.1), r.positive(1.0), r.positive(9.81));
    let j = match mode {
        0 => Matrix3::from_fn(|_, _| r.f64()),
        1 => {
            let a = Matrix3::from_fn(|_, _| r.f64());
            a * a.transpose()
        }
        _ => Matrix3::from_diagonal(&Vector3::new(r.positive(2e-3), r.positive(2e-3), r.positive(4e-4))),
    };
    let off = if r.byte() % 2 == 0 { r.vec3() * 0.1 } else { r.vec3() };
    match Params::new(mq, ml, j, l, off, g) {
        Ok(p) => {
            assert!(finite(&[p.quad_mass, p.load_mass, p.cable_length, p.gravity]));
            assert!(finite(p.inertia.as_slice()) && finite(p.inertia_inv.as_slice()) && finite(p.offset.as_slice()));
            p
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            Params::paper()
        }
    }
}

/// A taut state: raw (mostly refused), or projected onto the manifold (mostly accepted).
pub fn taut_state(r: &mut Reader<'_>) -> [f64; STATE_DIM] {
    let raw = r.state();
    if r.byte() % 3 == 0 {
        return raw;
    }
    match TautState::from_slice(&raw).and_then(|s| s.project_far()) {
        Ok(s) => s.to_array(),
        Err(_) => TautState::paper_initial().to_array(),
    }
}

/// A slack state with `R` pulled onto SO(3) most of the time.
pub fn slack_state(r: &mut Reader<'_>) -> SlackState {
    let raw = r.state();
    let mut s = SlackState::from_array(&raw);
    if r.byte() % 3 != 0 {
        if let Ok(t) = TautState::from_array(&raw).project_far() {
            s.rot = t.rot;
        } else {
            s.rot = Matrix3::identity();
        }
    }
    s
}

struct FixedQ([Vector3<f64>; 3]);
impl LoadAttitudeReference for FixedQ {
    fn at(&self, _t: f64) -> [Vector3<f64>; 3] {
        self.0
    }
}

struct FixedR(Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64);
impl AttitudeReference for FixedR {
    fn at(&self, _t: f64) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64) {
        (self.0, self.1, self.2, self.3)
    }
}

fn gains(r: &mut Reader<'_>) -> Gains {
    let d = Gains::default();
    if r.byte() % 2 == 0 {
        return d;
    }
    let g = Gains {
        kx: r.vec3().abs() * 4.0,
        kv: r.vec3().abs() * 4.0,
        kq: r.positive(16.0),
        kw: r.positive(6.0),
        k_r: r.positive(4.0),
        k_omega: r.positive(4.0),
        eps: r.positive(0.1),
    };
    g.validate().unwrap_or(d)
}

fn trajectory(r: &mut Reader<'_>) -> Arc<dyn Trajectory> {
    match r.byte() % 3 {
        0 => Arc::new(Circle::eq41(r.f64().abs() * 3.0, r.f64().abs() * 0.5, r.f64())),
        1 => Arc::new(Hover { point: r.vec3() }),
        _ => Arc::new(Lissajous { center: r.vec3(), amplitude: r.vec3(), frequency: r.vec3() * 0.3, phase: r.vec3() }),
    }
}

fn check_input(out: offsetquad::Result<(f64, Vector3<f64>)>) {
    if let Ok((f, m)) = out {
        assert!(f.is_finite() && finite(m.as_slice()), "controller returned f = {f}, M = {m}");
    }
}

/// The fuzz body: must never panic.
pub fn run(data: &[u8]) {
    let mut r = Reader::new(data);
    let p = params(&mut r);
    let n = 1 + (r.byte() % 3) as usize;
    let mut states = Vec::with_capacity(n * STATE_DIM);
    for _ in 0..n {
        states.extend_from_slice(&taut_state(&mut r));
    }
    let thrust: Vec<f64> = if r.byte() % 2 == 0 { vec![r.positive(5.7)] } else { (0..n).map(|_| r.positive(5.7)).collect() };
    let moment: Vec<f64> = if r.byte() % 2 == 0 { (0..3).map(|_| 0.01 * r.f64()).collect() } else { (0..3 * n).map(|_| r.f64()).collect() };
    let u = Inputs { thrust: &thrust, moment: &moment };
    let dt = r.positive(1e-3);
    let parallel = r.byte() % 2 == 0;

    let mut out = vec![0.0; n * STATE_DIM];
    if derivative_many(&p, &states, u, &mut out, parallel, &offsetquad::cancel::NEVER).is_ok() {
        assert!(finite(&out), "derivative_many returned a non-finite value");
    }
    if step_many(&p, &states, u, dt, &mut out, parallel, &offsetquad::cancel::NEVER).is_ok() {
        assert!(finite(&out), "step_many returned a non-finite value");
    }
    let mut tens = vec![0.0; n];
    if tension_many(&p, &states, u, &mut tens, &offsetquad::cancel::NEVER).is_ok() {
        assert!(finite(&tens), "tension_many returned a non-finite value");
    }
    // Wrong output lengths must be refused, not panic.
    let mut short = vec![0.0; n * STATE_DIM - 1];
    let _ = derivative_many(&p, &states, u, &mut short, parallel, &offsetquad::cancel::NEVER);
    let _ = step_many(&p, &states, u, dt, &mut short, parallel, &offsetquad::cancel::NEVER);
    let mut inplace = states.clone();
    match step_in_place(std::slice::from_ref(&p), &mut inplace, u, dt, parallel, &offsetquad::cancel::NEVER) {
        Ok(()) => assert!(finite(&inplace), "step_in_place returned a non-finite value"),
        Err(_) => {
            assert!(inplace.iter().zip(&states).all(|(a, b)| a.to_bits() == b.to_bits()), "step_in_place changed the states on error")
        }
    }

    // The hybrid step from a taut or a slack state.
    let opts = HybridOptions {
        restitution: r.f64().abs().min(1.5),
        event_tol: r.positive(1e-9),
        tension_tol: r.positive(1e-9),
        contact_speed: r.positive(1e-3),
        max_events_per_step: 1 + (r.byte() % 80) as usize,
    };
    let x = if r.byte() % 2 == 0 {
        HybridState::Taut(TautState::from_array(&states[..STATE_DIM]))
    } else {
        HybridState::Slack(slack_state(&mut r))
    };
    let (f, m) = (thrust[0], Vector3::new(moment[0], moment[1], moment[2]));
    let t0 = r.f64();
    if std::env::var_os("OFFSETQUAD_FUZZ_DEBUG").is_some() {
        eprintln!("advance: p = {p:?}\nx = {x:?}\nf = {f}, m = {m:?}, t0 = {t0}, dt = {}, opts = {opts:?}", dt.min(1.0));
    }
    if let Ok(y) = advance(&p, &x, &offsetquad::Input::new(f, m), t0, dt.min(1.0), &opts, &mut |e| {
        assert!(e.time.is_finite() && e.impulse.is_finite(), "event {e:?}")
    }) {
        assert!(finite(&y.to_array()), "advance returned a non-finite state");
    }

    // The controllers.
    let s = TautState::from_array(&states[..STATE_DIM]);
    let g = gains(&mut r);
    let traj = trajectory(&mut r);
    let t = r.f64();
    let which = r.byte();
    let mut ctrl: Option<Box<dyn Controller>> = match which % 5 {
        0 => GeometricController::paper(p, traj, g).ok().map(|c| Box::new(c) as Box<dyn Controller>),
        1 => GeometricController::zero_offset(p, traj, g).ok().map(|c| Box::new(c) as Box<dyn Controller>),
        2 => LoadAttitudeController::new(p, Arc::new(FixedQ([r.vec3(), r.vec3(), r.vec3()])), g)
            .ok()
            .map(|c| Box::new(c) as Box<dyn Controller>),
        3 => {
            let rot = TautState::from_array(&r.state()).project_far().map(|s| s.rot).unwrap_or_else(|_| Matrix3::identity());
            let reference = FixedR(rot, r.vec3(), r.vec3(), r.positive(5.7));
            QuadAttitudeController::new(p, Arc::new(reference), g).ok().map(|c| Box::new(c) as Box<dyn Controller>)
        }
        // The exact variant solves a boundary-value problem: rarer, on tame periodic references.
        _ if which % 16 == 4 => {
            let c = Arc::new(Circle::eq41(r.f64().abs().min(5.0), r.f64().abs().min(1.0), 0.0));
            GeometricController::exact(p, c, g).ok().map(|c| Box::new(c) as Box<dyn Controller>)
        }
        _ => None,
    };
    if let Some(c) = ctrl.as_mut() {
        check_input(c.compute(t, &s, None));
        check_input(c.evaluate(t, &s, Some(dt)));
        check_input(c.compute(t, &s, Some(dt)));
        c.reset();
        // A few closed-loop steps, taut or hybrid.
        let steps = 1.0 + (r.byte() % 4) as f64;
        let cable = if r.byte() % 2 == 0 { Cable::Taut } else { Cable::Hybrid(HybridOptions::default()) };
        let sim_dt = dt.clamp(1e-6, 0.05);
        let o = SimOptions {
            duration: steps * sim_dt,
            dt: sim_dt,
            record_every: 1,
            envelope: r.positive(1e4),
            cable,
            thrust_limits: None,
            diagnostics: false,
            vehicle: Default::default(),
            disturbance_fn: None,
        };
        match simulate_from(&p, c.as_mut(), &HybridState::Taut(s), &o) {
            Ok(rec) => assert!(
                finite(&rec.states) && finite(&rec.thrust) && finite(&rec.moment) && finite(&rec.tension),
                "simulate returned a non-finite record"
            ),
            Err(fail) => assert!(finite(&fail.record.states), "a failed run kept a non-finite sample"),
        }
    }
}

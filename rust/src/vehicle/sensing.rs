//! Sensing: the controller sees a noisy, delayed, possibly slower-sampled state.
//!
//! **Samples.** A measurement is taken every `period` steps (`rate` Hz rounded to a whole
//! number of steps of `dt`; every step without a rate) from the true state's taut view (the
//! state the controller would see without sensing), and held until the next one.
//! **Delay.** The controller at step `k` sees the latest measurement taken at or before step
//! `k − d`, `d = round(delay / dt)` steps; before the first delayed measurement exists it
//! sees the first one (taken at `t = 0`). **Noise** (standard deviations, each isotropic in
//! three dimensions, zero-mean Gaussian, independent between samples) respects the manifold:
//!
//! ```text
//! x_L + σ_x n,  v_L + σ_v n
//! q' = exp(hat(δ_q)) q,   δ_q = σ_q (n − (n·q) q)       (a rotation about an axis ⟂ q: on S²)
//! ω' = (ω + σ_ω n) − ((ω + σ_ω n)·q') q'               (kept ⟂ q')
//! R' = R exp(hat(δ_R)),   δ_R = σ_R n                  (body-frame attitude error, on SO(3))
//! Ω' = Ω + σ_Ω n
//! ```
//!
//! with `n` standard normal 3-vectors and `exp` Rodrigues' formula. Random numbers:
//! [`super::wind::Xoshiro256`] seeded by `seed`, part of the run (a seeded run is
//! bit-identical; `simulate_many` gives system `i` the seed `seed + i`). The delay line is a
//! ring buffer allocated once per run; the steps allocate nothing.

use super::wind::Xoshiro256;
use crate::error::{Error, Result};
use crate::math::hat;
use crate::state::TautState;
use nalgebra::{Matrix3, Vector3};

/// Most steps of delay (the ring buffer's length is bounded by it).
pub const MAX_DELAY_STEPS: usize = 1_000_000;

/// Noise standard deviations of a measurement (each ≥ 0).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Noise {
    /// Load position, m.
    pub x_load: f64,
    /// Load velocity, m/s.
    pub v_load: f64,
    /// Cable direction, rad (a rotation on S²).
    pub q: f64,
    /// Cable angular velocity, rad/s.
    pub omega: f64,
    /// Attitude, rad (the body-frame rotation vector of `R exp(hat(δ))`).
    pub rot: f64,
    /// Body angular velocity, rad/s.
    pub big_omega: f64,
}

/// What the controller's sensors do (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensing {
    /// Noise of each measurement.
    pub noise: Noise,
    /// Delay, s (≥ 0).
    pub delay: f64,
    /// Measurement rate, Hz (> 0), or None for every step.
    pub rate: Option<f64>,
    /// Seed of the noise stream.
    pub seed: u64,
}

impl Sensing {
    /// Checks the fields (the errors name them).
    pub fn new(noise: Noise, delay: f64, rate: Option<f64>, seed: u64) -> Result<Self> {
        let n = [noise.x_load, noise.v_load, noise.q, noise.omega, noise.rot, noise.big_omega];
        let names = ["x_load", "v_load", "q", "omega", "R", "Omega"];
        for (v, name) in n.iter().zip(names) {
            if !(v.is_finite() && *v >= 0.0) {
                return Err(Error::invalid(format!("noise.{name}"), v, "finite and >= 0"));
            }
        }
        if !(delay.is_finite() && delay >= 0.0) {
            return Err(Error::invalid("delay", delay, "finite and >= 0, s"));
        }
        if let Some(r) = rate {
            crate::error::check_positive("rate", r)?;
        }
        Ok(Sensing { noise, delay, rate, seed })
    }

    /// The same sensing with the seed `seed + offset` (wrapping): system `offset` of a batch.
    pub fn with_seed_offset(&self, offset: u64) -> Self {
        Sensing { seed: self.seed.wrapping_add(offset), ..*self }
    }

    /// `(delay steps, measurement period in steps)` for the step `dt` (s), checked: the rate
    /// must not exceed `1/dt` and the delay must be at most [`MAX_DELAY_STEPS`] steps.
    pub fn steps(&self, dt: f64) -> Result<(usize, usize)> {
        let d = (self.delay / dt).round();
        if d > MAX_DELAY_STEPS as f64 {
            return Err(Error::invalid(
                "delay",
                format!("{} s ({d:e} steps)", crate::error::fmt_real(self.delay)),
                format!("at most {MAX_DELAY_STEPS} steps of dt = {dt} s"),
            ));
        }
        let period = match self.rate {
            None => 1.0,
            Some(r) => {
                let m = (1.0 / (r * dt)).round();
                if r * dt > 1.0 + 1e-9 {
                    return Err(Error::invalid("rate", r, format!("at most 1/dt = {} Hz (one measurement per step)", 1.0 / dt)));
                }
                m
            }
        };
        Ok((d as usize, period as usize))
    }
}

/// `exp(hat(a))` by Rodrigues' formula (a rotation by `|a|` rad about `a`).
#[inline]
pub fn exp_so3(a: &Vector3<f64>) -> Matrix3<f64> {
    let th = a.norm();
    let k = hat(a);
    if th < 1e-8 {
        return Matrix3::identity() + k + 0.5 * k * k;
    }
    Matrix3::identity() + k * (th.sin() / th) + k * k * ((1.0 - th.cos()) / (th * th))
}

/// The sensors over one run: the noise stream and the delay line.
#[derive(Debug, Clone)]
pub struct SensorState {
    sensing: Sensing,
    rng: Xoshiro256,
    delay: usize,
    period: usize,
    /// Ring buffer of the last `delay + 1` measurements (slot `k % len`).
    ring: Vec<TautState>,
    last: TautState,
}

impl SensorState {
    /// The sensors of a run at step `dt` (s): the ring buffer is allocated here, once.
    pub fn new(s: &Sensing, dt: f64) -> Result<Self> {
        let (delay, period) = s.steps(dt)?;
        let ring = crate::alloc::try_filled("delay", delay + 1, TautState::hover(Vector3::zeros(), 0.0))?;
        let last = TautState::hover(Vector3::zeros(), 0.0);
        Ok(SensorState { sensing: *s, rng: Xoshiro256::new(s.seed), delay, period, ring, last })
    }

    fn normal3(&mut self) -> Vector3<f64> {
        let (a, b) = self.rng.normal_pair();
        let (c, _) = self.rng.normal_pair();
        Vector3::new(a, b, c)
    }

    /// One noisy measurement of `x` (module documentation). A part whose standard
    /// deviation is 0 is copied exactly (its random numbers are still drawn, so the other
    /// parts' streams do not depend on it).
    pub fn measure(&mut self, x: &TautState) -> TautState {
        let n = self.sensing.noise;
        let (nx, nv, nq, nw, nr, nb) = (self.normal3(), self.normal3(), self.normal3(), self.normal3(), self.normal3(), self.normal3());
        let mut y = *x;
        if n.x_load > 0.0 {
            y.x_l += n.x_load * nx;
        }
        if n.v_load > 0.0 {
            y.v_l += n.v_load * nv;
        }
        if n.q > 0.0 {
            let q = exp_so3(&((nq - x.q * x.q.dot(&nq)) * n.q)) * x.q;
            y.q = q / q.norm();
        }
        if n.q > 0.0 || n.omega > 0.0 {
            let w = x.omega + n.omega * nw;
            y.omega = w - y.q * y.q.dot(&w);
        }
        if n.rot > 0.0 {
            y.rot = crate::math::reorthonormalize(&(x.rot * exp_so3(&(n.rot * nr))));
        }
        if n.big_omega > 0.0 {
            y.big_omega += n.big_omega * nb;
        }
        y
    }

    /// What the controller sees at step `k` (0, 1, ...; called once per step, in order) of a
    /// run whose true taut view is `x` there.
    pub fn observe(&mut self, k: usize, x: &TautState) -> TautState {
        if k % self.period == 0 {
            self.last = self.measure(x);
        }
        let len = self.ring.len();
        self.ring[k % len] = self.last;
        let j = k.saturating_sub(self.delay);
        self.ring[j % len]
    }
}

#[cfg(test)]
mod tests {
    //! Manifold, statistics, delay and rate of the measurements.
    use super::*;
    use crate::state::MANIFOLD_TOL;

    fn state() -> TautState {
        let mut s = TautState::paper_initial();
        s.omega = Vector3::new(0.0, 0.5, 0.2);
        s.omega -= s.q * s.q.dot(&s.omega);
        s
    }

    #[test]
    fn noisy_measurements_stay_on_the_manifold_with_the_stated_spread() {
        let noise = Noise { x_load: 0.01, v_load: 0.05, q: 0.02, omega: 0.1, rot: 0.01, big_omega: 0.03 };
        let mut st = SensorState::new(&Sensing::new(noise, 0.0, None, 3).unwrap(), 1e-3).unwrap();
        let x = state();
        let n = 20_000;
        let (mut sx, mut sq, mut sr) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let y = st.measure(&x);
            y.check_manifold(MANIFOLD_TOL).unwrap();
            sx += (y.x_l - x.x_l).norm_squared();
            sq += y.q.angle(&x.q).powi(2);
            sr += crate::math::vee(&(x.rot.transpose() * y.rot)).norm_squared();
        }
        // E|σ n|² = 3σ² (x_L, R); the angle of q on S² has 2 tangent dimensions: 2σ². The
        // mean of n chi-square draws has relative sd sqrt(2/(dof n)): 5 sigma.
        for (got, want, dof) in [(sx / n as f64, 3.0 * 1e-4, 3.0), (sq / n as f64, 2.0 * 4e-4, 2.0), (sr / n as f64, 3.0 * 1e-4, 3.0)] {
            assert!((got / want - 1.0).abs() < 5.0 * (2.0 / (dof * n as f64)).sqrt(), "{got} vs {want}");
        }
    }

    #[test]
    fn delay_and_rate_shift_and_hold_the_measurements() {
        let s = Sensing::new(Noise::default(), 0.0049, Some(250.0), 0).unwrap(); // 5 steps, every 4 steps at 1 ms
        let mut st = SensorState::new(&s, 1e-3).unwrap();
        let xs: Vec<TautState> = (0..20).map(|k| TautState::hover(Vector3::new(k as f64, 0.0, 0.0), 0.0)).collect();
        let seen: Vec<f64> = (0..20).map(|k| st.observe(k, &xs[k]).x_l.x).collect();
        // Measurements at steps 0, 4, 8, ... held; seen 5 steps late; the first before that.
        let want: Vec<f64> = (0..20usize).map(|k| (k.saturating_sub(5) / 4 * 4) as f64).collect();
        assert_eq!(seen, want);
        assert!(Sensing::new(Noise::default(), 0.0, Some(2000.0), 0).unwrap().steps(1e-3).is_err());
        let e = Sensing::new(Noise { q: -1.0, ..Noise::default() }, 0.0, None, 0).unwrap_err();
        assert!(e.to_string().starts_with("noise.q"), "{e}");
    }
}

//! The vehicle types as the bindings show them: flat matrices, checked conversions, sampled
//! series and their `Display` (Python `repr`), so that `rust/python/src/vehicle.rs` only
//! converts.

use super::{Disturbance, Drag, External, Noise, Rotors, Sensing, SensorState, Wind, WindState};
use crate::error::{check_finite, check_positive, Error, Result};
use crate::state::TautState;
use nalgebra::Vector3;
use std::fmt;

impl Rotors {
    /// A command `(thrust, moment)` (N; N m, body) for [`Rotors::mix`] and
    /// [`Rotors::allocate`]: finite (errors name `thrust`, `moment[i]`).
    pub fn check_command(thrust: f64, moment: [f64; 3]) -> Result<(f64, Vector3<f64>)> {
        if !thrust.is_finite() {
            return Err(Error::invalid("thrust", thrust, "finite"));
        }
        check_finite("moment", &moment)?;
        Ok((thrust, Vector3::from(moment)))
    }

    /// The positions `(k, 3)` row-major, m, body.
    pub fn positions_flat(&self) -> Vec<f64> {
        self.positions().iter().flat_map(|p| p.iter().copied()).collect()
    }

    /// The allocation matrix `B (4, k)` row-major: `(f, M_x, M_y, M_z) = B T`.
    pub fn allocation_matrix(&self) -> Vec<f64> {
        let k = self.count();
        (0..4).flat_map(|r| (0..k).map(move |i| (r, i))).map(|(r, i)| self.allocation_column(i)[r]).collect()
    }

    /// The mixer `B⁺ (k, 4)` row-major.
    pub fn mixer_matrix(&self) -> Vec<f64> {
        (0..self.count()).flat_map(|i| self.mixer_row(i).iter().copied().collect::<Vec<_>>()).collect()
    }

    /// [`Rotors::wrench`] of `k` finite thrusts (errors name `thrusts`).
    pub fn wrench_checked(&self, thrusts: &[f64]) -> Result<(f64, Vector3<f64>)> {
        if thrusts.len() != self.count() {
            return Err(Error::invalid("thrusts", format!("{} entries", thrusts.len()), format!("shape ({},)", self.count())));
        }
        check_finite("thrusts", thrusts)?;
        let (f, m) = self.wrench(thrusts);
        if !(f.is_finite() && m.iter().all(|v| v.is_finite())) {
            return Err(Error::invalid("thrusts", crate::error::fmt_vec(thrusts), "small enough that the wrench does not overflow"));
        }
        Ok((f, m))
    }

    /// [`Rotors::mix`] refusing a command whose rotor thrusts overflow (never ±inf).
    pub fn mix_checked(&self, thrust: f64, moment: &Vector3<f64>) -> Result<[f64; super::rotors::MAX_ROTORS]> {
        let t = self.mix(thrust, moment);
        if !t[..self.count()].iter().all(|v| v.is_finite()) {
            return Err(Error::invalid(
                "moment",
                crate::error::fmt_vec(moment.as_slice()),
                "small enough that the rotor thrusts do not overflow",
            ));
        }
        Ok(t)
    }
}

/// True when every force and moment of `e` is finite.
fn external_finite(e: &External) -> bool {
    e.force_quad.iter().chain(e.moment.iter()).chain(e.force_load.iter()).all(|x| x.is_finite())
}

impl Drag {
    /// [`Drag::forces`] in a finite air velocity `wind` (m/s, world), refused (naming `wind`)
    /// when it is not finite or so large, with the state's velocities, that a force is not.
    pub fn forces_checked(&self, p: &crate::params::Params, s: &TautState, wind: [f64; 3]) -> Result<External> {
        check_finite("wind", &wind)?;
        let e = self.forces(p, s, &Vector3::from(wind));
        if !external_finite(&e) {
            return Err(Error::invalid(
                "wind",
                crate::error::fmt_vec(&wind),
                "small enough (with the state's velocities) that the drag forces stay finite",
            ));
        }
        Ok(e)
    }
}

impl Disturbance {
    /// [`Disturbance::at`] a finite time `t` (s).
    pub fn at_checked(&self, t: f64) -> Result<External> {
        if !t.is_finite() {
            return Err(Error::invalid("t", t, "finite"));
        }
        let e = self.at(t);
        if !external_finite(&e) {
            return Err(Error::invalid(
                "disturbance",
                format!("a sum that is not finite at t = {t} s"),
                "terms whose sum stays finite (each force and moment well below 1e308)",
            ));
        }
        Ok(e)
    }

    /// `Disturbance(n terms[, callback])`, the `repr` of a disturbance with or without a callback.
    pub fn describe(&self, callback: bool) -> String {
        let n = self.terms().len();
        format!("Disturbance({n} term{}{})", if n == 1 { "" } else { "s" }, if callback { ", callback" } else { "" })
    }
}

impl fmt::Display for Rotors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (k, lo, hi, c, tau) = (self.count(), self.thrust_min(), self.thrust_max(), self.yaw_coeff(), self.time_constant());
        write!(f, "Rotors(count={k}, thrust_min={lo}, thrust_max={hi}, yaw_coeff={c}, time_constant={tau})")
    }
}

impl Wind {
    /// The air velocities `(n, 3)` row-major, m/s, at `t = 0, dt, …, (n−1) dt`: what a run
    /// with step `dt` (s, > 0) holds over its steps.
    pub fn sample(&self, dt: f64, n: usize) -> Result<Vec<f64>> {
        check_positive("dt", dt)?;
        let mut st = WindState::new(self);
        let mut out = crate::alloc::try_with_capacity("n", 3 * n)?;
        for _ in 0..n {
            out.extend_from_slice(st.velocity().as_slice());
            st.advance(dt);
        }
        Ok(out)
    }

    /// Dryden only: the one-sided PSD of gust axis `axis` (0 u, 1 v, 2 w) at `omega` rad/s.
    pub fn psd_checked(&self, axis: usize, omega: f64) -> Result<f64> {
        match (self, axis) {
            (Wind::Dryden(_), 0..=2) if !omega.is_finite() => Err(Error::invalid("omega", omega, "finite (rad/s)")),
            (Wind::Dryden(d), 0..=2) => Ok(d.psd(axis, omega)),
            (Wind::Dryden(_), _) => Err(Error::invalid("axis", axis, "0, 1 or 2")),
            _ => Err(Error::invalid("psd", "a wind without turbulence", "a Wind.dryden")),
        }
    }
}

impl fmt::Display for Wind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Wind::Constant(v) => write!(f, "Wind.constant({:?})", v.as_slice()),
            Wind::Sinusoid { mean, .. } => write!(f, "Wind.sinusoid(mean={:?}, ...)", mean.as_slice()),
            Wind::Dryden(d) => write!(
                f,
                "Wind.dryden(mean={:?}, intensity={:?}, length_scale={:?}, seed={})",
                d.mean.as_slice(),
                d.intensity.as_slice(),
                d.length_scale.as_slice(),
                d.seed
            ),
        }
    }
}

impl fmt::Display for Drag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (l, q) = (self.quad_linear.as_slice(), self.quad_quadratic.as_slice());
        write!(f, "Drag(quad_linear={l:?}, quad_quadratic={q:?}, load_cd_area={}, air_density={})", self.load_cd_area, self.air_density)
    }
}

impl Noise {
    /// The parts by the names users give them, with their standard deviations.
    pub fn items(&self) -> [(&'static str, f64); 6] {
        [("x_load", self.x_load), ("v_load", self.v_load), ("q", self.q), ("omega", self.omega), ("R", self.rot), ("Omega", self.big_omega)]
    }

    /// Sets the part `key` (x_load, v_load, q, omega, R, Omega) to `sigma`.
    pub fn set(&mut self, key: &str, sigma: f64) -> Result<()> {
        let slot = match key {
            "x_load" => &mut self.x_load,
            "v_load" => &mut self.v_load,
            "q" => &mut self.q,
            "omega" => &mut self.omega,
            "R" => &mut self.rot,
            "Omega" => &mut self.big_omega,
            other => return Err(Error::invalid("noise", format!("the key {other:?}"), "x_load, v_load, q, omega, R, Omega")),
        };
        *slot = sigma;
        Ok(())
    }
}

impl Sensing {
    /// `n` noisy measurements `(n, 24)` row-major of the taut `state` (no delay, every
    /// step): for checking the noise.
    pub fn measure_many(&self, state: &TautState, n: usize) -> Result<Vec<f64>> {
        let plain = Sensing { delay: 0.0, rate: None, ..*self };
        let mut st = SensorState::new(&plain, 1.0)?;
        let mut out = crate::alloc::try_with_capacity("n", 24 * n)?;
        for _ in 0..n {
            out.extend_from_slice(&st.measure(state).to_array());
        }
        Ok(out)
    }
}

impl fmt::Display for Sensing {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Python's spelling (the binding's repr): the nonzero noise as a dict, rate None or Hz.
        let noise: Vec<String> = self.noise.items().iter().filter(|(_, v)| *v != 0.0).map(|(k, v)| format!("'{k}': {v}")).collect();
        let rate = self.rate.map_or_else(|| "None".to_string(), |r| r.to_string());
        write!(f, "Sensing(noise={{{}}}, delay={}, rate={rate}, seed={})", noise.join(", "), self.delay, self.seed)
    }
}

/// How to build a vehicle object again (its pickle, `__reduce__`): the Python factory
/// `factory` of its class (`"__new__"`: the constructor) called with `args`, then the
/// keywords `kwargs`. Every value is one the factory accepts, so the object built is equal.
#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    /// The static method of the class, or `"__new__"`.
    pub factory: &'static str,
    /// The positional arguments.
    pub args: Vec<crate::fields::Value>,
    /// The keyword arguments.
    pub kwargs: Vec<(&'static str, crate::fields::Value)>,
}

fn v3(v: &Vector3<f64>) -> crate::fields::Value {
    crate::fields::Value::vec3(v)
}

impl Spec {
    /// `factory(*args)`, no keywords.
    fn call(factory: &'static str, args: Vec<crate::fields::Value>) -> Self {
        Spec { factory, args, kwargs: Vec::new() }
    }
}

impl Rotors {
    /// `Rotors(positions, spin, thrust_max, thrust_min, yaw_coeff=, time_constant=)`.
    pub fn spec(&self) -> Spec {
        use crate::fields::Value;
        let pos: Vec<f64> = self.positions().iter().flat_map(|p| p.iter().copied()).collect();
        let args = vec![
            Value::array(pos, &[self.count(), 3]),
            Value::array1(self.spin().to_vec()),
            self.thrust_max().into(),
            self.thrust_min().into(),
        ];
        Spec {
            factory: "__new__",
            args,
            kwargs: vec![("yaw_coeff", self.yaw_coeff().into()), ("time_constant", self.time_constant().into())],
        }
    }
}

impl Wind {
    /// `Wind.constant(v)`, `Wind.sinusoid(mean, amplitude, frequency, phase)` or
    /// `Wind.dryden(mean, intensity, length_scale, seed)`.
    pub fn spec(&self) -> Spec {
        match self {
            Wind::Constant(v) => Spec::call("constant", vec![v3(v)]),
            Wind::Sinusoid { mean, amplitude, frequency, phase } => {
                Spec::call("sinusoid", vec![v3(mean), v3(amplitude), v3(frequency), v3(phase)])
            }
            Wind::Dryden(d) => {
                Spec::call("dryden", vec![v3(&d.mean), v3(&d.intensity), v3(&d.length_scale), crate::fields::Value::Int(d.seed)])
            }
        }
    }
}

impl Drag {
    /// `Drag(quad_linear, quad_quadratic, load_cd_area, air_density)`.
    pub fn spec(&self) -> Spec {
        let args = vec![v3(&self.quad_linear), v3(&self.quad_quadratic), self.load_cd_area.into(), self.air_density.into()];
        Spec::call("__new__", args)
    }
}

impl Sensing {
    /// `Sensing(noise, delay, rate, seed)`.
    pub fn spec(&self) -> Spec {
        use crate::fields::Value;
        let noise = Value::Dict(self.noise.items().iter().map(|&(k, v)| (k, Value::F64(v))).collect());
        let rate = self.rate.map_or(Value::None, Value::F64);
        Spec::call("__new__", vec![noise, self.delay.into(), rate, Value::Int(self.seed)])
    }
}

impl Disturbance {
    /// Each term as a disturbance of its own, in order (their sum is `self`).
    pub fn split(&self) -> Vec<Disturbance> {
        self.terms().iter().filter_map(|&(shape, e)| Disturbance::new(shape, e).ok()).collect()
    }

    /// The spec of a one-term disturbance (`Disturbance.constant(force_quad, moment,
    /// force_load)`, `.sinusoid(frequency, ..., phase)`, `.pulse(start, duration, ...)`);
    /// None for any other count (its pickle is the sum of [`Disturbance::split`]).
    pub fn spec(&self) -> Option<Spec> {
        let [(shape, e)] = self.terms() else { return None };
        let forces = [v3(&e.force_quad), v3(&e.moment), v3(&e.force_load)];
        Some(match *shape {
            super::Shape::Constant => Spec::call("constant", forces.to_vec()),
            super::Shape::Sinusoid { frequency, phase } => {
                Spec::call("sinusoid", [vec![frequency.into()], forces.to_vec(), vec![phase.into()]].concat())
            }
            super::Shape::Pulse { start, duration } => Spec::call("pulse", [vec![start.into(), duration.into()], forces.to_vec()].concat()),
        })
    }
}

//! External disturbances as functions of time: a force on the quadrotor (N, world, at its
//! centre of mass), a moment on it (N m, body) and a force on the load (N, world).
//!
//! A [`Disturbance`] is a sum of up to [`MAX_TERMS`] terms, each a value
//! ([`crate::dynamics::External`]) times a shape in time: constant (1), sinusoid
//! (`sin(2π f t + φ)`, Hz, rad) or pulse (1 on `start ≤ t < start + duration`, s). Like the
//! controller's input it is sampled at each control sample `t_k` and held over the step (a
//! pulse's edges fall on the step grid), in the taut and the hybrid cable models.

use crate::dynamics::hybrid::HybridState;
use crate::dynamics::External;
use crate::error::{check_finite, Error, Result};

/// Most terms of a [`Disturbance`].
pub const MAX_TERMS: usize = 8;

/// The shape in time of one term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// 1 at all times.
    Constant,
    /// `sin(2π frequency t + phase)`: Hz, rad.
    Sinusoid {
        /// Frequency, Hz (≥ 0).
        frequency: f64,
        /// Phase, rad.
        phase: f64,
    },
    /// 1 on `start ≤ t < start + duration`, 0 elsewhere: s.
    Pulse {
        /// Start, s.
        start: f64,
        /// Length, s (> 0).
        duration: f64,
    },
}

impl Shape {
    /// The shape's value at `t` (s).
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        match *self {
            Shape::Constant => 1.0,
            Shape::Sinusoid { frequency, phase } => (std::f64::consts::TAU * frequency * t + phase).sin(),
            Shape::Pulse { start, duration } => f64::from(u8::from(t >= start && t < start + duration)),
        }
    }
}

/// A disturbance: the sum of its terms (module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    terms: [(Shape, External); MAX_TERMS],
    count: usize,
}

fn check_value(v: &External) -> Result<()> {
    check_finite("force_quad", v.force_quad.as_slice())?;
    check_finite("moment", v.moment.as_slice())?;
    check_finite("force_load", v.force_load.as_slice())
}

impl Disturbance {
    /// One term: `value` times `shape` (checked: finite values, frequency ≥ 0, pulse
    /// duration > 0; errors name the field).
    pub fn new(shape: Shape, value: External) -> Result<Self> {
        check_value(&value)?;
        match shape {
            Shape::Constant => {}
            Shape::Sinusoid { frequency, phase } => {
                if !(frequency.is_finite() && frequency >= 0.0) {
                    return Err(Error::invalid("frequency", frequency, "finite and >= 0, Hz"));
                }
                check_finite("phase", &[phase])?;
            }
            Shape::Pulse { start, duration } => {
                check_finite("start", &[start])?;
                crate::error::check_positive("duration", duration)?;
            }
        }
        let mut terms = [(Shape::Constant, External::default()); MAX_TERMS];
        terms[0] = (shape, value);
        Ok(Disturbance { terms, count: 1 })
    }

    /// No terms (zero at all times): the native part of a callback disturbance.
    pub fn zero() -> Self {
        Disturbance { terms: [(Shape::Constant, External::default()); MAX_TERMS], count: 0 }
    }

    /// The sum of two disturbances (at most [`MAX_TERMS`] terms in all).
    pub fn plus(&self, other: &Disturbance) -> Result<Self> {
        if self.count + other.count > MAX_TERMS {
            return Err(Error::invalid("disturbance", format!("{} terms", self.count + other.count), format!("at most {MAX_TERMS} terms")));
        }
        let mut out = *self;
        out.terms[self.count..self.count + other.count].copy_from_slice(&other.terms[..other.count]);
        out.count += other.count;
        Ok(out)
    }

    /// The terms, in order.
    pub fn terms(&self) -> &[(Shape, External)] {
        &self.terms[..self.count]
    }

    /// The disturbance at `t` (s).
    #[inline]
    pub fn at(&self, t: f64) -> External {
        let mut e = External::default();
        for (shape, v) in self.terms() {
            let a = shape.at(t);
            e.force_quad += v.force_quad * a;
            e.moment += v.moment * a;
            e.force_load += v.force_load * a;
        }
        e
    }
}

/// A disturbance computed by the caller at each control sample from the time and the true
/// state (e.g. a Python function, for experiments). It is held over the step like the native
/// forms and added to them; `Sync` so that the run options stay shareable.
pub trait DisturbanceFn: Sync {
    /// The external forces at the sample `t` (s) in the true state `x` (an error stops the
    /// run at `t`, keeping its record).
    fn at(&self, t: f64, x: &HybridState) -> Result<External>;
}

/// A borrowed [`DisturbanceFn`] in [`crate::sim::SimOptions::disturbance_fn`]: a reference,
/// so the options stay `Copy`; equal when it is the same object.
#[derive(Clone, Copy)]
pub struct DisturbanceCallback<'a>(pub &'a dyn DisturbanceFn);

impl std::fmt::Debug for DisturbanceCallback<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("DisturbanceCallback(..)")
    }
}

impl PartialEq for DisturbanceCallback<'_> {
    fn eq(&self, other: &Self) -> bool {
        std::ptr::addr_eq(self.0, other.0)
    }
}

impl DisturbanceCallback<'_> {
    /// The callback's forces at `(t, x)` plus `native`, checked finite (a non-finite value is
    /// an error naming the part and the time).
    pub fn add_to(&self, native: External, t: f64, x: &HybridState) -> Result<External> {
        let e = self.0.at(t, x)?;
        for (name, v) in [("force_quad", &e.force_quad), ("moment", &e.moment), ("force_load", &e.force_load)] {
            if !v.iter().all(|c| c.is_finite()) {
                return Err(Error::invalid(
                    format!("the disturbance callback's {name} at t = {t} s"),
                    format!("{:?}", v.as_slice()),
                    "finite",
                ));
            }
        }
        Ok(External {
            force_quad: native.force_quad + e.force_quad,
            moment: native.moment + e.moment,
            force_load: native.force_load + e.force_load,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn terms_add_and_shapes_are_what_they_say() {
        let f = External { force_quad: Vector3::new(1.0, 0.0, 0.0), ..Default::default() };
        let l = External { force_load: Vector3::new(0.0, 0.0, -2.0), ..Default::default() };
        let d = Disturbance::new(Shape::Constant, f)
            .unwrap()
            .plus(&Disturbance::new(Shape::Pulse { start: 1.0, duration: 0.5 }, l).unwrap())
            .unwrap();
        assert_eq!(d.at(0.5), f);
        assert_eq!(d.at(1.2).force_load, Vector3::new(0.0, 0.0, -2.0));
        assert_eq!(d.at(1.5).force_load, Vector3::zeros());
        let s = Disturbance::new(Shape::Sinusoid { frequency: 2.0, phase: 0.5 }, f).unwrap();
        assert!((s.at(0.1).force_quad.x - (std::f64::consts::TAU * 0.2 + 0.5).sin()).abs() < 1e-15);
        assert!(Disturbance::new(Shape::Pulse { start: 0.0, duration: 0.0 }, f).unwrap_err().to_string().starts_with("duration"));
    }
}

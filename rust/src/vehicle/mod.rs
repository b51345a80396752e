//! What a real vehicle adds to the paper's plant, as an optional stage of the closed loop
//! ([`crate::sim::SimOptions::vehicle`]): rotors with limits and lag ([`rotors`]), wind
//! ([`wind`]), drag ([`aero`]), sensing ([`sensing`]) and disturbances ([`disturbance`]).
//!
//! With [`Vehicle::default`] (nothing added) the loop is exactly the paper's: the stage is
//! skipped and runs are bit-identical to those without it.

pub mod aero;
pub mod batch;
pub mod disturbance;
mod present;
pub use present::Spec;
pub mod rotors;
pub mod sensing;
pub mod wind;

pub use aero::{Drag, External};
pub use disturbance::{Disturbance, DisturbanceCallback, DisturbanceFn, Shape};
pub use rotors::{Allocation, RotorState, RotorStats, Rotors, MAX_ROTORS};
pub use sensing::{Noise, Sensing, SensorState};
pub use wind::{Dryden, Wind, WindState};

/// The vehicle effects of a run (none by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vehicle {
    /// Rotors between the controller's `(f, M)` and the body (None: the body receives the
    /// commanded `(f, M)`).
    pub rotors: Option<Rotors>,
    /// The air velocity (None: still air). Only matters with `drag`.
    pub wind: Option<Wind>,
    /// Drag on the quadrotor and the load (None: none).
    pub drag: Option<Drag>,
    /// What the controller sees (None: the true state).
    pub sensing: Option<Sensing>,
    /// External forces as functions of time (None: none).
    pub disturbance: Option<Disturbance>,
}

impl Vehicle {
    /// True when nothing is added to the paper's plant.
    pub fn is_none(&self) -> bool {
        self.rotors.is_none() && !self.has_aero() && self.sensing.is_none() && self.disturbance.is_none()
    }

    /// True when the plant has drag (the taut step then goes through
    /// [`aero::step_taut_external`]).
    pub fn has_aero(&self) -> bool {
        self.drag.is_some()
    }

    /// True when external forces act (drag or a disturbance).
    pub fn has_external(&self) -> bool {
        self.drag.is_some() || self.disturbance.is_some()
    }

    /// The vehicle of system `i` of a batch: its own Dryden and sensor streams (seed + i).
    pub fn for_system(&self, i: usize) -> Self {
        Vehicle {
            wind: self.wind.map(|w| w.with_seed_offset(i as u64)),
            sensing: self.sensing.map(|s| s.with_seed_offset(i as u64)),
            ..*self
        }
    }
}

#[cfg(test)]
mod tests;

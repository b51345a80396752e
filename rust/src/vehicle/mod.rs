//! What a real vehicle adds to the paper's plant, as an optional stage of the closed loop
//! ([`crate::sim::SimOptions::vehicle`]): rotors with limits and lag ([`rotors`]).
//!
//! With [`Vehicle::default`] (nothing added) the loop is exactly the paper's: the stage is
//! skipped and runs are bit-identical to those without it.

pub mod rotors;

pub use rotors::{Allocation, RotorState, RotorStats, Rotors, MAX_ROTORS};

/// The vehicle effects of a run (none by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vehicle {
    /// Rotors between the controller's `(f, M)` and the body (None: the body receives the
    /// commanded `(f, M)`).
    pub rotors: Option<Rotors>,
}

impl Vehicle {
    /// True when nothing is added to the paper's plant.
    pub fn is_none(&self) -> bool {
        self.rotors.is_none()
    }
}

#[cfg(test)]
mod tests;

//! Equations of motion: the taut cable (paper eq. 7-11, corrected in equations.md §2), the
//! slack cable (eq. 12-14), the impact map and the hybrid switching between them (§3).

pub mod hybrid;
pub mod impact;
pub mod slack;
pub mod taut;

pub use taut::{angular_momentum, energy, linear_momentum, taut_derivative, tension};

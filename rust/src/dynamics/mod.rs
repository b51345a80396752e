//! Equations of motion: the taut cable (paper eq. 7-11, corrected in equations.md §2).

pub mod taut;

pub use taut::{angular_momentum, energy, linear_momentum, taut_derivative, tension};

//! Equations of motion: the taut cable (paper eq. 7-11, corrected in equations.md §2), the
//! slack cable (eq. 12-14), the impact map and the hybrid switching between them (§3).

pub mod hybrid;
pub mod impact;
pub mod slack;
pub mod taut;

pub use taut::{angular_momentum, energy, linear_momentum, step_taut, step_taut_with_tension, taut_derivative, tension};

use nalgebra::Vector3;

/// The input held over a step: thrust `f` (N, along `b3 = R e3`) and moment `M` (N m, body).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    /// Thrust, N.
    pub thrust: f64,
    /// Moment, N m, body.
    pub moment: Vector3<f64>,
}

impl Input {
    /// The input `(thrust, moment)`.
    #[inline]
    pub fn new(thrust: f64, moment: Vector3<f64>) -> Self {
        Input { thrust, moment }
    }
}

//! Equations of motion: the taut cable (paper eq. 7-11, corrected in equations.md §2), the
//! slack cable (eq. 12-14), the impact map and the hybrid switching between them (§3).

pub mod hybrid;
pub mod impact;
pub mod slack;
pub mod taut;

pub use taut::{angular_momentum, energy, linear_momentum, step_taut, step_taut_with_tension, taut_derivative, tension};

use nalgebra::Vector3;

/// The input held over a step: thrust `f` (N, along `b3 = R e3`) and moment `M` (N m, body),
/// and forces from outside held with it (zero for the paper's plant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    /// Thrust, N.
    pub thrust: f64,
    /// Moment, N m, body.
    pub moment: Vector3<f64>,
    /// External forces held over the step (issue 16; zero: the paper's equations exactly).
    pub external: External,
}

impl Input {
    /// The input `(thrust, moment)` without external forces.
    #[inline]
    pub fn new(thrust: f64, moment: Vector3<f64>) -> Self {
        Input { thrust, moment, external: External::default() }
    }
}

/// Forces and moment from outside the system (drag, disturbances), see
/// `crate::vehicle::aero` for how they enter the equations.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct External {
    /// Force on the quadrotor at its centre of mass, N, world.
    pub force_quad: Vector3<f64>,
    /// Moment on the quadrotor, N m, body.
    pub moment: Vector3<f64>,
    /// Force on the load, N, world.
    pub force_load: Vector3<f64>,
}

impl External {
    /// True when every entry is zero (the paper's equations are then used unchanged).
    #[inline]
    pub fn is_zero(&self) -> bool {
        self.force_quad == Vector3::zeros() && self.moment == Vector3::zeros() && self.force_load == Vector3::zeros()
    }
}

//! Equations of motion: the taut cable (paper eq. 7-11, corrected in equations.md §2), the
//! slack cable (eq. 12-14), the impact map and the hybrid switching between them (§3).

pub mod hybrid;
pub mod impact;
pub mod slack;
pub mod taut;

pub use taut::{angular_momentum, energy, linear_momentum, step_taut, step_taut_with_tension, taut_derivative, tension};

use crate::params::Params;
use crate::state::TautState;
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

/// The time derivative of a taut state and the tension with the external forces `ext`
/// (see `crate::vehicle::aero`); `thrust` N along `b3`, `moment` N m body.
#[inline]
pub fn taut_derivative_external(p: &Params, s: &TautState, thrust: f64, moment: &Vector3<f64>, ext: &External) -> (TautState, f64) {
    taut::taut_derivative_forced(p, s, thrust, moment, Some(&[ext.force_quad, ext.moment, ext.force_load]))
}

/// The slack derivative (paper eq. 12-14) with the external forces `ext`:
/// `v̇_L = F_L/m_L − g e3`, `v̇_Q = (f b3 + F_Q)/m_Q − g e3`, `Ω̇ = J⁻¹(M + M_e − Ω × JΩ)`.
#[inline]
pub fn slack_derivative_external(
    p: &Params,
    s: &crate::state::SlackState,
    thrust: f64,
    moment: &Vector3<f64>,
    ext: &External,
) -> crate::state::SlackState {
    let mut d = slack::slack_derivative(p, s, thrust, &(moment + ext.moment));
    d.v_l += ext.force_load / p.load_mass;
    d.v_q += ext.force_quad / p.quad_mass;
    d
}

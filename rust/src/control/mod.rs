//! Controllers of Section IV: the offset controller C_O (Steps 1-5, eq. 23-31), the
//! zero-offset controller C_Z it is compared with, their gains, and the attitude-only goals.
//!
//! Every controller maps `(t, state)` to the input `(f, M)`: thrust f (N, along b3) and
//! moment M (N m, body), held by the simulator over one step (zero-order hold).

pub mod attitude;
pub mod errors;
pub mod geometric;

pub use attitude::{AttitudeReference, LoadAttitudeController, LoadAttitudeReference, QuadAttitudeController};
pub use errors::TrackingErrors;
pub use geometric::{GeometricController, Variant};

use crate::error::{check_finite, check_positive, Error, Result};
use crate::state::TautState;
use nalgebra::Vector3;

/// The largest gain [`Gains::validate`] accepts (also for `kR/eps²` and `kOmega/eps`):
/// beyond it the feedback overflows long before it means anything.
pub const MAX_GAIN: f64 = 1e12;

/// The gains of C_O and C_Z. All are acceleration-level (they multiply inertia terms).
///
/// `kx`, `kv` are the diagonals of the load position/velocity gains (1/s², 1/s), `kq`, `kw`
/// the load-attitude gains (1/s², 1/s), `k_r`, `k_omega` and `eps` the attitude gains
/// `k_R/ε²` (1/s²) and `k_Ω/ε` (1/s) of eq. 23.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Load position gain diagonal `k_x`, 1/s².
    pub kx: Vector3<f64>,
    /// Load velocity gain diagonal `k_v`, 1/s.
    pub kv: Vector3<f64>,
    /// Load-attitude gain `k_q`, 1/s².
    pub kq: f64,
    /// Load-attitude rate gain `k_ω`, 1/s.
    pub kw: f64,
    /// Attitude gain `k_R` (scaled by 1/ε²).
    pub k_r: f64,
    /// Angular-velocity gain `k_Ω` (scaled by 1/ε).
    pub k_omega: f64,
    /// Time-scale separation `ε` of the attitude loop.
    pub eps: f64,
}

impl Default for Gains {
    /// control.md §5: `k_x = (2, 2, 4)`, `k_v = (2.5, 2.5, 4)`, `k_q = 16`, `k_ω = 6`,
    /// `k_R = 4`, `k_Ω = 4`, `ε = 0.1` (attitude loop critically damped at 20 rad/s).
    fn default() -> Self {
        Gains { kx: Vector3::new(2.0, 2.0, 4.0), kv: Vector3::new(2.5, 2.5, 4.0), kq: 16.0, kw: 6.0, k_r: 4.0, k_omega: 4.0, eps: 0.1 }
    }
}

impl Gains {
    /// Gains C1 of control.md §7 (4), for the exact variant: the defaults with
    /// `k_q = 25`, `k_ω = 8`, `ε = 0.07`.
    pub fn exact() -> Self {
        Gains { kq: 25.0, kw: 8.0, eps: 0.07, ..Gains::default() }
    }

    /// Checks that every gain is finite, > 0 and at most [`MAX_GAIN`], and that the
    /// applied attitude gains `kR/eps²` and `kOmega/eps` are at most [`MAX_GAIN`] too.
    pub fn validate(&self) -> Result<Self> {
        for (name, v) in [("kx", &self.kx), ("kv", &self.kv)] {
            check_finite(name, v.as_slice())?;
            if v.iter().any(|x| *x <= 0.0) {
                return Err(Error::invalid(name, crate::params::fmt_vec(v.as_slice()), "three gains > 0"));
            }
        }
        for (name, x) in [("kq", self.kq), ("kw", self.kw), ("kR", self.k_r), ("kOmega", self.k_omega), ("eps", self.eps)] {
            check_positive(name, x)?;
        }
        for (name, x) in [
            ("kx", self.kx.max()),
            ("kv", self.kv.max()),
            ("kq", self.kq),
            ("kw", self.kw),
            ("kR", self.k_r),
            ("kOmega", self.k_omega),
            ("eps", self.eps),
        ] {
            if x > MAX_GAIN {
                return Err(Error::invalid(name, x, format!("<= {MAX_GAIN:e}")));
            }
        }
        // The gains the attitude loop actually applies.
        for (name, x) in [("kR/eps^2", self.k_r / (self.eps * self.eps)), ("kOmega/eps", self.k_omega / self.eps)] {
            if x.is_nan() || x > MAX_GAIN {
                return Err(Error::invalid(name, x, format!("<= {MAX_GAIN:e} (raise eps or lower the gain)")));
            }
        }
        Ok(*self)
    }
}

/// Refuses a non-finite controller output (a state, reference or gain that overflows),
/// so that no controller ever hands back NaN or inf.
pub(crate) fn check_input(thrust: f64, moment: &Vector3<f64>) -> Result<()> {
    if thrust.is_finite() && moment.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::invalid(
            "controller output",
            format!("f = {thrust}, M = {}", crate::params::fmt_vec(moment.as_slice())),
            "finite (check the state, the reference and the gains)",
        ))
    }
}

/// A feedback law `(t, state) -> (f, M)`.
pub trait Controller: Send {
    /// The input to hold from time `t` (s) at the taut state `s`: thrust (N) and moment
    /// (N m, body).
    fn compute(&mut self, t: f64, s: &TautState) -> Result<(f64, Vector3<f64>)>;

    /// Forgets any memory (the previous W2c, the previous input).
    fn reset(&mut self) {}

    /// The tracking errors of the last [`Controller::compute`].
    fn errors(&self) -> TrackingErrors {
        TrackingErrors::default()
    }

    /// The desired load position at `t` (m, world), if the controller tracks one.
    fn desired_load_position(&self, _t: f64) -> Option<Vector3<f64>> {
        None
    }

    /// Told by the simulator how long each input is held (s); `None` for a user's own
    /// loop. Controllers with hold compensation (control.md §7 (3)) use it.
    fn set_hold(&mut self, _dt: Option<f64>) {}

    /// Told by the simulator the time grid it will evaluate the controller on:
    /// `t0 + k dt`, `k = 0..=steps`. Controllers may precompute their feed-forward there
    /// (it must not change the results).
    fn prepare(&mut self, _t0: f64, _dt: f64, _steps: usize) {}
}

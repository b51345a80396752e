//! # offsetquad
//!
//! Dynamics and geometric control of a quadrotor carrying a point-mass load on a cable
//! that hangs from a suspension point **offset** from the quadrotor's centre of mass
//! (Zeng & Sreenath, "Geometric Control of a Quadrotor with a Load Suspended from an
//! Offset"), with the paper's typos corrected as in `equations.md`.
//!
//! ## Frames and units
//! SI units. World frame: z up, gravity `−g e3`. `R` maps body to world; `Ω` (`big_omega`)
//! is the body angular velocity; `q` is the unit vector from the suspension point `S` to
//! the load; `ω` (`omega`) is the load's angular velocity in the world frame,
//! `q̇ = ω × q`, `ω·q = 0`; `x_Q = x_L − L q − R r` with `r` the offset in the body frame.
//! Thrust `f` acts along `b3 = R e3`; the moment `M` is in the body frame.
//!
//! ## State layout
//! Taut: `x_L(3) v_L(3) q(3) ω(3) R(9, row-major) Ω(3)` ([`TautState`]).
//! Slack: `x_L(3) v_L(3) x_Q(3) v_Q(3) R(9, row-major) Ω(3)` ([`SlackState`]).
//!
//! ```
//! use offsetquad::{Params, TautState, step_taut};
//! use nalgebra::Vector3;
//! let p = Params::paper();
//! let (f, m) = p.hover_input();
//! let s0 = TautState::hover(Vector3::zeros(), 0.0);
//! let s1 = step_taut(&p, &s0, f, &m, 1e-3);
//! approx::assert_relative_eq!(s1.x_l, s0.x_l, epsilon = 1e-12);
//! ```
//!
//! Nothing on the stepping path allocates; every simulation runs in `f64` (the dynamics and
//! the controller are generic over the scalar so that [`linear`] can differentiate them).
//! This crate knows nothing of Python: the extension module `offsetquad._core` is the separate crate in `rust/python/`.

#![deny(missing_docs)]

pub mod alloc;
pub mod batch;
pub mod callback;
pub mod cancel;
pub mod control;
pub mod controller_batch;
pub mod diagnostics;
pub mod dynamics;
pub mod error;
pub mod exact;
pub mod fields;
pub mod flatness;
pub mod fourier;
pub mod integrate;
pub mod jet;
pub mod lane_kernel;
pub mod lanes;
pub mod linear;
pub mod many;
pub mod math;
pub mod min_snap;
mod multiversion;
pub mod parallel;
pub mod params;
pub mod present;
pub mod pystub;
pub mod run_spec;
pub mod sim;
pub mod slack_batch;
pub mod stack;
pub mod state;
#[doc(hidden)]
pub mod test_support;
pub mod trajectory;
pub mod vehicle;

pub use dynamics::hybrid::{advance, advance_in_pieces, Event, EventKind, HybridOptions, HybridState, Mode};
pub use dynamics::impact::impact;
pub use dynamics::slack::{slack_derivative, slack_energy, step_slack, to_slack, to_taut};
pub use dynamics::{angular_momentum, energy, linear_momentum, taut_derivative, tension};
pub use dynamics::{step_taut, Input};
pub use error::{Error, Result};
pub use integrate::{rk4, Axpy};
pub use params::Params;
pub use state::{SlackState, TautState, MANIFOLD_TOL, STATE_DIM};

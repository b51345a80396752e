//! The taut and slack states and their flat 24-entry layouts.
//!
//! Taut layout: `x_L(3) v_L(3) q(3) omega(3) R(9, row-major) Omega(3)`.
//! Slack layout: `x_L(3) v_L(3) x_Q(3) v_Q(3) R(9, row-major) Omega(3)`.
//! World frame for positions, velocities, `q` and `omega`; `R` maps body to world;
//! `Omega` is in the body frame. SI units.

use crate::cancel::Cancel;
use crate::error::fmt_vec;
use crate::error::{check_finite, Error, Result, ShapeError};
use crate::math::{c, nearest_rotation, orthogonality_error, project_sphere, reorthonormalize_lanes, rot_x, rot_z, Real};
use crate::params::Params;
use nalgebra::{Matrix3, SimdRealField, Vector3};

/// Number of entries of a flat state (taut or slack).
pub const STATE_DIM: usize = 24;

/// Tolerance of [`TautState::check_manifold`] used by the dynamics entry points:
/// `| |q| − 1 |`, `|ω·q| / max(1, |ω|)` and `‖RᵀR − I‖` (max entry) must not exceed it.
/// States produced by the integrator are within 1e-15; the looser bound lets a user's own
/// integrator drift a little while still catching a wrong layout.
pub const MANIFOLD_TOL: f64 = 1e-6;

/// Default tolerance of [`TautState::checked`] as Python's `check_state` and `oq.state`
/// use it (`STATE_TOL`): the same three quantities as [`MANIFOLD_TOL`], held tighter for a
/// state a user packs by hand.
pub const STATE_TOL: f64 = 1e-9;

/// The taut-cable state on `TQ = T(R³ × S² × SO(3))`, in the scalar `T` (`f64`; the dual
/// numbers of [`crate::linear`] carry a tangent vector along).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TautState<T = f64> {
    /// Load position `x_L`, m, world.
    pub x_l: Vector3<T>,
    /// Load velocity `v_L`, m/s, world.
    pub v_l: Vector3<T>,
    /// Cable direction `q ∈ S²`, from the suspension point to the load, world.
    pub q: Vector3<T>,
    /// Cable angular velocity `ω` (`q̇ = ω × q`, `ω·q = 0`), rad/s, world.
    pub omega: Vector3<T>,
    /// Quadrotor attitude `R ∈ SO(3)`, body to world.
    pub rot: Matrix3<T>,
    /// Quadrotor angular velocity `Ω`, rad/s, body.
    pub big_omega: Vector3<T>,
}

/// The slack-cable state: load and quadrotor fly free (paper eq. 12-14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlackState {
    /// Load position `x_L`, m, world.
    pub x_l: Vector3<f64>,
    /// Load velocity `v_L`, m/s, world.
    pub v_l: Vector3<f64>,
    /// Quadrotor CoM position `x_Q`, m, world.
    pub x_q: Vector3<f64>,
    /// Quadrotor CoM velocity `v_Q`, m/s, world.
    pub v_q: Vector3<f64>,
    /// Quadrotor attitude `R`, body to world.
    pub rot: Matrix3<f64>,
    /// Quadrotor angular velocity `Ω`, rad/s, body.
    pub big_omega: Vector3<f64>,
}

#[inline]
fn v3(a: &[f64], i: usize) -> Vector3<f64> {
    Vector3::new(a[i], a[i + 1], a[i + 2])
}

#[inline]
fn mat_row_major(a: &[f64], i: usize) -> Matrix3<f64> {
    Matrix3::new(a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5], a[i + 6], a[i + 7], a[i + 8])
}

#[inline]
fn put3(out: &mut [f64], i: usize, v: &Vector3<f64>) {
    out[i..i + 3].copy_from_slice(v.as_slice());
}

#[inline]
fn put_mat(out: &mut [f64], i: usize, m: &Matrix3<f64>) {
    for r in 0..3 {
        for c in 0..3 {
            out[i + 3 * r + c] = m[(r, c)];
        }
    }
}

/// Shared layout code for the two 24-entry states: four vectors, a matrix, a vector.
macro_rules! flat_layout {
    ($ty:ident, $a:ident, $b:ident, $c:ident, $d:ident) => {
        impl $ty {
            /// Reads the flat layout (`R` row-major). Panics if `a.len() < 24`; use
            /// [`Self::from_slice`] for a checked read.
            #[inline]
            pub fn from_array(a: &[f64]) -> Self {
                $ty { $a: v3(a, 0), $b: v3(a, 3), $c: v3(a, 6), $d: v3(a, 9), rot: mat_row_major(a, 12), big_omega: v3(a, 21) }
            }

            /// Reads the flat layout, checking the length and finiteness.
            pub fn from_slice(a: &[f64]) -> Result<Self> {
                if a.len() != STATE_DIM {
                    return Err(Error::invalid("state", format!("length {}", a.len()), "24 entries"));
                }
                check_finite("state", a)?;
                Ok(Self::from_array(a))
            }

            /// Writes the flat layout into `out[..24]`.
            #[inline]
            pub fn write_to(&self, out: &mut [f64]) {
                put3(out, 0, &self.$a);
                put3(out, 3, &self.$b);
                put3(out, 6, &self.$c);
                put3(out, 9, &self.$d);
                put_mat(out, 12, &self.rot);
                put3(out, 21, &self.big_omega);
            }

            /// The flat layout as an array.
            #[inline]
            pub fn to_array(&self) -> [f64; STATE_DIM] {
                let mut out = [0.0; STATE_DIM];
                self.write_to(&mut out);
                out
            }

            /// True when every entry is finite.
            #[inline]
            pub fn is_finite(&self) -> bool {
                // Branch-free over the flat copy (the chained iterators with `all` cost ~500
                // instructions per state in batches).
                crate::math::all_finite(&self.to_array())
            }
        }
    };
}

flat_layout!(TautState, x_l, v_l, q, omega);
flat_layout!(SlackState, x_l, v_l, x_q, v_q);

impl SlackState {
    /// `self + h d`, entry by entry in the embedding space (the RK4 stage update).
    #[inline]
    pub fn axpy(&self, h: f64, d: &Self) -> Self {
        SlackState {
            x_l: self.x_l + d.x_l * h,
            v_l: self.v_l + d.v_l * h,
            x_q: self.x_q + d.x_q * h,
            v_q: self.v_q + d.v_q * h,
            rot: self.rot + d.rot * h,
            big_omega: self.big_omega + d.big_omega * h,
        }
    }
}

impl<T: SimdRealField + Copy> TautState<T> {
    /// `self + h d`, entry by entry in the embedding space (the RK4 stage update).
    #[inline(always)]
    pub fn axpy(&self, h: f64, d: &Self) -> Self {
        let h: T = c(h);
        TautState {
            x_l: self.x_l + d.x_l * h,
            v_l: self.v_l + d.v_l * h,
            q: self.q + d.q * h,
            omega: self.omega + d.omega * h,
            rot: self.rot + d.rot * h,
            big_omega: self.big_omega + d.big_omega * h,
        }
    }

    /// [`Self::project`] lane by lane (any scalar; [`crate::lane_kernel`] transcribes it on
    /// 4-system lanes): the projected state and the mask of the lanes whose `R` was too
    /// far from SO(3) for the Newton–Schulz iterations (see
    /// [`crate::math::reorthonormalize_lanes`]); those lanes need the scalar path.
    #[inline(always)]
    pub fn project_lanes(&self) -> (Self, T::SimdBool) {
        let (q, omega) = project_sphere(&self.q, &self.omega);
        let (rot, far) = reorthonormalize_lanes(&self.rot);
        (TautState { q, omega, rot, ..*self }, far)
    }
}

impl<T: Real> TautState<T> {
    /// Projects back onto the manifold: `|q| = 1`, `ω·q = 0`, `R ∈ SO(3)` (polar factor).
    /// An `R` with no rotation near it (singular or not finite: a step far too long for the
    /// state's rates) has none to project to: its entries come back NaN, so that every
    /// step's finite check refuses the step instead of passing on a matrix that is no
    /// rotation (`a_step_whose_rotation_cannot_be_projected_is_refused`).
    #[inline(always)]
    pub fn project(&self) -> Self {
        let (y, far) = self.project_lanes();
        if far {
            return TautState { rot: crate::math::far_rotation(&self.rot), ..y };
        }
        y
    }
}

impl TautState {
    /// The load hanging still below the suspension point (`q = −e3`, everything at rest),
    /// the quadrotor level with yaw `yaw` (rad) about world z. With
    /// [`Params::hover_input`] this is an equilibrium.
    pub fn hover(x_l: Vector3<f64>, yaw: f64) -> Self {
        TautState { x_l, v_l: Vector3::zeros(), q: -Vector3::z(), omega: Vector3::zeros(), rot: rot_z(yaw), big_omega: Vector3::zeros() }
    }

    /// [`Self::hover`] of user input: `x_l` and `yaw` must be finite (messages name them).
    pub fn hover_checked(x_l: Vector3<f64>, yaw: f64) -> Result<Self> {
        crate::error::check_finite("x_load", x_l.as_slice())?;
        match yaw.is_finite() {
            true => Ok(Self::hover(x_l, yaw)),
            false => Err(Error::invalid("yaw", yaw, "finite")),
        }
    }

    /// A packed state checked (`offsetquad._core.check_state`, behind `oq.state`): `tol`
    /// finite and >= 0, the entries finite and on the manifold to `tol`; with `project`, first
    /// pulled onto the manifold ([`Self::project_far`]).
    pub fn checked(a: &[f64], tol: f64, project: bool) -> Result<Self> {
        if !(tol.is_finite() && tol >= 0.0) {
            return Err(Error::invalid("tol", tol, "finite and >= 0"));
        }
        let x = TautState::from_slice(a)?;
        let x = if project { x.project_far()? } else { x };
        x.check_manifold(tol)?;
        Ok(x)
    }

    /// The initial state of the paper experiments (control.md §5): `x_L = (−1, −1, 1)`,
    /// `q = (−1, 0, 0)` (cable horizontal), `R = R_x(30°)`, all velocities zero.
    pub fn paper_initial() -> Self {
        TautState {
            x_l: Vector3::new(-1.0, -1.0, 1.0),
            v_l: Vector3::zeros(),
            q: Vector3::new(-1.0, 0.0, 0.0),
            omega: Vector3::zeros(),
            rot: rot_x(30f64.to_radians()),
            big_omega: Vector3::zeros(),
        }
    }

    /// Projects a state that may be far from the manifold (the `project=True` packing):
    /// like [`Self::project`] but with the SVD polar factor, refusing a zero `q` or a
    /// singular `R`.
    pub fn project_far(&self) -> Result<Self> {
        let n = self.q.norm();
        if n.is_nan() || n <= 1e-12 {
            return Err(Error::invalid("q", fmt_vec(self.q.as_slice()), "a nonzero vector (it is normalised)"));
        }
        let rot = nearest_rotation(&self.rot)
            .ok_or_else(|| Error::invalid("R", fmt_vec(self.rot.as_slice()), "a nonsingular 3x3 matrix near SO(3)"))?;
        let (q, omega) = project_sphere(&self.q, &self.omega);
        Ok(TautState { q, omega, rot, ..*self })
    }

    /// Checks that the state is finite and on the manifold to `tol` (see [`MANIFOLD_TOL`]).
    pub fn check_manifold(&self, tol: f64) -> Result<()> {
        if !self.is_finite() {
            check_finite("state", &self.to_array())?;
        }
        let nq = self.q.norm();
        if (nq - 1.0).abs() > tol {
            return Err(Error::invalid(
                "q (state[6:9])",
                format!("{} with norm {nq}", fmt_vec(self.q.as_slice())),
                format!("a unit vector (to {tol:e})"),
            ));
        }
        let dot = self.omega.dot(&self.q);
        if dot.abs() > tol * self.omega.norm().max(1.0) {
            return Err(Error::invalid("omega (state[9:12])", format!("omega.q = {dot}"), format!("perpendicular to q (to {tol:e})")));
        }
        let oe = orthogonality_error(&self.rot);
        let det = self.rot.determinant();
        if oe > tol || det < 0.0 {
            return Err(Error::invalid(
                "R (state[12:21])",
                format!("|R^T R - I| = {oe:e}, det = {det}"),
                format!("a rotation matrix (to {tol:e})"),
            ));
        }
        Ok(())
    }

    /// Quadrotor CoM position `x_Q = x_L − L q − R r` (eq. 1), m, world.
    #[inline]
    pub fn quad_position(&self, p: &Params) -> Vector3<f64> {
        self.x_l - p.cable_length * self.q - self.rot * p.offset
    }

    /// Quadrotor CoM velocity `v_Q = v_L − L q̇ − R hat(Ω) r`, m/s, world.
    #[inline]
    pub fn quad_velocity(&self, p: &Params) -> Vector3<f64> {
        self.v_l - p.cable_length * self.omega.cross(&self.q) - self.rot * self.big_omega.cross(&p.offset)
    }
}

/// Batches of at least this many systems run in parallel ([`Systems::parallel`]).
pub const PARALLEL_MIN: usize = 256;

/// The shape of a state argument of the state functions: `(24,)`, one system, or
/// `(N, 24)`, a batch of `n`; and the shapes of the inputs and outputs that go with it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Systems {
    /// The number of systems (1 for a single state).
    pub n: usize,
    /// Whether the argument is a batch `(N, 24)` (also for N = 1).
    pub batch: bool,
}

impl Systems {
    /// The systems of the state argument `name` of shape `shape`: `(24,)` or `(N, 24)`.
    pub fn of(name: &str, shape: &[usize]) -> std::result::Result<Self, ShapeError> {
        match shape {
            [STATE_DIM] => Ok(Systems { n: 1, batch: false }),
            [n, STATE_DIM] => Ok(Systems { n: *n, batch: true }),
            [0] => Err(ShapeError::new(format!("{name} must have shape (24,) or (N, 24), not an empty list or array"), &[0])),
            s => Err(ShapeError::new(format!("{name} must have shape (24,) or (N, 24)"), s)),
        }
    }

    /// The shape of an output of `width` entries per system: `(width,)` for one system,
    /// `(N,)` for a batch and width 1, else `(N, width)`.
    pub fn output_shape(&self, width: usize) -> Vec<usize> {
        match (self.batch, width) {
            (false, w) => vec![w],
            (true, 1) => vec![self.n],
            (true, w) => vec![self.n, w],
        }
    }

    /// The name of that output for the state argument `name`, for allocation errors.
    pub fn output_name(&self, name: &str, width: usize) -> String {
        format!("the output for {name} of shape {}", crate::error::fmt_shape(&self.output_shape(width)))
    }

    /// Whether these systems run in parallel (and, from Python, interruptibly): a batch of
    /// at least [`PARALLEL_MIN`].
    pub fn parallel(&self) -> bool {
        self.batch && self.n >= PARALLEL_MIN
    }

    /// Runs `f(states, out, parallel, cancel)` into a new `(N, 24)` output (`out_name` names
    /// it in allocation errors) and returns it; in parallel when [`Systems::parallel`], the
    /// first touch of the (big) output then being part of the cancellable work.
    pub fn map_rows<F>(&self, out_name: &str, states: &[f64], cancel: &Cancel, f: F) -> Result<Vec<f64>>
    where
        F: Fn(&[f64], &mut [f64], bool, &Cancel) -> Result<()>,
    {
        let (len, parallel) = (self.n * STATE_DIM, self.parallel());
        let mut out = crate::alloc::try_with_capacity(out_name, len)?;
        match parallel {
            true => crate::alloc::fill_cancellable(&mut out, len, 0.0, cancel)?,
            false => out.resize(len, 0.0),
        }
        f(states, &mut out, parallel, cancel)?;
        Ok(out)
    }

    /// Checks the shape of a thrust array (a number is always accepted): `(N,)` in a batch.
    pub fn check_thrust(&self, shape: &[usize]) -> std::result::Result<(), ShapeError> {
        if self.batch && shape == [self.n] {
            return Ok(());
        }
        let want = if self.batch { format!("a number or shape ({},)", self.n) } else { "a number".to_string() };
        Err(ShapeError::new(format!("thrust must be {want}"), shape))
    }

    /// Checks the shape of a moment array: `(3,)` (shared), or `(N, 3)` in a batch.
    pub fn check_moment(&self, shape: &[usize]) -> std::result::Result<(), ShapeError> {
        if shape == [3] || (self.batch && shape == [self.n, 3]) {
            return Ok(());
        }
        let want = if self.batch { format!("shape (3,) or ({}, 3)", self.n) } else { "shape (3,)".to_string() };
        Err(ShapeError::new(format!("moment must have {want}"), shape))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_whose_rotation_cannot_be_projected_is_refused() {
        // R far from SO(3) (error > 0.1): a nonsingular one goes to its polar factor (a
        // rotation to rounding, det +1); a singular one (rank 2, as RK4 leaves R hat(Ω) for a
        // huge spin) or one with a huge entry has no rotation near it and comes back NaN,
        // never as the matrix it was (which no step's finite check would catch).
        let base = TautState::paper_initial();
        let far = Matrix3::new(2.0, 0.3, 0.0, -0.1, 0.5, 0.2, 0.0, 0.4, 3.0);
        let y = TautState { rot: far, ..base }.project();
        assert!(crate::math::orthogonality_error(&y.rot) <= crate::test_support::rounding_bound(12.0, 1.0, 8.0));
        assert!(y.rot.determinant() > 0.0);
        let omega = Vector3::new(1e4, 1e4, 0.0);
        for bad in
            [crate::math::hat(&omega) * 1e10, Matrix3::from_element(1e17), Matrix3::new(1e300, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)]
        {
            let y = TautState { rot: bad, ..base }.project();
            assert!(y.rot.iter().all(|x| x.is_nan()), "{bad} -> {}", y.rot);
            assert!(!y.is_finite());
            assert_eq!(crate::math::reorthonormalize(&bad).iter().filter(|x| x.is_nan()).count(), 9);
        }
    }

    #[test]
    fn the_flat_layout_round_trips_with_row_major_rotation() {
        let a: Vec<f64> = (0..24).map(|i| i as f64 * 0.5 - 3.0).collect();
        let s = TautState::from_slice(&a).unwrap();
        assert_eq!(s.rot[(0, 1)], a[13]);
        assert_eq!(s.rot[(1, 0)], a[15]);
        assert_eq!(s.to_array().to_vec(), a);
        let x = SlackState::from_array(&a);
        assert_eq!(x.to_array().to_vec(), a);
    }

    #[test]
    fn checks_refuse_off_manifold_states_and_name_the_field() {
        let mut s = TautState::paper_initial();
        assert!(s.check_manifold(1e-12).is_ok());
        s.q *= 1.01;
        let e = s.check_manifold(MANIFOLD_TOL).unwrap_err().to_string();
        assert!(e.starts_with("q (state[6:9])"), "{e}");
        let s2 = s.project_far().unwrap();
        // One SVD projection (nearest_rotation) and one normalisation: projected_tol.
        assert!(s2.check_manifold(crate::test_support::projected_tol()).is_ok());
        assert!(TautState::from_slice(&[0.0; 23]).is_err());
    }

    /// The shapes of the state functions' arguments, and the messages of the wrong ones
    /// (spelled out: the Python layer passes them on unchanged).
    #[test]
    fn systems_read_shapes_and_name_the_wrong_ones() {
        assert_eq!(Systems::of("state", &[24]), Ok(Systems { n: 1, batch: false }));
        assert_eq!(Systems::of("xs", &[1, 24]), Ok(Systems { n: 1, batch: true }));
        let e = Systems::of("xs", &[24, 1]).unwrap_err().to_string();
        assert_eq!(e, "xs must have shape (24,) or (N, 24), got shape (24, 1)");
        let (one, five) = (Systems { n: 1, batch: false }, Systems { n: 5, batch: true });
        assert_eq!((one.output_shape(3), five.output_shape(1), five.output_shape(24)), (vec![3], vec![5], vec![5, 24]));
        assert_eq!(five.output_name("state", 1), "the output for state of shape (5,)");
        assert!(five.check_thrust(&[5]).is_ok() && five.check_moment(&[5, 3]).is_ok() && one.check_moment(&[3]).is_ok());
        assert_eq!(one.check_thrust(&[1]).unwrap_err().to_string(), "thrust must be a number, got shape (1,)");
        assert_eq!(five.check_thrust(&[4]).unwrap_err().to_string(), "thrust must be a number or shape (5,), got shape (4,)");
        assert_eq!(one.check_moment(&[1, 3]).unwrap_err().to_string(), "moment must have shape (3,), got shape (1, 3)");
        assert_eq!(five.check_moment(&[4, 3]).unwrap_err().to_string(), "moment must have shape (3,) or (5, 3), got shape (4, 3)");
    }

    /// `map_rows` hands `f` the states and a zeroed `(N, 24)` output, in parallel from
    /// [`PARALLEL_MIN`] systems on; a raised flag stops a parallel run before `f`.
    #[test]
    fn map_rows_runs_serially_below_the_parallel_size() {
        let copy = |x: &[f64], out: &mut [f64], par: bool, _: &Cancel| {
            assert!(out.iter().all(|&v| v == 0.0));
            out.iter_mut().zip(x).for_each(|(o, &v)| *o = if par { -v } else { v });
            Ok(())
        };
        let x: Vec<f64> = (0..PARALLEL_MIN * STATE_DIM).map(|i| i as f64).collect();
        let few = Systems { n: 2, batch: true };
        assert_eq!(few.map_rows("out", &x[..48], &crate::cancel::NEVER, copy).unwrap(), x[..48]);
        let many = Systems { n: PARALLEL_MIN, batch: true };
        assert!(!few.parallel() && many.parallel() && !Systems { n: PARALLEL_MIN, batch: false }.parallel());
        assert_eq!(many.map_rows("out", &x, &crate::cancel::NEVER, copy).unwrap()[5], -5.0);
        let stop = Cancel::new();
        stop.cancel();
        assert!(matches!(many.map_rows("out", &x, &stop, copy), Err(Error::Interrupted { .. })));
    }
}

//! Trajectories as callers outside Rust use them: evaluated with their times and values
//! checked (an error naming `t`, never a NaN), and [`Callback`], the adapter of a trajectory
//! defined by a fallible function (a Python object), which keeps the function's first error
//! for the caller to raise once the core returns, and [`FnReference`], the same for the
//! reference of an attitude-only controller. Controllers and disturbances given as such
//! functions are in [`functions`] (re-exported here).

use crate::control::{AttitudeReference, LoadAttitudeReference};
use crate::error::{check_finite, Error, Result, ShapeError};
use crate::trajectory::Trajectory;
use nalgebra::{Matrix3, Vector3};
use std::sync::{Arc, Mutex};

pub mod functions;
pub use functions::{DisturbanceFnBox, FirstError, FnController, FnDisturbance, ObjectCall, Returned};

/// `t` (s) if it is finite.
pub fn check_time(t: f64) -> Result<f64> {
    match t.is_finite() {
        true => Ok(t),
        false => Err(Error::invalid("t", t, "finite (s)")),
    }
}

/// Refuses a trajectory value that is not finite (a time so large that `ω t` overflows).
fn check_values(t: f64, d: &[Vector3<f64>]) -> Result<()> {
    match d.iter().all(|v| v.iter().all(|x| x.is_finite())) {
        true => Ok(()),
        false => Err(Error::invalid("t", t, "a time at which the trajectory is finite (|t| too large?)")),
    }
}

/// The derivatives of `traj` at `t` (s, finite), each finite.
pub fn derivatives(traj: &dyn Trajectory, t: f64) -> Result<[Vector3<f64>; 7]> {
    let d = traj.derivatives(check_time(t)?);
    check_values(t, &d)?;
    Ok(d)
}

/// The position of `traj` at `t` (s, finite), finite.
pub fn position(traj: &dyn Trajectory, t: f64) -> Result<Vector3<f64>> {
    let d = traj.derivatives(check_time(t)?);
    check_values(t, &d[..1])?;
    Ok(d[0])
}

/// The positions of `traj` at the times `ts` (s, each finite), row-major `(len, 3)`.
pub fn positions(traj: &dyn Trajectory, ts: &[f64]) -> Result<Vec<f64>> {
    check_finite("t", ts)?;
    let mut out = crate::alloc::try_with_capacity(&format!("the output for t of shape ({}, 3)", ts.len()), 3 * ts.len())?;
    for &t in ts {
        out.extend_from_slice(position(traj, t)?.as_slice());
    }
    Ok(out)
}

/// The derivatives `[x, x', ..., x^(6)]` of a callback's result `data` of shape `shape`,
/// which must be `(7, 3)`.
pub fn derivative_rows(shape: &[usize], data: &[f64]) -> std::result::Result<[Vector3<f64>; 7], ShapeError> {
    if shape != [7, 3] || data.len() != 21 {
        let what = "trajectory.derivatives(t) must return shape (7, 3) (x_L^d and its derivatives to order 6)";
        return Err(ShapeError::new(what, shape));
    }
    Ok(core::array::from_fn(|k| Vector3::from_row_slice(&data[3 * k..3 * k + 3])))
}

/// Where a callback leaves its error: the first one of the lowest batch row ([`with_row`])
/// that failed, with that row (`usize::MAX` outside a batch).
pub type ErrorSlot<E> = Arc<Mutex<Option<(usize, E)>>>;

thread_local! {
    /// The batch row whose computation runs on this thread (`usize::MAX`: none).
    static ROW: std::cell::Cell<usize> = const { std::cell::Cell::new(usize::MAX) };
}

/// Runs `f` as the computation of batch row `row`: a callback that fails inside it keeps its
/// error with that row, so that of the errors of many rows (on any threads, in any order) the
/// slot ends with the lowest row's, the one a batch reports (restored after, also on a panic).
pub fn with_row<R>(row: usize, f: impl FnOnce() -> R) -> R {
    crate::parallel::with_local(&ROW, row, f)
}

/// Keeps `e` in `slot`, with the current [`with_row`] row, unless the slot already holds an
/// error of that row or a lower one (so the first error of the lowest row is kept).
pub fn keep_first<E>(slot: &ErrorSlot<E>, e: E) {
    let row = ROW.with(std::cell::Cell::get);
    let mut kept = slot.lock().unwrap_or_else(|p| p.into_inner());
    if kept.as_ref().is_none_or(|(r, _)| row < *r) {
        *kept = Some((row, e));
    }
}

/// The function of a [`Callback`]: the derivatives at `t`, or its error.
pub type Eval<E> = Box<dyn Fn(f64) -> std::result::Result<[Vector3<f64>; 7], E> + Send + Sync>;

/// A trajectory defined by a fallible function: its `period` and rest interval as the
/// caller read them once. A failing call returns NaN derivatives (which the core refuses
/// as a divergence or an invalid reference) and leaves its error in the slot, the first
/// one kept, for the caller to raise instead. Evaluated on the caller's thread only.
pub struct Callback<E> {
    eval: Eval<E>,
    error: ErrorSlot<E>,
    period: Option<f64>,
    rest: Option<(f64, f64)>,
}

impl<E: Send> Callback<E> {
    /// The trajectory of `eval`, and the slot of its first error.
    pub fn new(eval: Eval<E>, period: Option<f64>, rest: Option<(f64, f64)>) -> (Self, ErrorSlot<E>) {
        let error = ErrorSlot::default();
        (Callback { eval, error: error.clone(), period, rest }, error)
    }
}

impl<E: Send> Trajectory for Callback<E> {
    /// A callback is evaluated on the caller's thread only (never tabulated on worker
    /// threads while the caller may hold an interpreter lock).
    fn parallel_safe(&self) -> bool {
        false
    }

    /// The period (s) given by the caller, if any: needed by the exact variant, which
    /// checks it against the derivatives.
    fn period(&self) -> Option<f64> {
        self.period
    }

    /// The rest interval `(t0, t1)` (s) given by the caller, if any.
    fn rest_interval(&self) -> Option<(f64, f64)> {
        self.rest
    }

    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        (self.eval)(t).unwrap_or_else(|e| {
            keep_first(&self.error, e);
            [Vector3::repeat(f64::NAN); 7]
        })
    }
}

/// The reference of an attitude-only controller given by a fallible function `f(t)`:
/// [`LoadAttitudeReference`] for `f` returning `[q_d, q̇_d, q̈_d]`, [`AttitudeReference`] for
/// `(R_d, Ω_d, Ω̇_d, f_d)`. A failing call returns NaN (which the controller refuses) and
/// leaves its error in the slot, the first one kept, as [`Callback`] does.
pub struct FnReference<F, E> {
    f: F,
    error: ErrorSlot<E>,
}

impl<F, E> FnReference<F, E> {
    /// The reference of `f`, and the slot of its first error.
    pub fn new(f: F) -> (Self, ErrorSlot<E>) {
        let error = ErrorSlot::default();
        (FnReference { f, error: error.clone() }, error)
    }

    /// `f(t)`, or `fail` with the error kept.
    fn value<T>(&self, t: f64, fail: T) -> T
    where
        F: Fn(f64) -> std::result::Result<T, E>,
    {
        (self.f)(t).unwrap_or_else(|e| {
            keep_first(&self.error, e);
            fail
        })
    }
}

impl<F, E: Send> LoadAttitudeReference for FnReference<F, E>
where
    F: Fn(f64) -> std::result::Result<[Vector3<f64>; 3], E> + Send + Sync,
{
    fn at(&self, t: f64) -> [Vector3<f64>; 3] {
        self.value(t, [Vector3::repeat(f64::NAN); 3])
    }
}

impl<F, E: Send> AttitudeReference for FnReference<F, E>
where
    F: Fn(f64) -> std::result::Result<(Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64), E> + Send + Sync,
{
    fn at(&self, t: f64) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64) {
        let nan = Vector3::repeat(f64::NAN);
        self.value(t, (Matrix3::repeat(f64::NAN), nan, nan, f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::{Circle, Hover};

    /// Checked evaluation: non-finite times and values are errors naming `t`; finite ones
    /// give exactly what the trajectory gives.
    #[test]
    fn checked_evaluation_refuses_non_finite_times_and_values() {
        let c = Circle::new(2.0, 0.5);
        assert_eq!(derivatives(&c, 0.3).unwrap(), c.derivatives(0.3));
        assert_eq!(position(&c, 0.3).unwrap(), c.derivatives(0.3)[0]);
        assert_eq!(check_time(f64::NAN).unwrap_err().to_string(), "t must be finite (s), got NaN");
        // sin(ω t) of a huge t is still finite, but a non-finite point is not.
        let far = Hover { point: Vector3::new(f64::INFINITY, 0.0, 0.0) };
        assert!(derivatives(&far, 1.0).unwrap_err().to_string().contains("|t| too large?"));
        let ps = positions(&c, &[0.0, 1.0]).unwrap();
        assert_eq!(ps[3..], *c.derivatives(1.0)[0].as_slice());
        assert_eq!(positions(&c, &[0.0, f64::INFINITY]).unwrap_err().to_string(), "t[1] must be finite, got inf");
        let e = derivative_rows(&[3, 7], &[0.0; 21]).unwrap_err().to_string();
        assert!(e.ends_with("order 6), got shape (3, 7)"), "{e}");
        let rows: Vec<f64> = (0..21).map(f64::from).collect();
        assert_eq!(derivative_rows(&[7, 3], &rows).unwrap()[6], Vector3::new(18.0, 19.0, 20.0));
    }

    /// A failing callback gives NaN and keeps its first error; it is serial and reports the
    /// period and rest interval it was given.
    #[test]
    fn callbacks_keep_their_first_error() {
        let eval: Eval<String> = Box::new(|t| if t < 1.0 { Ok([Vector3::repeat(t); 7]) } else { Err(format!("failed at {t}")) });
        let (cb, slot) = Callback::new(eval, Some(2.0), None);
        assert_eq!(cb.derivatives(0.5)[3], Vector3::repeat(0.5));
        assert!(slot.lock().unwrap().is_none());
        assert!(cb.derivatives(1.5)[0].x.is_nan() && cb.derivatives(2.5)[6].z.is_nan());
        assert_eq!(kept(&slot), Some((usize::MAX, "failed at 1.5".to_string())));
        assert!(!cb.parallel_safe() && cb.period() == Some(2.0) && cb.rest_interval().is_none());
    }

    fn kept<E: Clone>(slot: &ErrorSlot<E>) -> Option<(usize, E)> {
        slot.lock().unwrap().clone()
    }

    /// In a batch the slot ends with the first error of the lowest failing row, whatever the
    /// order the rows failed in; an error outside any row does not replace a row's.
    #[test]
    fn a_batch_keeps_the_lowest_rows_error() {
        let eval: Eval<String> = Box::new(|t| if t < 1.0 { Ok([Vector3::repeat(t); 7]) } else { Err(format!("failed at {t}")) });
        let (cb, slot) = Callback::new(eval, None, None);
        with_row(7, || cb.derivatives(1.7));
        assert_eq!(kept(&slot), Some((7, "failed at 1.7".to_string())));
        with_row(3, || cb.derivatives(1.3));
        with_row(5, || cb.derivatives(1.5));
        with_row(3, || cb.derivatives(3.3)); // the same row again: its first error stays
        cb.derivatives(9.0);
        assert_eq!(kept(&slot), Some((3, "failed at 1.3".to_string())));
        // The row is restored after the call (also nested).
        with_row(1, || with_row(2, || ()));
        cb.derivatives(9.5);
        assert_eq!(kept(&slot).unwrap().0, 3);
    }

    /// A failing reference gives NaN and keeps its first error; a working one its values.
    #[test]
    fn references_keep_their_first_error() {
        let load = |t: f64| if t < 1.0 { Ok([Vector3::repeat(t); 3]) } else { Err(format!("load at {t}")) };
        let (r, slot) = FnReference::new(load);
        assert_eq!(LoadAttitudeReference::at(&r, 0.5)[2], Vector3::repeat(0.5));
        assert!(LoadAttitudeReference::at(&r, 1.5)[0].x.is_nan() && LoadAttitudeReference::at(&r, 2.5)[1].y.is_nan());
        assert_eq!(kept(&slot), Some((usize::MAX, "load at 1.5".to_string())));
        let quad = |t: f64| if t < 1.0 { Ok((Matrix3::identity(), Vector3::zeros(), Vector3::zeros(), t)) } else { Err(t) };
        let (q, slot) = FnReference::new(quad);
        assert_eq!(AttitudeReference::at(&q, 0.25).3, 0.25);
        let (rot, _, _, f) = AttitudeReference::at(&q, 3.0);
        assert!(rot[(0, 0)].is_nan() && f.is_nan() && kept(&slot) == Some((usize::MAX, 3.0)));
    }
}

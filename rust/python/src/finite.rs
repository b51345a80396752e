//! Issue 17 item 3: how a Python trajectory says that it is at rest outside a finite interval
//! (for `variant="exact"`, which then solves the finite-horizon exact flat map).
use crate::convert::float;
use pyo3::prelude::*;

/// The `rest_interval` attribute `(t0, t1)` (s) of a Python trajectory object (or a method
/// returning it), else its `duration` attribute `T` (s) read as `(0, T)`; `None` if it has
/// neither, or if the value is not a pair of finite reals with `t0 <= t1` (the core then
/// says that the reference is neither periodic nor at rest outside an interval).
pub fn rest_interval_attr(obj: &Bound<'_, PyAny>) -> Option<(f64, f64)> {
    let value = |name: &str| -> Option<Bound<'_, PyAny>> {
        let v = obj.getattr(name).ok().filter(|v| !v.is_none())?;
        if v.is_callable() {
            v.call0().ok()
        } else {
            Some(v)
        }
    };
    let pair = if let Some(v) = value("rest_interval") {
        let (a, b): (Bound<'_, PyAny>, Bound<'_, PyAny>) = v.extract().ok()?;
        (float(&a, "trajectory.rest_interval[0]").ok()?, float(&b, "trajectory.rest_interval[1]").ok()?)
    } else {
        (0.0, float(&value("duration")?, "trajectory.duration").ok()?)
    };
    (pair.0.is_finite() && pair.1.is_finite() && pair.0 <= pair.1).then_some(pair)
}

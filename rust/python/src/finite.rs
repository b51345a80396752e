//! How a Python trajectory says that it is periodic (`period`) or at rest outside a finite
//! interval (`rest_interval`, `duration`), for `variant="exact"` and `floquet`. Read once,
//! when the trajectory is taken; a malformed value is refused (the core checks the period
//! against the trajectory itself: `offsetquad::trajectory::check_period`).
use crate::convert::{float, type_name, Any};
use crate::errors::{type_error, PyResult};
use offsetquad::trajectory::check_rest_interval;
use pyo3::exceptions::PyAttributeError;
use pyo3::prelude::*;

/// The attribute `name` of `obj` (its value, if it is a method), None if absent or None.
fn attr<'py>(obj: &Any<'py>, name: &str) -> PyResult<Option<Any<'py>>> {
    let v = match obj.getattr(name) {
        Ok(v) if v.is_none() => return Ok(None),
        Ok(v) => v,
        Err(e) if e.is_instance_of::<PyAttributeError>(obj.py()) => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    Ok(Some(if v.is_callable() { v.call0()? } else { v }).filter(|v| !v.is_none()))
}

/// The `period` attribute (s) of a Python trajectory, if it has one: finite and > 0.
pub fn period_attr(obj: &Any<'_>) -> PyResult<Option<f64>> {
    let Some(v) = attr(obj, "period")? else { return Ok(None) };
    Ok(Some(offsetquad::error::check_positive("trajectory.period", float(&v, "trajectory.period")?)?))
}

/// The `rest_interval` attribute `(t0, t1)` (s) of a Python trajectory, else its
/// `duration` `T` (s) read as `(0, T)`; None if it has neither. Finite, `t0 <= t1`.
pub fn rest_interval_attr(obj: &Any<'_>) -> PyResult<Option<(f64, f64)>> {
    if let Some(v) = attr(obj, "rest_interval")? {
        let (a, b): (Any<'_>, Any<'_>) = v.extract().map_err(|_| {
            type_error(format!("trajectory.rest_interval must be a pair (t0, t1) of real numbers (s), got {}", type_name(&v)))
        })?;
        let (t0, t1) = (float(&a, "trajectory.rest_interval[0]")?, float(&b, "trajectory.rest_interval[1]")?);
        return Ok(Some(check_rest_interval("trajectory.rest_interval", t0, t1)?));
    }
    match attr(obj, "duration")? {
        Some(v) => Ok(Some(check_rest_interval("trajectory.duration", 0.0, float(&v, "trajectory.duration")?)?)),
        None => Ok(None),
    }
}

/// What a Python trajectory says about itself, read once: `(period, rest_interval)`.
pub fn claims(obj: &Any<'_>) -> PyResult<(Option<f64>, Option<(f64, f64)>)> {
    Ok((period_attr(obj)?, rest_interval_attr(obj)?))
}

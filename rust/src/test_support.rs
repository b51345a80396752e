//! Rounding bounds for the unit tests (issue 12): a tolerance near machine precision is
//! `factor * n_ops * EPSILON * magnitude`, derived from the operation count and the size of the
//! numbers involved, never from what passed on one machine (libm's sin/cos/atan2/powf differ
//! in the last bits between platforms). The audit that found the tight tolerances:
//!   grep -rnE '1e-1[3-9]|e-1[3-9]\b|EPSILON|ulp' tests/ rust/src examples --include='*.rs'
//! (the Python side, tests/conftest.py, has the same helper and the same grep).

/// `factor * n_ops * f64::EPSILON * magnitude`: `n_ops` chained operations on numbers of size
/// `magnitude`, each rounding by ≤ eps/2 (a k-term dot product counts k, a norm k + 1);
/// `factor` covers other summation orders, FMA and the two sides of a comparison.
pub(crate) fn rounding_bound(n_ops: f64, magnitude: f64, factor: f64) -> f64 {
    factor * n_ops * f64::EPSILON * magnitude
}

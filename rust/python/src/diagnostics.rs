//! The controller diagnostics of `simulate(..., diagnostics=True)` as NumPy arrays (the
//! core records them: `offsetquad::diagnostics`).

use crate::errors::PyResult;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::diagnostics::{Diagnostics, DIAGNOSTIC_FIELDS};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// `None`, or a dict of `(n, 3)` arrays (`R_c`: `(n, 3, 3)`) keyed by the field names.
pub(crate) fn dict<'py>(py: Python<'py>, diag: Option<Diagnostics>) -> PyResult<Option<Bound<'py, PyDict>>> {
    let Some(diag) = diag else { return Ok(None) };
    let n = diag.len();
    let cols = DIAGNOSTIC_FIELDS.into_iter().zip(diag.columns).map(|((name, w), col)| (name, w, col));
    columns(py, cols, &[n]).map(Some)
}

/// A dict of `(*lead, 3)` arrays (`R_c`: `(*lead, 3, 3)`) from `(name, width, values)`.
pub(crate) fn columns<'py>(
    py: Python<'py>,
    cols: impl IntoIterator<Item = (&'static str, usize, Vec<f64>)>,
    lead: &[usize],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, width, col) in cols {
        let tail: &[usize] = if width == 9 { &[3, 3] } else { &[width] };
        d.set_item(name, PyArray1::from_vec(py, col).reshape([lead, tail].concat())?)?;
    }
    Ok(d)
}

/// The field names, in order (`_core.DIAGNOSTIC_FIELDS`).
pub(crate) fn register(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    m.add("DIAGNOSTIC_FIELDS", pyo3::types::PyTuple::new(m.py(), DIAGNOSTIC_FIELDS.map(|(name, _)| name))?)
}

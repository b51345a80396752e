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
    let d = PyDict::new(py);
    for ((name, width), col) in DIAGNOSTIC_FIELDS.into_iter().zip(diag.columns) {
        let shape = if width == 9 { vec![n, 3, 3] } else { vec![n, width] };
        d.set_item(name, PyArray1::from_vec(py, col).reshape(shape)?)?;
    }
    Ok(Some(d))
}

/// The field names, in order (`_core.DIAGNOSTIC_FIELDS`).
pub(crate) fn register(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    m.add("DIAGNOSTIC_FIELDS", pyo3::types::PyTuple::new(m.py(), DIAGNOSTIC_FIELDS.map(|(name, _)| name))?)
}

//! The names of the controller diagnostics of `simulate(..., diagnostics=True)` (the core
//! records them, `offsetquad::diagnostics`, and builds their arrays, `offsetquad::fields`).

use offsetquad::diagnostics::DIAGNOSTIC_FIELDS;
use pyo3::prelude::*;

/// The field names, in order (`_core.DIAGNOSTIC_FIELDS`).
pub(crate) fn register(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    m.add("DIAGNOSTIC_FIELDS", pyo3::types::PyTuple::new(m.py(), DIAGNOSTIC_FIELDS.map(|(name, _)| name))?)
}

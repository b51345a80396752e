//! The one mapping from [`offsetquad::Error`] to Python exceptions.
//!
//! `Error::Invalid` and `ShapeError` become `ValueError` (the message names the field, the
//! value and the expectation); `Error::TooBig` becomes `MemoryError` (the argument and the size);
//! `Error::Diverged` becomes `offsetquad.DivergenceError` (defined in Python, so that it can
//! carry the partial result); `Error::Interrupted` (Ctrl-C) becomes `KeyboardInterrupt`.

use offsetquad::error::{Error, ShapeError};
use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;

/// A Python exception on its way out of a binding function.
pub struct Fail(pub PyErr);

/// The result of every binding function (shadows pyo3's `PyResult`).
pub type PyResult<T> = Result<T, Fail>;

impl From<PyErr> for Fail {
    fn from(e: PyErr) -> Self {
        Fail(e)
    }
}

impl From<Fail> for PyErr {
    fn from(e: Fail) -> Self {
        e.0
    }
}

/// `From<E> for Fail` for pyo3 error types that convert to a `PyErr`.
macro_rules! via_pyerr {
    ($($t:ty),*) => {$(
        impl From<$t> for Fail {
            fn from(e: $t) -> Self {
                Fail(e.into())
            }
        }
    )*};
}
via_pyerr!(
    pyo3::CastError<'_, '_>,
    pyo3::pycell::PyBorrowError,
    pyo3::pycell::PyBorrowMutError,
    std::convert::Infallible,
    numpy::FromVecError
);

/// A `ValueError` with `msg` (which names the argument).
pub fn value_error(msg: impl Into<String>) -> Fail {
    Fail(PyValueError::new_err(msg.into()))
}

/// A `TypeError` with `msg` (which names the argument).
pub fn type_error(msg: impl Into<String>) -> Fail {
    Fail(PyTypeError::new_err(msg.into()))
}

impl From<ShapeError> for Fail {
    fn from(e: ShapeError) -> Self {
        value_error(e.to_string())
    }
}

impl From<Error> for Fail {
    fn from(e: Error) -> Self {
        Fail(py_err(e))
    }
}

/// The Python exception of a core error.
pub fn py_err(e: Error) -> PyErr {
    match e {
        Error::Invalid { .. } => PyValueError::new_err(e.to_string()),
        Error::Interrupted { .. } => PyKeyboardInterrupt::new_err(e.to_string()),
        Error::TooBig { .. } => PyMemoryError::new_err(e.to_string()),
        Error::Diverged { time, step, .. } => {
            Python::attach(|py| match py.import("offsetquad.errors").and_then(|m| m.getattr("DivergenceError")) {
                Ok(cls) => match cls.call1((e.to_string(), time, step)) {
                    Ok(obj) => PyErr::from_value(obj),
                    Err(err) => err,
                },
                Err(_) => PyRuntimeError::new_err(e.to_string()),
            })
        }
    }
}

//! The one mapping from [`crate::Error`] to Python exceptions.
//!
//! `Error::Invalid` becomes `ValueError` (the message names the field, the value and the
//! expectation); `Error::TooBig` becomes `MemoryError` (the argument and the size);
//! `Error::Diverged` becomes `offsetquad.DivergenceError` (defined in Python, so that it can
//! carry the partial result); `Error::Interrupted` (Ctrl-C) becomes `KeyboardInterrupt`.

use crate::error::Error;
use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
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
}

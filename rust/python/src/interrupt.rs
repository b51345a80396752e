//! Long native work that Ctrl-C can stop: the work runs without the GIL on a scoped
//! thread while the calling thread polls Python's signal handlers (the core's
//! [`offsetquad::cancel::watched`]).

use offsetquad::cancel::{watched, Cancel};
use pyo3::prelude::*;

/// Work estimated below this many elementary steps (about 10 ms) runs directly, without
/// the extra thread (it ends well within the promised ~0.1 s anyway).
pub const DIRECT_BELOW: f64 = 2e4;

/// Runs `work` with the GIL released and returns its result, with the exception a signal
/// handler raised meanwhile (KeyboardInterrupt for Ctrl-C), if any. On such an exception
/// the [`Cancel`] flag handed to `work` is raised, and `work` is expected to stop within
/// a few milliseconds (it is waited for, so nothing runs on after the return). `size` is
/// the work's size in elementary steps: small work runs directly, uninterruptible.
pub fn detach_interruptible<R: Send>(py: Python<'_>, size: f64, work: impl FnOnce(&Cancel) -> R + Send) -> (R, Option<PyErr>) {
    if size < DIRECT_BELOW {
        let cancel = Cancel::new();
        return (py.detach(|| work(&cancel)), None);
    }
    watched(work, |f| py.detach(f), || py.check_signals().err())
}

/// [`detach_interruptible`] of fallible core work: the exception a signal handler raised
/// meanwhile first (Ctrl-C), else the work's result.
pub fn run<R: Send>(py: Python<'_>, size: f64, work: impl FnOnce(&Cancel) -> offsetquad::Result<R> + Send) -> crate::errors::PyResult<R> {
    match detach_interruptible(py, size, work) {
        (_, Some(e)) => Err(e.into()),
        (res, None) => Ok(res?),
    }
}

//! Long native work that Ctrl-C can stop: the work runs without the GIL on a scoped
//! thread while the calling thread polls Python's signal handlers.

use offsetquad::cancel::Cancel;
use pyo3::prelude::*;
use std::sync::mpsc::{channel, RecvTimeoutError};
use std::time::Duration;

/// How often the calling thread runs the signal handlers while native work runs.
const POLL: Duration = Duration::from_millis(20);

/// Work estimated below this many elementary steps (about 10 ms) runs directly, without
/// the extra thread (it ends well within the promised ~0.1 s anyway).
pub const DIRECT_BELOW: f64 = 2e4;

/// Runs `work` with the GIL released and returns its result, with the exception a signal
/// handler raised meanwhile (KeyboardInterrupt for Ctrl-C), if any. On such an exception
/// the [`Cancel`] flag handed to `work` is raised, and `work` is expected to stop within
/// a few milliseconds (it is waited for, so nothing runs on after the return). `size` is
/// the work's size in elementary steps: small work runs directly, uninterruptible.
pub fn detach_interruptible<R: Send>(py: Python<'_>, size: f64, work: impl FnOnce(&Cancel) -> R + Send) -> (R, Option<PyErr>) {
    let cancel = Cancel::new();
    if size < DIRECT_BELOW {
        return (py.detach(|| work(&cancel)), None);
    }
    let (done_tx, done_rx) = channel::<()>();
    let done_rx = std::sync::Mutex::new(done_rx);
    std::thread::scope(|scope| {
        let cancel = &cancel;
        let handle = scope.spawn(move || {
            let out = work(cancel);
            drop(done_tx);
            out
        });
        let mut raised = None;
        // Until the work ends (`Ok`, or `Disconnected` once it dropped its sender).
        while let Err(RecvTimeoutError::Timeout) = py.detach(|| done_rx.lock().unwrap_or_else(|p| p.into_inner()).recv_timeout(POLL)) {
            if raised.is_none() {
                if let Err(e) = py.check_signals() {
                    cancel.cancel();
                    raised = Some(e);
                }
            }
        }
        let out = py.detach(|| handle.join()).unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (out, raised)
    })
}

/// The exception a signal handler raised during [`detach_interruptible`], if any, as an error.
pub fn raised(signal: Option<PyErr>) -> crate::errors::PyResult<()> {
    match signal {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}

//! Cooperative cancellation of long computations.
//!
//! Long loops (closed-loop runs, batches, feed-forward tables) poll a [`Cancel`] flag
//! every few thousand steps and stop with [`Error::Interrupted`] once it is raised. The
//! Python layer raises it when Ctrl-C arrives while the loop runs without the GIL; Rust
//! users can raise it from another thread (a watchdog, a UI).

use crate::error::{Error, Result};
use std::sync::atomic::{AtomicBool, Ordering};

/// How many steps (or systems) a loop may run between two polls of its [`Cancel`] flag.
/// A poll is one relaxed atomic load; at ~1 µs per step this answers within ~5 ms.
pub const POLL_EVERY: usize = 4096;

/// A flag that another thread raises to stop a computation early.
#[derive(Debug, Default)]
pub struct Cancel(AtomicBool);

impl Cancel {
    /// A flag that is not raised.
    pub const fn new() -> Self {
        Cancel(AtomicBool::new(false))
    }

    /// Raises the flag: computations polling it stop at their next poll.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether the flag is raised.
    #[inline]
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// `Err(Error::Interrupted)` at simulated time `time` (s) and step `step` once raised.
    #[inline]
    pub fn check(&self, time: f64, step: usize) -> Result<()> {
        if self.is_cancelled() {
            Err(Error::Interrupted { time, step })
        } else {
            Ok(())
        }
    }
}

/// A flag that nobody raises, for callers that never cancel.
pub static NEVER: Cancel = Cancel::new();

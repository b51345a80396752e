//! Cooperative cancellation of long computations.
//!
//! Long loops (closed-loop runs, batches, feed-forward tables) poll a [`Cancel`] flag
//! every few thousand steps and stop with [`Error::Interrupted`] once it is raised. The
//! Python layer raises it when Ctrl-C arrives while the loop runs without the GIL; Rust
//! users can raise it from another thread (a watchdog, a UI).

use crate::error::{Error, Result};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, RecvTimeoutError};
use std::sync::Mutex;
use std::time::Duration;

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

/// How often [`watched`] runs its check while the work runs.
pub const WATCH_POLL: Duration = Duration::from_millis(20);

/// Runs `work` on a scoped thread while the calling thread watches it: it waits for the work
/// in slices of [`WATCH_POLL`], each wait run through `unlocked` (which may release a lock the
/// work needs, Python's GIL), and runs `check` between slices until `check` returns an
/// error. That error raises the [`Cancel`] flag handed to `work`, which is expected to stop
/// within a few milliseconds; it is waited for (nothing runs on after the return). Returns
/// the work's result and the error of `check`, if any. A panic of the work is resumed here.
pub fn watched<R: Send, E>(
    work: impl FnOnce(&Cancel) -> R + Send,
    unlocked: impl Fn(&mut (dyn FnMut() + Send)),
    mut check: impl FnMut() -> Option<E>,
) -> (R, Option<E>) {
    let cancel = Cancel::new();
    let (done_tx, done_rx) = channel::<()>();
    let done_rx = Mutex::new(done_rx);
    std::thread::scope(|scope| {
        let cancel = &cancel;
        let mut handle = Some(scope.spawn(move || {
            let out = work(cancel);
            drop(done_tx);
            out
        }));
        let (mut raised, mut running) = (None, true);
        // Until the work ends (`Ok`, or `Disconnected` once it dropped its sender).
        while running {
            unlocked(&mut || {
                let rx = done_rx.lock().unwrap_or_else(|p| p.into_inner());
                running = matches!(rx.recv_timeout(WATCH_POLL), Err(RecvTimeoutError::Timeout));
            });
            if running && raised.is_none() {
                raised = check();
                if raised.is_some() {
                    cancel.cancel();
                }
            }
        }
        let mut out = None;
        unlocked(&mut || out = handle.take().map(|h| h.join()));
        let out = out.expect("the work was joined").unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (out, raised)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The work runs to its end unless `check` fails; a failing `check` raises the flag, the
    /// work sees it and stops, and its result comes back with `check`'s error. Every wait
    /// went through `unlocked`.
    #[test]
    fn watched_work_stops_when_the_check_fails() {
        let waits = std::cell::Cell::new(0);
        let unlocked = |f: &mut (dyn FnMut() + Send)| {
            waits.set(waits.get() + 1);
            f()
        };
        let (out, err) = watched(|_| 7, unlocked, || None::<&str>);
        assert_eq!((out, err), (7, None));
        let mut checks = 0;
        let spin = |c: &Cancel| {
            while !c.is_cancelled() {
                std::thread::sleep(Duration::from_millis(1));
            }
            "stopped"
        };
        let (out, err) = watched(spin, unlocked, || {
            checks += 1;
            (checks == 2).then_some("Ctrl-C")
        });
        assert_eq!((out, err, checks), ("stopped", Some("Ctrl-C"), 2));
        assert!(waits.get() >= 2 + 3, "every wait and join is unlocked: {}", waits.get());
    }
}

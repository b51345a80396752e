//! A team that the caller joins: a few persistent helper threads, parked between calls,
//! that run one shared closure next to the calling thread (issue 15, goals 1 and 6).
//!
//! A rayon pool called from outside costs a hand-off per call (the caller queues the job,
//! wakes a worker, sleeps, and is woken at the end: 8-17 µs here, ~10 % of N = 1000 lanes),
//! and the caller does none of the work. Here a call ([`run`]) publishes the closure, bumps
//! an epoch, unparks the helpers it wants (an atomic swap, no system call, when a helper is
//! still spinning after the previous call) and runs the closure itself; a helper that wakes
//! in time runs it too. The closure claims its own work (the runs of chunks of
//! [`super::for_chunks2`]), so whoever is there does it: a late helper finds nothing left.
//!
//! The gate. The closure lives on the caller's stack, so no helper may call it after the
//! call returns. `GATE` holds an open bit and the number of helpers inside the current
//! call. A helper enters only while the gate is open (one compare-exchange that adds itself)
//! and reads the closure only once inside; the caller, when its own run of the closure has
//! returned (all work is then claimed), closes the gate and waits until nobody is inside.
//! So a helper that never wakes, or wakes late, never delays the call and never touches a
//! dead closure, and one dead helper (say, after `fork`) cannot hang later calls.
//!
//! One call owns the team at a time (`TEAM.try_lock`): a concurrent call (another Python
//! thread), a nested one (a row's work that starts a batch, on the caller or on a helper:
//! `IN_TEAM`) finds it taken and [`run`] returns false, and the caller uses the rayon pool
//! as before. Nothing ever waits for the team, so there is no deadlock.
//!
//! A panic in the closure is caught (on a helper and on the caller), the remaining work is
//! still done by the others, and the first payload is re-raised on the caller once the gate
//! is closed and empty: a helper survives it and later calls use it as before.
//!
//! Helpers are detached threads that never hold anything: at process exit they are simply
//! stopped with the process (they never block the interpreter's shutdown).
//!
//! Steady state allocates nothing: the helpers' handles are kept, `thread::current` is a
//! reference count, the locks are futex words.
#![allow(unsafe_code)] // the lifetime of the shared closure, see `CLOSURE` and `call`

use std::any::Any;
use std::cell::Cell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError, TryLockError};
use std::thread::Thread;
use std::time::{Duration, Instant};

/// The closure a call shares; its argument says who runs it: 0 the caller, `i + 1` helper `i`
/// (so that the work can give each thread its own part first, see [`super::for_chunks2`]).
pub type Work<'a> = &'a (dyn Fn(usize) + Sync);

/// How long a helper spins for the next call before it parks (a loop of batch steps from
/// Python calls again within a few microseconds, and then finds the helper awake).
const SPIN: Duration = Duration::from_micros(50);

/// `GATE`'s open bit; the count of helpers inside is `GATE / INSIDE`.
const OPEN: usize = 1;
const INSIDE: usize = 2;

/// What a call publishes and its helpers read, in one cache line: on a VM whose two vCPUs
/// sit on different L3s of the host, each line that the caller writes and a helper then reads
/// costs hundreds of nanoseconds, one after the other (a helper's entry reads them in turn).
#[repr(align(64))]
struct Shared {
    /// Bumped once per call (helpers wait for it to change).
    epoch: AtomicU64,
    /// The open bit and the count of helpers inside (`GATE`).
    gate: AtomicUsize,
    /// A pointer to the caller's `Work` (a fat reference on its stack), valid while the gate
    /// is open or anyone is inside; written only by the owner while the gate is 0.
    closure: AtomicPtr<()>,
    /// Helpers `0..wanted` take part in the current call.
    wanted: AtomicUsize,
    /// Set by the owner before it parks (after spinning [`SPIN`] for the helpers to leave):
    /// only then does the last helper out wake it through [`OWNER`].
    parked: AtomicBool,
}

static SHARED: Shared = Shared {
    epoch: AtomicU64::new(0),
    gate: AtomicUsize::new(0),
    closure: AtomicPtr::new(std::ptr::null_mut()),
    wanted: AtomicUsize::new(0),
    parked: AtomicBool::new(false),
};
static EPOCH: &AtomicU64 = &SHARED.epoch;
static GATE: &AtomicUsize = &SHARED.gate;
static CLOSURE: &AtomicPtr<()> = &SHARED.closure;
static WANTED: &AtomicUsize = &SHARED.wanted;
/// The owner of the current call, set when it parks (the last helper out wakes it).
static OWNER: Mutex<Option<Thread>> = Mutex::new(None);
/// The first panic payload of a helper in the current call.
static PANIC: Mutex<Option<Box<dyn Any + Send>>> = Mutex::new(None);
/// The helpers' handles (their index in it is their number); held by a call's owner.
static TEAM: Mutex<Vec<Thread>> = Mutex::new(Vec::new());

thread_local! {
    /// True on a helper, and on a caller while it runs its share: a nested call there does
    /// not use the team (it is taken).
    static IN_TEAM: Cell<bool> = const { Cell::new(false) };
}

/// Runs `work` on the calling thread and on up to `threads - 1` helpers (started on first
/// use, then kept), each of which may call it any number of times (0 if it wakes after the
/// work is done), and returns once every call of it has returned, re-raising the first
/// panic of any. `work` must claim its own work (each piece once). Returns false without
/// calling `work` when the team is not available (`threads < 2`, another call or a nested
/// one owns it, or no helper thread could be started): the caller then runs it otherwise.
pub fn run(threads: usize, work: Work<'_>) -> bool {
    if threads < 2 || IN_TEAM.with(Cell::get) {
        return false;
    }
    let mut team = match TEAM.try_lock() {
        Ok(t) => t,
        Err(TryLockError::WouldBlock) => return false,
        Err(TryLockError::Poisoned(e)) => e.into_inner(),
    };
    while team.len() < threads - 1 {
        let i = team.len();
        match std::thread::Builder::new().name(format!("offsetquad-team-{i}")).spawn(move || helper(i)) {
            Ok(h) => team.push(h.thread().clone()),
            Err(_) => break, // fewer helpers: the same results, later
        }
    }
    let helpers = team.len().min(threads - 1);
    if helpers == 0 {
        return false;
    }
    // The gate is closed and empty here (every call leaves it so): no helper reads these.
    CLOSURE.store(&work as *const Work<'_> as *mut (), Ordering::Relaxed);
    WANTED.store(helpers, Ordering::Relaxed);
    // Release: a helper that enters (an Acquire read of this store or of a later change in
    // its release sequence) sees CLOSURE and WANTED.
    GATE.store(OPEN, Ordering::Release);
    EPOCH.fetch_add(1, Ordering::Release);
    for h in &team[..helpers] {
        h.unpark();
    }
    IN_TEAM.with(|c| c.set(true));
    let mine = catch_unwind(AssertUnwindSafe(|| work(0)));
    IN_TEAM.with(|c| c.set(false));
    // Close: from here on nobody enters; wait until nobody is inside.
    GATE.fetch_and(!OPEN, Ordering::AcqRel);
    let start = Instant::now();
    // Acquire: the helpers' writes (their rows) happen before their leaving, seen here.
    while GATE.load(Ordering::Acquire) != 0 {
        if start.elapsed() < SPIN {
            std::hint::spin_loop();
        } else {
            // Woken by the last helper out: it reads `parked` after leaving (SeqCst), this
            // reads the gate after setting it (SeqCst), so one of the two sees the other.
            // The timeout only bounds the cost of a wake-up lost otherwise.
            *OWNER.lock().unwrap_or_else(PoisonError::into_inner) = Some(std::thread::current());
            SHARED.parked.store(true, Ordering::SeqCst);
            if GATE.load(Ordering::SeqCst) != 0 {
                std::thread::park_timeout(Duration::from_millis(1));
            }
            SHARED.parked.store(false, Ordering::Relaxed);
        }
    }
    CLOSURE.store(std::ptr::null_mut(), Ordering::Relaxed);
    let theirs = PANIC.lock().unwrap_or_else(PoisonError::into_inner).take();
    drop(team);
    if let Err(p) = mine {
        resume_unwind(p);
    }
    if let Some(p) = theirs {
        resume_unwind(p);
    }
    true
}

/// Calls the closure that `CLOSURE` points at, as helper `i`.
///
/// # Safety
/// The caller must be inside the gate (entered while it was open, not yet left): the
/// owner then neither returns nor changes `CLOSURE` (it waits for the gate to empty), so
/// the pointer is the `Work` of the current call, alive on the owner's stack.
unsafe fn call(i: usize) {
    let p = CLOSURE.load(Ordering::Relaxed) as *const Work<'static>;
    // SAFETY: by this function's contract `p` points at a live `Work` (`&(dyn Fn() +
    // Sync)`, shareable across threads); the `'static` is never relied on beyond this call,
    // which returns before the helper leaves the gate.
    let work: Work<'_> = unsafe { *p };
    work(i + 1)
}

/// A helper's life: wait for a new epoch (spin, then park), enter the gate if it is open,
/// run the closure if wanted, leave (waking the owner if last out of a closed gate).
fn helper(i: usize) {
    IN_TEAM.with(|c| c.set(true));
    let mut seen = EPOCH.load(Ordering::Acquire);
    loop {
        let start = Instant::now();
        let mut spins = 0u32;
        loop {
            let e = EPOCH.load(Ordering::Acquire);
            if e != seen {
                seen = e;
                break;
            }
            spins = spins.wrapping_add(1);
            if spins % 64 != 0 || start.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                // The owner unparks after bumping the epoch: a token left before this
                // park makes it return at once, so no call is missed.
                std::thread::park();
            }
        }
        let mut g = GATE.load(Ordering::Relaxed);
        let entered = loop {
            if g & OPEN == 0 {
                break false;
            }
            match GATE.compare_exchange_weak(g, g + INSIDE, Ordering::Acquire, Ordering::Relaxed) {
                Ok(_) => break true,
                Err(now) => g = now,
            }
        };
        if !entered {
            continue;
        }
        if i < WANTED.load(Ordering::Relaxed) {
            // SAFETY: inside the gate (entered above, left below).
            if let Err(p) = catch_unwind(|| unsafe { call(i) }) {
                let mut slot = PANIC.lock().unwrap_or_else(PoisonError::into_inner);
                if slot.is_none() {
                    *slot = Some(p);
                }
            }
        }
        // Release: this helper's writes happen before the owner sees the gate empty.
        if GATE.fetch_sub(INSIDE, Ordering::SeqCst) == INSIDE && SHARED.parked.load(Ordering::SeqCst) {
            // Last out of a closed gate, and the owner has parked (or is about to).
            if let Some(t) = OWNER.lock().unwrap_or_else(PoisonError::into_inner).as_ref() {
                t.unpark();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;

    /// Counts `0..n` claimed through one counter by whoever runs `work`: each claimed once.
    fn claim_all(threads: usize, n: usize, hits: &[AtomicUsize], on_helper: &AtomicBool) -> bool {
        let next = AtomicUsize::new(0);
        let work = |_: usize| loop {
            let c = next.fetch_add(1, Ordering::Relaxed);
            if c >= n {
                break;
            }
            hits[c].fetch_add(1, Ordering::Relaxed);
            if std::thread::current().name().is_some_and(|s| s.starts_with("offsetquad-team-")) {
                on_helper.store(true, Ordering::Relaxed);
            }
            // Some work, so that helpers get a share.
            std::hint::black_box((0..200).fold(0u64, |a, b| a.wrapping_mul(31).wrapping_add(b)));
        };
        run(threads, &work)
    }

    /// Whether a helper takes part in one call: whoever claims the first of two pieces waits
    /// (up to 10 s, yielding) until another thread has claimed the second, so two threads
    /// claim them, and at most one is the caller. (Not "the caller claims the first": a
    /// helper still spinning from the previous call may enter before the caller runs its
    /// share, and take the first piece.) Retried while the team is taken by another test.
    fn a_helper_joins() -> bool {
        loop {
            let (next, helper) = (AtomicUsize::new(0), AtomicBool::new(false));
            let work = |_: usize| loop {
                let c = next.fetch_add(1, Ordering::SeqCst);
                if c >= 2 {
                    break;
                }
                if std::thread::current().name().is_some_and(|s| s.starts_with("offsetquad-team-")) {
                    helper.store(true, Ordering::SeqCst);
                }
                if c == 1 {
                    break;
                }
                let t0 = Instant::now();
                while next.load(Ordering::SeqCst) < 2 && t0.elapsed() < Duration::from_secs(10) {
                    std::thread::yield_now();
                }
            };
            if run(2, &work) {
                return helper.load(Ordering::SeqCst);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Every piece is done exactly once, over many calls with 2-5 threads, and a helper
    /// takes part (one claims a piece while the caller holds its first).
    #[test]
    fn every_piece_runs_once_and_helpers_take_part() {
        let on_helper = AtomicBool::new(false);
        for it in 0..2000 {
            let n = it % 97;
            let hits: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
            if claim_all(2 + it % 4, n, &hits, &on_helper) {
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1), "call {it}");
            }
        }
        assert!(a_helper_joins());
        assert!(!run(1, &|_: usize| panic!("threads = 1 never runs on the team")));
    }

    /// A panic on any participant reaches the caller after all others returned; the team
    /// (helpers included) then works as before; a nested call finds the team taken.
    #[test]
    fn a_panic_reaches_the_caller_and_later_calls_still_use_the_team() {
        for _ in 0..20 {
            let next = AtomicUsize::new(0);
            let work = |_: usize| loop {
                let c = next.fetch_add(1, Ordering::Relaxed);
                if c >= 64 {
                    break;
                }
                assert!(c != 17, "row 17");
            };
            // Retried while another test holds the team; then it runs and re-raises.
            loop {
                match catch_unwind(AssertUnwindSafe(|| run(2, &work))) {
                    Ok(false) => std::thread::sleep(Duration::from_millis(1)),
                    Ok(true) => panic!("row 17 did not panic"),
                    Err(p) => {
                        let msg = p.downcast_ref::<&str>().copied().or(p.downcast_ref::<String>().map(String::as_str));
                        assert_eq!(msg, Some("row 17"));
                        break;
                    }
                }
            }
        }
        let on_helper = AtomicBool::new(false);
        for _ in 0..200 {
            let hits: Vec<AtomicUsize> = (0..64).map(|_| AtomicUsize::new(0)).collect();
            if claim_all(2, 64, &hits, &on_helper) {
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
            }
        }
        assert!(a_helper_joins(), "no helper took part after the panics");
        let nested = AtomicUsize::new(0);
        let outer = |_: usize| {
            if !run(2, &|_: usize| ()) {
                nested.fetch_add(1, Ordering::Relaxed);
            }
        };
        while !run(2, &outer) {}
        assert!(nested.load(Ordering::Relaxed) >= 1);
    }

    /// A helper slower than the owner's spin ([`SPIN`]): the owner parks, and still returns
    /// only after the helper has left, with the helper's writes visible (woken by it, or at
    /// worst by the timeout: either way never before it leaves).
    #[test]
    fn the_owner_parks_for_a_slow_helper_and_sees_its_work() {
        let (mut slow_seen, t0) = (0, Instant::now());
        while slow_seen < 10 && t0.elapsed() < Duration::from_secs(20) {
            let (done, ran) = (AtomicBool::new(false), AtomicBool::new(false));
            let work = |who: usize| {
                if who == 0 {
                    // The caller's share: wait (up to 1 s) for a helper to start, so that
                    // the caller then waits at the gate while the helper sleeps.
                    let t0 = Instant::now();
                    while !ran.load(Ordering::SeqCst) && t0.elapsed() < Duration::from_secs(1) {
                        std::thread::yield_now();
                    }
                } else if !ran.swap(true, Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(3));
                    done.store(true, Ordering::Relaxed);
                }
            };
            if !run(2, &work) {
                std::thread::sleep(Duration::from_millis(1)); // the team is another test's
            } else if ran.load(Ordering::Relaxed) {
                assert!(done.load(Ordering::Relaxed), "returned before the helper left");
                slow_seen += 1;
            }
        }
        // A call that gets the team has a helper (the caller waits up to 1 s for one).
        assert!(slow_seen == 10, "a helper took part in only {slow_seen} calls in 20 s");
    }

    /// Calls from 6 threads at once: one owns the team at a time, the others are refused
    /// (and run their work themselves here); every piece of every call done once, no hang.
    #[test]
    fn concurrent_callers_never_hang_and_each_piece_runs_once() {
        std::thread::scope(|s| {
            for t in 0..6 {
                s.spawn(move || {
                    let on_helper = AtomicBool::new(false);
                    for it in 0..300 {
                        let n = 1 + (it * 7 + t) % 80;
                        let hits: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
                        if !claim_all(2 + t % 3, n, &hits, &on_helper) {
                            hits.iter().for_each(|h| {
                                h.fetch_add(1, Ordering::Relaxed);
                            });
                        }
                        assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1), "thread {t}, call {it}");
                    }
                });
            }
        });
    }
}

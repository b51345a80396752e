//! The thread pools of the parallel paths (batches, many closed loops).

use crate::error::{Error, Result};
use rayon::prelude::*;
use std::cell::Cell;
use std::sync::{Mutex, OnceLock, PoisonError};

pub mod team;

/// Tasks per pool thread that a parallel batch is cut into (unless its tasks would then
/// be smaller or larger than the caller's bounds): a call ends when its last task does, so
/// a thread that starts late (woken from sleep) or draws the heavier rows leaves the other
/// waiting for up to one task, 1/16 of a thread's share here (N = 1000 cut into tasks of 64
/// rows gave 16 tasks, 1/8 of each of 2 threads' share). A task costs one of rayon's splits
/// (well under a microsecond).
pub const TASKS_PER_THREAD: usize = 16;

/// Rows per task for `n` rows on [`width`] threads: the
/// smallest multiple of `multiple` (4 for the lane kernel: each task's groups of 4 are then
/// the batch's own) that gives at most [`TASKS_PER_THREAD`] tasks per thread, kept within
/// `min..=max` (`max`: the size whose scheduling is negligible next to its work, for large
/// batches; `min`: the smallest task worth a split). Where the rows are cut changes no
/// result: every row is computed on its own. For parallel paths only: reading the global
/// pool's size starts it (threads, allocations) the first time.
pub fn task_rows(n: usize, min: usize, max: usize, multiple: usize) -> usize {
    let tasks = TASKS_PER_THREAD * width();
    n.div_ceil(tasks).clamp(min.max(1), max.max(min).max(1)).next_multiple_of(multiple.max(1))
}

/// The most threads a parallel call may ask for (`threads` in `1..=MAX_THREADS`).
pub const MAX_THREADS: usize = 4096;

/// Runs `f` on a pool of `threads` threads (`None`: rayon's global pool, every core).
/// Pools are built once per thread count and reused (building one costs ~0.2 ms).
///
/// Called from outside any pool, `f` is handed to the pool once and runs there whole, so
/// its parallel loops start from inside (each parallel loop started from outside a pool is
/// a hand-off of its own, several microseconds: waking a worker, and waking the caller at
/// the end). Inside a pool, `None` runs `f` right there, on that pool.
pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    use std::collections::HashMap;
    use std::sync::Arc;
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    match threads {
        None if rayon::current_thread_index().is_none() => Ok(rayon::scope(|_| f())),
        None => Ok(f()),
        Some(0) => Err(Error::invalid("threads", 0, "None or an integer >= 1")),
        Some(k) if k > MAX_THREADS => Err(Error::invalid("threads", k, format!("at most {MAX_THREADS}"))),
        Some(k) => {
            let pool = {
                let mut pools = POOLS.get_or_init(|| Mutex::new(HashMap::new())).lock().unwrap_or_else(|e| e.into_inner());
                match pools.get(&k) {
                    Some(p) => p.clone(),
                    None => {
                        let p = rayon::ThreadPoolBuilder::new()
                            .num_threads(k)
                            .build()
                            .map_err(|e| Error::invalid("threads", k, format!("a thread count the system allows ({e})")))?;
                        let p = Arc::new(p);
                        pools.insert(k, p.clone());
                        p
                    }
                }
            };
            Ok(pool.install(f))
        }
    }
}

/// Runs `f(parallel)` for a batch: on the calling thread with `parallel` false when the
/// batch is not `big` enough to share or `threads` is 1 (a 1-thread pool computes the same
/// as the caller would, a hand-off later). Else with `parallel` true: from outside any pool
/// on the calling thread, its parallel loops ([`for_chunks2`]) then sharing their chunks
/// with `threads - 1` helpers of the [`team`] (the caller works too; no hand-off), and from
/// inside a pool in [`with_threads`]. Refuses a bad `threads` either way.
pub fn run_batch<R: Send>(threads: Option<usize>, big: bool, f: impl FnOnce(bool) -> R + Send) -> Result<R> {
    match threads {
        Some(k) if k == 0 || k > MAX_THREADS => with_threads(threads, || f(false)),
        Some(1) => Ok(f(false)),
        _ if !big => Ok(f(false)),
        _ if rayon::current_thread_index().is_some() => with_threads(threads, || f(true)),
        _ => Ok(with_width(threads.unwrap_or(0), || f(true))),
    }
}

thread_local! {
    /// The thread count of the [`run_batch`] running on this thread outside any pool (0:
    /// none, the global pool's).
    static WIDTH: Cell<usize> = const { Cell::new(0) };
}

/// Runs `f` with [`WIDTH`] set to `k` (restored after, also on a panic).
fn with_width<R>(k: usize, f: impl FnOnce() -> R) -> R {
    struct Restore(usize);
    impl Drop for Restore {
        fn drop(&mut self) {
            WIDTH.with(|w| w.set(self.0));
        }
    }
    let _restore = Restore(WIDTH.with(|w| w.replace(k)));
    f()
}

/// The threads a parallel loop started here runs on: on a pool's thread that pool's; else
/// the [`run_batch`] running on this thread's `threads`, or by default (`threads=None`) the
/// global pool's size (every core, or `RAYON_NUM_THREADS`).
pub fn width() -> usize {
    static GLOBAL: OnceLock<usize> = OnceLock::new();
    if rayon::current_thread_index().is_some() {
        return rayon::current_num_threads().max(1);
    }
    match WIDTH.with(Cell::get) {
        0 => *GLOBAL.get_or_init(|| rayon::current_num_threads().max(1)),
        k => k,
    }
}

/// [`for_chunks2`] of one buffer: `body(c, chunk)` for chunk `c` of `len_a` elements of `a`.
pub fn for_chunks<A: Send>(a: &mut [A], len_a: usize, body: impl Fn(usize, &mut [A]) -> Result<()> + Sync) -> Result<()> {
    // One unit per chunk (a `Vec` of a zero-sized type allocates nothing).
    let mut units = vec![(); a.len().div_ceil(len_a.max(1))];
    for_chunks2(a, len_a, &mut units, 1, |c, x, _| body(c, x))
}

/// Runs `body(c, a_c, b_c)` for every chunk `c` of `len_a` elements of `a` and `len_b` of
/// `b` (zipped: as many chunks as the shorter has), in parallel on [`width`] threads, and
/// returns the error of the lowest-index failing chunk (each chunk returns its own first),
/// whatever the thread count; every chunk runs, also after an error (the in-place step
/// relies on it). From outside any pool, on the calling thread and the [`team`]'s helpers,
/// which claim the chunks one by one from a shared iterator (a lock held only to take the
/// next chunk); when the team is taken (another thread's call, or a nested call), on the
/// rayon pool as from inside one: `par_chunks_mut`, rayon's splitting and stealing.
/// Allocation-free (the team's helpers are started once).
pub fn for_chunks2<A: Send, B: Send>(
    a: &mut [A],
    len_a: usize,
    b: &mut [B],
    len_b: usize,
    body: impl Fn(usize, &mut [A], &mut [B]) -> Result<()> + Sync,
) -> Result<()> {
    let (len_a, len_b) = (len_a.max(1), len_b.max(1));
    let on_pool = |a: &mut [A], b: &mut [B]| {
        let first_err = a
            .par_chunks_mut(len_a)
            .zip(b.par_chunks_mut(len_b))
            .enumerate()
            .filter_map(|(c, (x, y))| body(c, x, y).err().map(|e| (c, e)))
            .min_by_key(|(c, _)| *c);
        first_err.map_or(Ok(()), |(_, e)| Err(e))
    };
    if rayon::current_thread_index().is_some() {
        return on_pool(a, b);
    }
    let k = width();
    let chunks = Mutex::new(a.chunks_mut(len_a).zip(b.chunks_mut(len_b)).enumerate());
    let first_err: Mutex<Option<(usize, Error)>> = Mutex::new(None);
    let work = || loop {
        let next = chunks.lock().unwrap_or_else(PoisonError::into_inner).next();
        let Some((c, (x, y))) = next else { break };
        if let Err(e) = body(c, x, y) {
            let mut first = first_err.lock().unwrap_or_else(PoisonError::into_inner);
            if first.as_ref().is_none_or(|(f, _)| c < *f) {
                *first = Some((c, e));
            }
        }
    };
    if k < 2 {
        work();
    } else if !team::run(k, &work) {
        let threads = WIDTH.with(Cell::get);
        return with_threads((threads > 0).then_some(threads), || on_pool(a, b))?;
    }
    match first_err.into_inner().unwrap_or_else(PoisonError::into_inner) {
        None => Ok(()),
        Some((_, e)) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_rows_are_the_smallest_multiple_giving_at_most_tasks_per_thread_tasks() {
        for k in [1usize, 2, 3, 8] {
            for n in [1usize, 5, 255, 256, 1000, 4097, 10_000, 1_000_000] {
                let got = with_threads(Some(k), || task_rows(n, 16, 64, 4)).unwrap();
                // By search: the first multiple of 4 in [16, 64] whose tasks number at most
                // TASKS_PER_THREAD per thread, else the cap.
                let want = (16..=64).step_by(4).find(|r| r * TASKS_PER_THREAD * k >= n).unwrap_or(64);
                assert_eq!(got, want, "{k} threads, n = {n}");
            }
        }
        assert_eq!(with_threads(Some(2), || task_rows(256, 1, 16, 1)).unwrap(), 8);
    }

    /// `None` from outside a pool runs on the global pool (its worker), from inside a pool
    /// on that pool; `run_batch` runs serially on the caller for 1 thread or a small batch,
    /// else on the caller with `k` threads' loops (outside a pool) or on a `k`-thread pool
    /// (inside one), and refuses what `with_threads` refuses.
    #[test]
    fn calls_run_where_their_thread_count_says() {
        let global = rayon::current_num_threads(); // outside any pool: the global pool's
        assert_eq!(with_threads(None, || (rayon::current_thread_index().is_some(), rayon::current_num_threads())).unwrap(), (true, global));
        assert_eq!(with_threads(Some(3), || with_threads(None, rayon::current_num_threads).unwrap()).unwrap(), 3);
        let here = || (rayon::current_thread_index(), rayon::current_num_threads());
        let caller = here();
        assert_eq!(run_batch(Some(1), true, |p| (p, here())).unwrap(), (false, caller));
        assert_eq!(run_batch(None, false, |p| (p, here())).unwrap(), (false, caller));
        // From outside any pool: on the caller, its loops on 3 threads (the team's).
        let (p, (index, _), k) = run_batch(Some(3), true, |p| (p, here(), width())).unwrap();
        assert!(p && index.is_none() && k == 3);
        assert_eq!(width(), global, "restored after the call");
        // From inside a pool: on a 3-thread pool.
        let inside = with_threads(Some(2), || run_batch(Some(3), true, |p| (p, here())).unwrap()).unwrap();
        assert!(inside.0 && inside.1 .0.is_some() && inside.1 .1 == 3);
        for bad in [0, MAX_THREADS + 1] {
            assert!(run_batch(Some(bad), false, |_| ()).unwrap_err().to_string().starts_with("threads"));
        }
    }
}

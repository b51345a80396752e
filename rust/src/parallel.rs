//! The thread pools of the parallel paths (batches, many closed loops).

use crate::error::{Error, Result};

/// Tasks per pool thread that a parallel batch is cut into (unless its tasks would then
/// be smaller or larger than the caller's bounds): a call ends when its last task does, so
/// a thread that starts late (woken from sleep) or draws the heavier rows leaves the other
/// waiting for up to one task, 1/16 of a thread's share here (N = 1000 cut into tasks of 64
/// rows gave 16 tasks, 1/8 of each of 2 threads' share). A task costs one of rayon's splits
/// (well under a microsecond).
pub const TASKS_PER_THREAD: usize = 16;

/// Rows per task for `n` rows on the current pool ([`rayon::current_num_threads`]): the
/// smallest multiple of `multiple` (4 for the lane kernel: each task's groups of 4 are then
/// the batch's own) that gives at most [`TASKS_PER_THREAD`] tasks per thread, kept within
/// `min..=max` (`max`: the size whose scheduling is negligible next to its work, for large
/// batches; `min`: the smallest task worth a split). Where the rows are cut changes no
/// result: every row is computed on its own. For parallel paths only: reading the pool's
/// size starts rayon's global pool (threads, allocations) when called outside any pool.
pub fn task_rows(n: usize, min: usize, max: usize, multiple: usize) -> usize {
    let tasks = TASKS_PER_THREAD * rayon::current_num_threads().max(1);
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
    use std::sync::{Arc, Mutex, OnceLock};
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
/// batch is not `big` enough to share or `threads` is 1 (no hand-off to a pool: a 1-thread
/// pool computes the same as the caller would, a hand-off later), else in [`with_threads`]
/// with `parallel` true. Refuses a bad `threads` either way.
pub fn run_batch<R: Send>(threads: Option<usize>, big: bool, f: impl FnOnce(bool) -> R + Send) -> Result<R> {
    match threads {
        Some(k) if k == 0 || k > MAX_THREADS => with_threads(threads, || f(false)),
        Some(1) => Ok(f(false)),
        _ if !big => Ok(f(false)),
        _ => with_threads(threads, || f(true)),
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
    /// on a `k`-thread pool otherwise, and refuses what `with_threads` refuses.
    #[test]
    fn calls_run_where_their_thread_count_says() {
        let global = rayon::current_num_threads(); // outside any pool: the global pool's
        assert_eq!(with_threads(None, || (rayon::current_thread_index().is_some(), rayon::current_num_threads())).unwrap(), (true, global));
        assert_eq!(with_threads(Some(3), || with_threads(None, rayon::current_num_threads).unwrap()).unwrap(), 3);
        let here = || (rayon::current_thread_index(), rayon::current_num_threads());
        let caller = here();
        assert_eq!(run_batch(Some(1), true, |p| (p, here())).unwrap(), (false, caller));
        assert_eq!(run_batch(None, false, |p| (p, here())).unwrap(), (false, caller));
        let (p, (index, k)) = run_batch(Some(3), true, |p| (p, here())).unwrap();
        assert!(p && index.is_some() && k == 3);
        for bad in [0, MAX_THREADS + 1] {
            assert!(run_batch(Some(bad), false, |_| ()).unwrap_err().to_string().starts_with("threads"));
        }
    }
}

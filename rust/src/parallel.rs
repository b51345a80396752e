//! The thread pools of the parallel paths (batches, many closed loops).

use crate::error::{Error, Result};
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
    with_local(&WIDTH, k, f)
}

/// Runs `f` with the thread-local `key` set to `value`, the earlier value restored after,
/// also on a panic.
pub(crate) fn with_local<R>(key: &'static std::thread::LocalKey<Cell<usize>>, value: usize, f: impl FnOnce() -> R) -> R {
    struct Restore(&'static std::thread::LocalKey<Cell<usize>>, usize);
    impl Drop for Restore {
        fn drop(&mut self) {
            self.0.with(|c| c.set(self.1));
        }
    }
    let _restore = Restore(key, key.with(|c| c.replace(value)));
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

/// Runs `work(i)` for every thread `i` of the current pool: `work(0)` on this thread, the
/// others as jobs of `rayon::join` (on the stack: no allocation) that idle workers steal (a
/// job that nobody stole runs here after, and finds no work left).
fn on_pool(work: &(dyn Fn(usize) + Sync)) {
    fn spread(lo: usize, hi: usize, work: &(dyn Fn(usize) + Sync)) {
        if hi - lo <= 1 {
            work(lo)
        } else {
            let mid = lo + (hi - lo) / 2;
            rayon::join(|| spread(lo, mid, work), || spread(mid, hi, work));
        }
    }
    spread(0, rayon::current_num_threads().max(1), work)
}

/// The chunks `first..end` of a [`for_chunks2`] call that nobody has claimed yet: what is
/// left of its two buffers (cut at chunk boundaries: chunk `c` is `a[c len_a..]`'s first
/// `len_a` entries, and `b`'s likewise).
struct Rest<'x, A, B> {
    a: &'x mut [A],
    b: &'x mut [B],
    first: usize,
    end: usize,
}

impl<'x, A, B> Rest<'x, A, B> {
    /// Claims `⌈left / (2 threads)⌉` chunks from the front or the back: the first one's index
    /// and their entries of `a` and `b`; None when none is left.
    fn claim(&mut self, from_back: bool, threads: usize, len_a: usize, len_b: usize) -> Option<(usize, &'x mut [A], &'x mut [B])> {
        let left = self.end - self.first;
        if left == 0 {
            return None;
        }
        let m = left.div_ceil(2 * threads.max(1));
        let (a, b) = (std::mem::take(&mut self.a), std::mem::take(&mut self.b));
        // Cut where the claimed chunks start (back) or end (front); the last chunk may be short.
        let cut = if from_back { left - m } else { m };
        let (a0, a1) = a.split_at_mut((cut * len_a).min(a.len()));
        let (b0, b1) = b.split_at_mut((cut * len_b).min(b.len()));
        if from_back {
            (self.a, self.b, self.end) = (a0, b0, self.end - m);
            Some((self.end, a1, b1))
        } else {
            let c = self.first;
            (self.a, self.b, self.first) = (a1, b1, self.first + m);
            Some((c, a0, b0))
        }
    }
}

/// Runs `body(c, a_c, b_c)` for every chunk `c` of `len_a` elements of `a` and `len_b` of
/// `b` (zipped: as many chunks as the shorter has), in parallel on [`width`] threads, and
/// returns the error of the lowest-index failing chunk (each chunk returns its own first),
/// whatever the thread count; every chunk runs, also after an error (the in-place step
/// relies on it). From outside any pool, on the calling thread and the [`team`]'s helpers,
/// which claim runs of chunks from what is left (a lock held only to take a run), the caller
/// from the front and the helpers from the back; from inside a pool, and when the team is
/// taken (another thread's call, or a nested call), the same with the pool's threads
/// ([`on_pool`]).
/// Allocation-free (the team's helpers are started once).
pub fn for_chunks2<A: Send, B: Send>(
    a: &mut [A],
    len_a: usize,
    b: &mut [B],
    len_b: usize,
    body: impl Fn(usize, &mut [A], &mut [B]) -> Result<()> + Sync,
) -> Result<()> {
    let (len_a, len_b) = (len_a.max(1), len_b.max(1));
    let k = width();
    let n = a.len().div_ceil(len_a).min(b.len().div_ceil(len_b));
    let (a_n, b_n) = ((n * len_a).min(a.len()), (n * len_b).min(b.len()));
    let rest = Mutex::new(Rest { a: &mut a[..a_n], b: &mut b[..b_n], first: 0, end: n });
    let first_err: Mutex<Option<(usize, Error)>> = Mutex::new(None);
    // The first thread (0) claims chunks from the front, the others from the back, each claim
    // `1/(2k)` of what is left (at least one chunk): in a loop of calls each thread then
    // mostly gets the rows it had last time, still in its cache (an in-place step reads and
    // writes them; claimed one by one in turns, about half of them moved between the cores'
    // caches every call), and a call takes a few claims, not one per chunk (each moves the
    // lock's cache line between the cores: hundreds of ns on a VM whose vCPUs sit on
    // different L3s; rayon's splitting into tasks cost as much per steal).
    let work = |who: usize| loop {
        let claim = rest.lock().unwrap_or_else(PoisonError::into_inner).claim(who != 0, k, len_a, len_b);
        let Some((c0, xs, ys)) = claim else { break };
        for (j, (x, y)) in xs.chunks_mut(len_a).zip(ys.chunks_mut(len_b)).enumerate() {
            let c = c0 + j;
            if let Err(e) = body(c, x, y) {
                let mut first = first_err.lock().unwrap_or_else(PoisonError::into_inner);
                if first.as_ref().is_none_or(|(f, _)| c < *f) {
                    *first = Some((c, e));
                }
            }
        }
    };
    if rayon::current_thread_index().is_some() {
        on_pool(&work);
    } else if k < 2 {
        work(0);
    } else if !team::run(k, &work) {
        let threads = WIDTH.with(Cell::get);
        with_threads((threads > 0).then_some(threads), || on_pool(&work))?;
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

    /// Every chunk of the zipped buffers (as many as the shorter has, the last one short) runs
    /// exactly once with its own index, on 1-5 threads from outside any pool (the team, whose
    /// caller and helpers claim runs of chunks from the two ends) and from inside a pool;
    /// entries past the zipped chunks are not touched; the error is the lowest failing
    /// chunk's, and every chunk still runs.
    #[test]
    fn for_chunks2_runs_every_chunk_once_with_its_index() {
        for threads in [1usize, 2, 3, 5] {
            for (na, la, nb, lb) in [(0, 3, 0, 2), (1, 3, 5, 2), (100, 7, 60, 4), (64, 4, 64, 4), (97, 8, 500, 3), (1000, 32, 1000, 32)] {
                for inside in [false, true] {
                    let (mut a, mut b) = (vec![0usize; na], vec![0usize; nb]);
                    let n = na.div_ceil(la).min(nb.div_ceil(lb));
                    let fail = [n / 3, n / 2, n.saturating_sub(1)];
                    let call = |a: &mut [usize], b: &mut [usize]| {
                        run_batch(Some(threads), true, |_| {
                            for_chunks2(a, la, b, lb, |c, x, y| {
                                x.iter_mut().for_each(|v| *v += c + 1);
                                y.iter_mut().for_each(|v| *v += c + 1);
                                match fail.contains(&c) {
                                    true => Err(Error::invalid("chunk", c, "not failing")),
                                    false => Ok(()),
                                }
                            })
                        })
                        .unwrap()
                    };
                    let got = match inside {
                        false => call(&mut a, &mut b),
                        true => with_threads(Some(threads), || call(&mut a, &mut b)).unwrap(),
                    };
                    let case = format!("{threads} threads, inside {inside}, {na}/{la} {nb}/{lb}");
                    if n > 0 {
                        assert_eq!(got.unwrap_err().to_string(), format!("chunk must be not failing, got {}", n / 3), "{case}");
                    }
                    for (buf, len) in [(&a, la), (&b, lb)] {
                        for (i, v) in buf.iter().enumerate() {
                            let want = if i / len < n { i / len + 1 } else { 0 };
                            assert_eq!(*v, want, "{case}: entry {i}");
                        }
                    }
                }
            }
        }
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

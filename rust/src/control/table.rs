//! The flat feed-forward tabulated on a run's time grid, filled while the run goes (issue 15,
//! goal 3: a fresh run no longer waits for its table).
//!
//! The table is cut in chunks of [`CHUNK`] grid points. Each chunk is unclaimed (its buffer,
//! reserved but empty, is in `spare`), claimed (a filler took the buffer) or done (its entries
//! are in `done`). A helper on the thread pool ([`Ahead`]) claims and fills chunks from the
//! start; the run's loop, on reaching a grid point, uses its chunk if done and fills the
//! chunk itself if unclaimed. If another filler holds it (the helper, which the loop catches
//! at once: a flat map costs about one closed-loop step), the loop does not compute the
//! helper's work again: it fills the LAST unclaimed chunk of the run instead (work the
//! helper would have reached last; at most one per chunk of its own progress), and uses its
//! own chunk if the helper finished it meanwhile; otherwise (nothing left to claim, or a
//! chunk filled from the back within the last chunk) it evaluates the map for that sample
//! on the fly. So both threads compute distinct entries until the table is
//! complete, and the loop never waits. Every entry is the same function of the same time,
//! so the same bits whoever computed it: a table is a pure cache of the map (keeping one
//! between runs, sharing it among clones, or filling it in any order changes no result).

use super::geometric::ReferenceMap;
use super::Cancel;
use crate::flatness::FlatReference;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock};

/// Grid points per chunk: a chunk is ~68 KB (below glibc's mmap threshold) and ~0.2 ms of
/// flat maps, so a filler sees a stop request within that time.
pub const CHUNK: usize = 256;

/// Most chunk buffers [`SPARE`] keeps: 320 × ~68 KB ≈ 22 MB, the chunks of two paper runs'
/// tables (40 001 points, 157 chunks each) or of one with the hold compensation (313).
pub const MAX_SPARE_CHUNKS: usize = 320;

/// Chunk buffers (each of capacity [`CHUNK`], empty) of dropped tables, for new tables to
/// fill: their pages are resident already, so a later fresh run in a process takes none of
/// the ~17 first-touch page faults per chunk that a new heap buffer costs (glibc gives a
/// freed table's memory back to the kernel, and a fresh run's helper, which fills most of
/// the table, ran slower than the loop because of them). A pure memory cache: a buffer is
/// handed out empty (`len` 0) and a filler pushes every entry it holds, so no entry is read
/// before this table wrote it (whatever the memory held before; see the test
/// `recycled_buffers_full_of_nan_give_the_same_bits`).
static SPARE: Mutex<Vec<Vec<FlatReference>>> = Mutex::new(Vec::new());

/// `n` empty buffers of capacity [`CHUNK`], from `spare` first (the process's [`SPARE`]);
/// `None` when the memory cannot be reserved.
fn chunk_buffers(spare: &Mutex<Vec<Vec<FlatReference>>>, n: usize) -> Option<Vec<Vec<FlatReference>>> {
    let mut bufs = Vec::new();
    bufs.try_reserve_exact(n).ok()?;
    {
        // A poisoned lock cannot happen (nothing panics under it); its list is valid anyway.
        let mut spare = spare.lock().unwrap_or_else(|e| e.into_inner());
        let k = spare.len().saturating_sub(n);
        bufs.extend(spare.drain(k..));
    }
    while bufs.len() < n {
        let mut buf = Vec::new();
        buf.try_reserve_exact(CHUNK).ok()?;
        bufs.push(buf);
    }
    Some(bufs)
}

/// Gives the buffers of a dropped table back to `spare` (the process's [`SPARE`]), emptied;
/// those beyond [`MAX_SPARE_CHUNKS`] are freed.
fn recycle(spare: &Mutex<Vec<Vec<FlatReference>>>, bufs: impl Iterator<Item = Vec<FlatReference>>) {
    let mut spare = spare.lock().unwrap_or_else(|e| e.into_inner());
    for mut buf in bufs {
        if spare.len() >= MAX_SPARE_CHUNKS {
            break;
        }
        if buf.capacity() == CHUNK {
            buf.clear();
            spare.push(buf);
        }
    }
}

/// One chunk's entries once filled, and whether all of them are finite.
struct Filled {
    refs: Vec<FlatReference>,
    finite: bool,
}

/// What [`ReferenceTable::fill`] found or did.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Fill {
    /// The chunk was done already.
    Done,
    /// This call filled it.
    Filled,
    /// Another filler holds it.
    Held,
    /// This call gave it up (its `stop` turned true): unclaimed again.
    Stopped,
}

/// One chunk: the empty reserved buffer while unclaimed, the entries once done.
struct Chunk {
    spare: Mutex<Option<Vec<FlatReference>>>,
    done: OnceLock<Filled>,
}

/// The flat feed-forward on the uniform grid `t0 + k h`, `k = 0..len`, filled chunk by chunk
/// on demand ([`ReferenceTable::get`]) or ahead of a run ([`ReferenceTable::fill_all`],
/// [`Ahead`]). Shared by the clones of a controller. Off-grid times, entries not filled yet
/// and chunks with a non-finite entry fall back to the map.
pub struct ReferenceTable {
    t0: f64,
    h: f64,
    len: usize,
    map: Arc<dyn ReferenceMap>,
    chunks: Vec<Chunk>,
    /// Chunks at or above this index are claimed or done (a hint for the loop's search of
    /// the last unclaimed chunk, [`ReferenceTable::fill_last`]); 0 until a helper is started
    /// ([`Ahead::spawn`] raises it to the run's chunk count), so that without a helper the
    /// loop never fills a chunk it is not at.
    back: AtomicUsize,
    /// One past the grid index at which the loop last filled a chunk from the back: it does
    /// so at most once per [`CHUNK`] grid points of its own progress, so that between two
    /// polls of the run's cancel flag it adds at most `POLL_EVERY / CHUNK` chunks of maps
    /// (enough to share the work: the helper fills a chunk in about the time the loop
    /// crosses one).
    next_steal: AtomicUsize,
}

impl std::fmt::Debug for ReferenceTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferenceTable").field("t0", &self.t0).field("h", &self.h).field("len", &self.len).finish_non_exhaustive()
    }
}

impl ReferenceTable {
    /// An empty table of `map` at `t0 + k h`, `k = 0..n`, its memory reserved (not touched:
    /// the pages are faulted in by whoever fills them). `None` when the memory cannot be
    /// reserved (the controller then evaluates the map at each call, with the same results).
    /// Its chunk buffers come from those of dropped tables first ([`SPARE`]), each of room
    /// for [`CHUNK`] entries (the last chunk's too, so that every spare buffer fits any chunk).
    pub fn new(map: Arc<dyn ReferenceMap>, t0: f64, h: f64, n: usize) -> Option<Self> {
        Self::with_buffers(map, t0, h, n, chunk_buffers(&SPARE, n.div_ceil(CHUNK))?)
    }

    /// [`ReferenceTable::new`] with the given chunk buffers (one per chunk, each of capacity
    /// [`CHUNK`]; what they hold is never read).
    fn with_buffers(map: Arc<dyn ReferenceMap>, t0: f64, h: f64, n: usize, bufs: Vec<Vec<FlatReference>>) -> Option<Self> {
        debug_assert!(bufs.len() == n.div_ceil(CHUNK) && bufs.iter().all(|b| b.capacity() >= CHUNK));
        let mut chunks = Vec::new();
        chunks.try_reserve_exact(bufs.len()).ok()?;
        chunks.extend(bufs.into_iter().map(|buf| Chunk { spare: Mutex::new(Some(buf)), done: OnceLock::new() }));
        Some(ReferenceTable { t0, h, len: n, map, chunks, back: AtomicUsize::new(0), next_steal: AtomicUsize::new(0) })
    }

    /// Whether this table covers the grid `t0 + k h`, `k = 0..n`.
    pub fn fits(&self, t0: f64, h: f64, n: usize) -> bool {
        self.t0 == t0 && self.h == h && self.len >= n
    }

    /// The chunks that hold the first `n` grid points.
    fn chunks_for(&self, n: usize) -> usize {
        n.min(self.len).div_ceil(CHUNK)
    }

    /// Whether the first `n` grid points are all filled.
    pub fn is_filled(&self, n: usize) -> bool {
        self.chunks[..self.chunks_for(n)].iter().all(|c| c.done.get().is_some())
    }

    /// Fills every unclaimed chunk of the first `n` grid points, in parallel on the current
    /// pool; stops early when `cancel` is raised (what was filled is kept: every entry is
    /// the map's value whenever it was computed). Chunks another filler holds are left to it.
    pub fn fill_all(&self, n: usize, cancel: &Cancel) {
        use rayon::prelude::*;
        (0..self.chunks_for(n)).into_par_iter().for_each(|c| {
            self.fill(c, || cancel.is_cancelled());
        });
    }

    /// Claims chunk `c` and fills it unless `stop()` turns true first (the buffer is then
    /// given back, the chunk unclaimed again).
    fn fill(&self, c: usize, stop: impl Fn() -> bool) -> Fill {
        let chunk = &self.chunks[c];
        if chunk.done.get().is_some() {
            return Fill::Done;
        }
        // A lock held only to take or give back the buffer: contention means another
        // filler is claiming it (a poisoned lock cannot happen: nothing panics under it).
        let Some(mut buf) = chunk.spare.try_lock().ok().and_then(|mut s| s.take()) else {
            return if chunk.done.get().is_some() { Fill::Done } else { Fill::Held };
        };
        // Empty already (a new or recycled buffer, or one given back by a stopped filler):
        // every entry of the chunk is pushed below, none read before.
        buf.clear();
        for k in c * CHUNK..(c * CHUNK + CHUNK).min(self.len) {
            if stop() {
                buf.clear();
                *chunk.spare.lock().unwrap_or_else(|e| e.into_inner()) = Some(buf);
                return Fill::Stopped;
            }
            // The very time the loop evaluates (`get` requires t == t0 + k h).
            buf.push(self.map.at(self.t0 + k as f64 * self.h));
        }
        let finite = buf.iter().all(FlatReference::is_finite);
        // Only the claimant sets a chunk, so `set` cannot fail.
        let _ = chunk.done.set(Filled { refs: buf, finite });
        Fill::Filled
    }

    /// Fills the last unclaimed chunk above chunk `c` (below the hint `back`, which it
    /// lowers) and returns whether it found one: what the loop does instead of computing the
    /// entries of a chunk another filler holds.
    fn fill_last(&self, c: usize) -> bool {
        let mut j = self.back.load(Ordering::Relaxed);
        while j > c + 1 {
            j -= 1;
            // Chunks above j are claimed or done: the next search starts at j.
            self.back.fetch_min(j + 1, Ordering::Relaxed);
            if self.fill(j, || false) == Fill::Filled {
                return true;
            }
        }
        false
    }

    /// The grid index of `t` if `t` is a grid point (to 1e-9 of the spacing) below `len`.
    #[inline]
    fn index(&self, t: f64) -> Option<usize> {
        let x = (t - self.t0) / self.h;
        // round(x) for every x within 1e-9 of an integer k >= 0 (x + 0.5 is then exact to far
        // below 0.5 for any table length, and `as` truncates it to k), without libm's `round`;
        // any other x fails the test below with either choice of k (a NaN casts to 0, an x
        // below -0.5 to a negative k, which `as usize` makes huge, so out of the table). One
        // signed conversion each way (the unsigned ones take a dozen instructions), and the
        // integer k itself is the index: where `k as f64` is not exact (k > 2^53) k is out of
        // the table anyway.
        let ki = (x + 0.5) as i64;
        let k = ki as f64;
        // The grid point must be the very time the map would be evaluated at.
        ((x - k).abs() < 1e-9 && (ki as usize) < self.len && self.t0 + k * self.h == t).then_some(ki as usize)
    }

    /// The entry at grid index `k` if its chunk is done and finite.
    #[inline]
    fn entry(&self, k: usize) -> Option<&FlatReference> {
        let f = self.chunks[k / CHUNK].done.get()?;
        f.finite.then(|| &f.refs[k % CHUNK])
    }

    /// The tabulated reference at `t` if `t` is a grid point; an unclaimed chunk is filled
    /// first (by the caller: the run's loop fills what no helper has reached), and while
    /// another filler holds it, the caller fills the last unclaimed chunk of the run instead
    /// ([`ReferenceTable::fill_last`]; at most one per [`CHUNK`] grid points). `None` off the grid, while another
    /// filler still holds the chunk, or when the chunk has a non-finite entry.
    #[inline]
    pub fn get(&self, t: f64) -> Option<&FlatReference> {
        let k = self.index(t)?;
        match self.entry(k) {
            Some(r) => Some(r),
            None => {
                if self.fill(k / CHUNK, || false) == Fill::Held && k >= self.next_steal.load(Ordering::Relaxed) && self.fill_last(k / CHUNK)
                {
                    self.next_steal.store(k + CHUNK, Ordering::Relaxed);
                }
                self.entry(k)
            }
        }
    }

    /// `None` off the grid, else the entry at `t` (`None` while its chunk is not filled or has
    /// a non-finite entry).
    #[inline]
    pub fn on_grid(&self, t: f64) -> Option<Option<&FlatReference>> {
        self.index(t).map(|k| self.entry(k))
    }

    /// [`ReferenceTable::get`] without filling anything.
    #[inline]
    pub fn peek(&self, t: f64) -> Option<&FlatReference> {
        self.on_grid(t).flatten()
    }
}

impl Drop for ReferenceTable {
    /// The chunk buffers go to [`SPARE`] for the next table.
    fn drop(&mut self) {
        let chunks = std::mem::take(&mut self.chunks);
        recycle(
            &SPARE,
            chunks.into_iter().filter_map(|c| {
                let Chunk { spare, mut done } = c;
                done.take().map(|f| f.refs).or_else(|| spare.into_inner().unwrap_or_else(|e| e.into_inner()))
            }),
        );
    }
}

/// The states of a helper's job.
#[derive(Clone, Copy, PartialEq, Eq)]
enum JobState {
    Queued,
    Running,
    Finished,
}

/// A helper's job: the table, how far to fill it, the stop request and the job's state.
struct Job {
    table: Arc<ReferenceTable>,
    chunks: usize,
    stop: AtomicBool,
    state: Mutex<JobState>,
    finished: Condvar,
}

impl Job {
    fn run(&self) {
        {
            let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
            if *s != JobState::Queued {
                return; // stopped before it started
            }
            *s = JobState::Running;
        }
        let stop = || self.stop.load(Ordering::Relaxed);
        // A panicking map is left to the loop, which evaluates it on its own thread (the
        // chunk stays claimed, so the loop computes it on the fly and the panic surfaces there).
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            for c in 0..self.chunks {
                if stop() {
                    break;
                }
                self.table.fill(c, stop);
            }
        }));
        *self.state.lock().unwrap_or_else(|e| e.into_inner()) = JobState::Finished;
        self.finished.notify_all();
    }
}

/// A helper filling a table ahead of a run ([`super::Controller::prepare_ahead`]); dropping
/// it (at the end of the run, however it ends: done, diverged, cancelled) stops the helper
/// and waits for it to give up, which takes at most one map evaluation. Nothing runs on after
/// the drop. `Ahead::default()` holds no helper.
#[derive(Default)]
pub struct Ahead {
    job: Option<Arc<Job>>,
}

impl Ahead {
    /// Starts a helper on rayon's global pool filling the chunks of `table`'s first `n`
    /// grid points (call only from outside the pool: see [`super::Controller::prepare_ahead`]).
    pub fn spawn(table: Arc<ReferenceTable>, n: usize) -> Self {
        let chunks = table.chunks_for(n);
        // The loop may now fill chunks from the back of the run while the helper holds its,
        // from this run's start on (a table kept from an earlier run keeps no steal point).
        table.back.fetch_max(chunks, Ordering::Relaxed);
        table.next_steal.store(0, Ordering::Relaxed);
        let job =
            Arc::new(Job { table, chunks, stop: AtomicBool::new(false), state: Mutex::new(JobState::Queued), finished: Condvar::new() });
        let j = job.clone();
        rayon::spawn(move || j.run());
        Ahead { job: Some(job) }
    }

    /// Whether a helper was started.
    pub fn is_running(&self) -> bool {
        self.job.is_some()
    }
}

impl Drop for Ahead {
    fn drop(&mut self) {
        if let Some(job) = self.job.take() {
            job.stop.store(true, Ordering::Relaxed);
            let mut s = job.state.lock().unwrap_or_else(|e| e.into_inner());
            if *s == JobState::Queued {
                *s = JobState::Finished; // never started: it will return at once
            }
            while *s != JobState::Finished {
                s = job.finished.wait(s).unwrap_or_else(|e| e.into_inner());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! The lookup finds the entry libm's rounding finds; a run's results do not depend on who
    //! fills the table or when (a slow helper, a fast one, none, one thread, a table kept
    //! from an earlier run); a raised cancel flag stops the helper with the run.
    use super::*;
    use crate::cancel::NEVER;
    use crate::control::geometric::{GeometricController, PaperMap, Variant};
    use crate::control::{Controller, Gains};
    use crate::dynamics::hybrid::HybridState;
    use crate::params::Params;
    use crate::sim::{run_into, SimOptions, SimRecord};
    use crate::state::TautState;
    use crate::trajectory::{Circle, Hover, Trajectory};
    use nalgebra::Vector3;
    use std::sync::atomic::AtomicUsize;
    use std::thread::ThreadId;
    use std::time::{Duration, Instant};

    /// The index the table's lookup used to compute, with libm's `round` (the definition
    /// [`ReferenceTable::index`] must reproduce).
    fn index_by_round(tab: &ReferenceTable, t: f64) -> Option<usize> {
        let x = (t - tab.t0) / tab.h;
        let k = x.round();
        (k >= 0.0 && (x - k).abs() < 1e-9 && (k as usize) < tab.len && tab.t0 + k * tab.h == t).then_some(k as usize)
    }

    #[test]
    fn table_lookup_finds_the_entry_the_rounded_index_finds() {
        let p = Params::paper();
        let map: Arc<dyn ReferenceMap> = Arc::new(PaperMap { model: p, traj: Arc::new(Hover { point: Vector3::new(1.0, 2.0, 3.0) }) });
        for (t0, h, n) in [(0.0, 1e-3, 40_001), (-0.25, 5e-4, 1_000), (3.0, 0.01, 7)] {
            let tab = ReferenceTable::new(map.clone(), t0, h, n).unwrap();
            let mut times: Vec<f64> = vec![f64::NAN, f64::INFINITY, -f64::INFINITY, 1e300, -1e300, t0, t0 - h, t0 - 0.5 * h];
            for k in [0usize, 1, 2, 3, n / 2, n - 2, n - 1, n, n + 1, 1 << 40] {
                let tk = t0 + k as f64 * h;
                for d in [0.0, 1e-13, -1e-13, 1e-10, -1e-10, 0.25, 0.5, -0.5, 0.7] {
                    times.push(tk + d * h);
                }
                times.push(k as f64 * h); // off by the rounding of t0 + k h when t0 != 0
            }
            for t in times {
                assert_eq!(tab.index(t), index_by_round(&tab, t), "t = {t:e} (t0 = {t0}, h = {h}, n = {n})");
            }
            // Every grid point is found, at its own index, and its entry is the map's value there.
            for k in 0..n {
                let t = t0 + k as f64 * h;
                assert_eq!(tab.index(t), Some(k));
                assert_eq!(tab.peek(t).is_some(), tab.entry(k).is_some());
            }
            let t = t0 + (n - 1) as f64 * h;
            assert_eq!(format!("{:?}", tab.get(t).unwrap()), format!("{:?}", map.at(t)));
        }
    }

    #[test]
    fn the_loop_fills_the_last_unclaimed_chunk_when_its_own_is_held() {
        // A table of 5 chunks whose chunks 1 and 2 another filler holds (their buffers
        // taken, as a helper's claim does).
        let p = Params::paper();
        let map: Arc<dyn ReferenceMap> = Arc::new(PaperMap { model: p, traj: Arc::new(Circle::new(1.0, 0.3)) });
        let n = 4 * CHUNK + 10;
        let tab = ReferenceTable::new(map.clone(), 0.0, 1e-3, n).unwrap();
        let _held: Vec<_> = [1, 2].map(|c| tab.chunks[c].spare.lock().unwrap().take().unwrap()).into();
        let t = |k: usize| k as f64 * 1e-3;
        let done = |c: usize| tab.chunks[c].done.get().is_some();
        let states = || (0..5).map(done).collect::<Vec<_>>();
        // Without a helper started, the loop fills only the chunk it is at.
        assert!(tab.get(t(CHUNK)).is_none());
        assert_eq!(states(), [false; 5]);
        // What Ahead::spawn does. Then, at a held chunk: nothing to use yet, but the last
        // chunk is filled (with the map's own values), and no other.
        tab.back.fetch_max(tab.chunks_for(n), Ordering::Relaxed);
        assert!(tab.get(t(CHUNK + 3)).is_none());
        assert_eq!(states(), [false, false, false, false, true]);
        let k = 4 * CHUNK + 7;
        assert_eq!(format!("{:?}", tab.peek(t(k)).unwrap()), format!("{:?}", map.at(t(k))));
        // Within CHUNK grid points of that, no further chunk is taken from the back.
        assert!(tab.get(t(2 * CHUNK - 1)).is_none());
        assert_eq!(states(), [false, false, false, false, true]);
        // After them the next one down is (chunk 3), and then nothing is left above.
        assert!(tab.get(t(2 * CHUNK + 3)).is_none());
        assert_eq!(states(), [false, false, false, true, true]);
        assert!(tab.get(t(3 * CHUNK + 200)).is_some());
        assert!(tab.get(t(3 * CHUNK - 1)).is_none());
        assert_eq!(states(), [false, false, false, true, true]);
        // An unclaimed chunk the loop reaches it fills itself.
        assert!(tab.get(t(5)).is_some());
        assert_eq!(states(), [true, false, false, true, true]);
    }

    #[test]
    fn recycled_buffers_full_of_nan_give_the_same_bits() {
        // Buffers as stale as can be: full (len CHUNK, not even emptied) of NaN entries and of
        // finite entries of another trajectory. A table on them fills every entry with the
        // map's own value before anything reads it.
        let p = Params::paper();
        let map: Arc<dyn ReferenceMap> = Arc::new(PaperMap { model: p, traj: Arc::new(Circle::new(1.0, 0.3)) });
        let nan = map.at(f64::NAN);
        assert!(!nan.is_finite());
        let other = PaperMap { model: p, traj: Arc::new(Hover { point: Vector3::new(7.0, -3.0, 2.0) }) }.at(0.5);
        let garbage = |c: usize| vec![if c % 2 == 0 { nan } else { other }; CHUNK];
        let n = 3 * CHUNK + 17;
        let tab = ReferenceTable::with_buffers(map.clone(), 0.0, 1e-3, n, (0..4).map(garbage).collect()).unwrap();
        for k in 0..n {
            let t = k as f64 * 1e-3;
            let got = tab.get(t).unwrap_or_else(|| panic!("no entry at k = {k}"));
            assert_eq!(format!("{got:?}"), format!("{:?}", map.at(t)), "k = {k}");
        }
        assert!(tab.is_filled(n));
        // A whole run on a table whose buffers come from the process's spare list, seeded
        // with such garbage first (other tests may take some of it: the bits must not care
        // either way), equals a run with no table at all (one thread).
        SPARE.lock().unwrap().extend((0..200).map(garbage));
        let opts = SimOptions { duration: 0.5, ..Default::default() };
        let plain = timed(Duration::ZERO, Duration::ZERO, None);
        for hold in [false, true] {
            let (want, r) = crate::parallel::with_threads(Some(1), || run(&plain, &mut controller(&plain, hold), &opts, &NEVER)).unwrap();
            r.unwrap();
            let mut c = controller(&plain, hold);
            c.prepare(0.0, opts.dt, 500, &NEVER);
            assert!(run(&plain, &mut c, &opts, &NEVER).0 == want, "hold {hold}: a table on recycled buffers changed the run");
        }
    }

    #[test]
    fn the_spare_list_is_bounded_and_hands_out_empty_buffers_of_a_chunk() {
        let spare = Mutex::new(Vec::new());
        let p = Params::paper();
        let nan = PaperMap { model: p, traj: Arc::new(Circle::new(1.0, 0.3)) }.at(f64::NAN);
        // Given back: emptied, at most MAX_SPARE_CHUNKS kept, none of another capacity.
        recycle(&spare, (0..MAX_SPARE_CHUNKS + 5).map(|_| vec![nan; CHUNK]));
        recycle(&spare, std::iter::once(Vec::with_capacity(CHUNK + 1)));
        assert_eq!(spare.lock().unwrap().len(), MAX_SPARE_CHUNKS);
        let mut small = Mutex::new(Vec::new());
        recycle(&small, [Vec::with_capacity(CHUNK - 1), Vec::with_capacity(2 * CHUNK)].into_iter());
        assert!(small.get_mut().unwrap().is_empty());
        let ptrs: Vec<_> = spare.lock().unwrap().iter().map(|b| b.as_ptr()).collect();
        // Taken: the list's buffers first (the same memory), new ones when it runs out.
        let bufs = chunk_buffers(&spare, 3).unwrap();
        assert!(bufs.iter().all(|b| b.is_empty() && b.capacity() == CHUNK && ptrs.contains(&b.as_ptr())));
        assert_eq!(spare.lock().unwrap().len(), MAX_SPARE_CHUNKS - 3);
        let all = chunk_buffers(&spare, MAX_SPARE_CHUNKS + 2).unwrap();
        assert_eq!(all.len(), MAX_SPARE_CHUNKS + 2);
        assert!(all.iter().all(|b| b.is_empty() && b.capacity() == CHUNK));
        assert_eq!(all.iter().filter(|b| ptrs.contains(&b.as_ptr())).count(), MAX_SPARE_CHUNKS - 3);
        assert!(spare.lock().unwrap().is_empty());
    }

    /// The paper's map of a circle, made slow (a busy wait per evaluation) on the loop's
    /// thread or off it, counting the evaluations made off it, and raising `cancel` (if
    /// given) at its first evaluation at or after `cancel_at`.
    struct Timed {
        inner: PaperMap,
        loop_thread: Mutex<Option<ThreadId>>,
        slow_on_loop: Duration,
        slow_off_loop: Duration,
        off_loop: AtomicUsize,
        cancel: Option<(Arc<Cancel>, f64)>,
    }

    impl ReferenceMap for Timed {
        fn at(&self, t: f64) -> FlatReference {
            let on_loop = *self.loop_thread.lock().unwrap() == Some(std::thread::current().id());
            if !on_loop {
                self.off_loop.fetch_add(1, Ordering::Relaxed);
            }
            let wait = if on_loop { self.slow_on_loop } else { self.slow_off_loop };
            let start = Instant::now();
            while start.elapsed() < wait {
                std::hint::spin_loop();
            }
            if let Some((c, at)) = &self.cancel {
                if t >= *at {
                    c.cancel();
                }
            }
            self.inner.at(t)
        }
    }

    fn timed(slow_on_loop: Duration, slow_off_loop: Duration, cancel: Option<(Arc<Cancel>, f64)>) -> Arc<Timed> {
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(1.0, 0.3));
        Arc::new(Timed {
            inner: PaperMap { model: Params::paper(), traj },
            loop_thread: Mutex::new(None),
            slow_on_loop,
            slow_off_loop,
            off_loop: AtomicUsize::new(0),
            cancel,
        })
    }

    fn controller(map: &Arc<Timed>, hold: bool) -> GeometricController {
        let traj = map.inner.traj.clone();
        let mut c = GeometricController::with_map(Params::paper(), traj, map.clone(), Gains::default(), Variant::Paper).unwrap();
        c.set_hold_compensation(hold);
        c
    }

    /// Runs `c` on the calling thread (marked as the loop's) and returns the record's text
    /// (`{:?}` prints every f64 exactly: equal texts are equal bits).
    fn run(map: &Timed, c: &mut GeometricController, opts: &SimOptions, cancel: &Cancel) -> (String, crate::error::Result<()>) {
        *map.loop_thread.lock().unwrap() = Some(std::thread::current().id());
        let mut rec = SimRecord::default();
        let r = run_into(&Params::paper(), c, &HybridState::Taut(TautState::paper_initial()), opts, cancel, &mut rec);
        (format!("{rec:?}"), r)
    }

    #[test]
    fn a_run_is_the_same_bits_whoever_fills_the_table_and_when() {
        let opts = SimOptions { duration: 2.0, ..Default::default() };
        let us = Duration::from_micros(1);
        for hold in [false, true] {
            // Reference: one thread (a pool of 1, whose worker holds no helper and builds no
            // table: every sample evaluates the map on the fly), and it spawns nothing.
            let map = timed(Duration::ZERO, Duration::ZERO, None);
            let (want, r) = crate::parallel::with_threads(Some(1), || run(&map, &mut controller(&map, hold), &opts, &NEVER)).unwrap();
            r.unwrap();
            assert_eq!(map.off_loop.load(Ordering::Relaxed), 0, "threads=1 evaluated the map off the loop's thread");
            // A pool of 2: the same (the runs of a pool hold no helper either).
            let (got, _) = crate::parallel::with_threads(Some(2), || run(&map, &mut controller(&map, hold), &opts, &NEVER)).unwrap();
            assert!(got == want, "hold {hold}: a pool of 2 threads changed the run");
            for (name, on_loop, off_loop) in [
                ("slow helper", Duration::ZERO, 20 * us),
                ("fast helper", 20 * us, Duration::ZERO),
                ("even", Duration::ZERO, Duration::ZERO),
            ] {
                let map = timed(on_loop, off_loop, None);
                let mut c = controller(&map, hold);
                let (got, r) = run(&map, &mut c, &opts, &NEVER);
                r.unwrap();
                assert!(got == want, "hold {hold}, {name}: the run changed ({} maps off the loop)", map.off_loop.load(Ordering::Relaxed));
                // The table kept in the controller (complete now, or partly filled) gives the
                // same run again; so does one filled completely beforehand.
                let (again, _) = run(&map, &mut c, &opts, &NEVER);
                assert!(again == want, "hold {hold}, {name}: the kept table changed the run");
                let mut full = controller(&map, hold);
                full.prepare(0.0, opts.dt, 2000, &NEVER);
                assert!(full.table().unwrap().is_filled(2001 + 2001 * usize::from(hold)));
                assert!(run(&map, &mut full, &opts, &NEVER).0 == want, "hold {hold}, {name}: a full table changed the run");
            }
        }
    }

    #[test]
    fn a_raised_cancel_flag_stops_the_helper_with_the_run() {
        // A helper slow enough to need 40 001 × 50 µs = 2 s for the table; the map raises the
        // flag at its first evaluation at t >= 0.5 s (the loop's, when it fills a chunk from the
        // back); the loop sees it within POLL_EVERY steps (a few ms: its own maps are fast,
        // and it fills at most one chunk from the back per CHUNK steps) and returns. The helper must then have stopped: no evaluation after the
        // return, and the table left incomplete.
        let cancel = Arc::new(Cancel::new());
        let map = timed(Duration::ZERO, Duration::from_micros(50), Some((cancel.clone(), 0.5)));
        let mut c = controller(&map, false);
        let opts = SimOptions { duration: 40.0, ..Default::default() };
        let (_, r) = run(&map, &mut c, &opts, &cancel);
        assert!(matches!(r, Err(crate::error::Error::Interrupted { .. })), "{r:?}");
        let after = map.off_loop.load(Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(30));
        assert_eq!(map.off_loop.load(Ordering::Relaxed), after, "the helper went on after the run returned");
        assert!(!c.table().unwrap().is_filled(40_001), "the helper filled the whole table");
        // The partial table is a valid cache: a new run completes with the bits of a fresh one.
        let map2 = timed(Duration::ZERO, Duration::ZERO, None);
        let short = SimOptions { duration: 1.0, ..Default::default() };
        let (want, _) = run(&map2, &mut controller(&map2, false), &short, &NEVER);
        let (got, r) = run(&map2, &mut c, &short, &NEVER);
        r.unwrap();
        assert!(got == want, "a table left by a cancelled run changed a later run");
    }
}

//! What limits the 1 → 2 thread scaling (issue 15 goal 6), separated into its causes; run
//! it on an idle machine: `cargo run --release --example scaling_probe` (under a minute; prints
//! one line per row, each a ratio of medians measured interleaved in this one process).
//!
//! * `cpu`: the same private work (one batch stepped serially, no memory shared) on 1 and
//!   on 2 plain OS threads, no pool: the machine's own scaling, for the lane kernel (AVX2)
//!   and one system at a time (scalar). Two vCPUs that are SMT siblings of one physical
//!   core show well under 2x for the lane kernel, whose 1-thread run already keeps the
//!   core's vector units busy, and nearer 2x for the scalar path.
//! * `pool`: `batch::step_many_params_lanes` at N on a 1- and a 2-thread pool, called from
//!   the pool (as the criterion rows `batch_step_N/*_threads_k`) and from outside it (as
//!   Python's `Batch.step`: a hand-off to the pool and back per call).
//! * `handoff`: one empty call through `with_threads(Some(k))` from outside the pool: the
//!   fixed cost of a call that Python pays and criterion's rows do not.
//! * `halves`: the same call at N on the 2-thread pool from inside, cut into 2 static halves
//!   (one `rayon::join`, each half serial) vs the batch's own cutting into tasks (16 per
//!   thread, stolen one by one): what the tasks cost next to the machine's own scaling.
//! * `member`: the calling thread as one of the pool's two threads (rayon's
//!   `use_current_thread`, on a fresh thread): serial on the caller vs that pool, at N. What
//!   a pool that the caller joins would give Python's calls (no hand-off, the caller works).
//! * `in place`: what Python's `Batch.step` runs natively, `parallel::run_batch` of
//!   `batch::step_in_place_with` from outside the pool: threads=1 (on the caller, no pool)
//!   -> threads=2 (the caller and the team's helper, `parallel::team`), the same 2 threads
//!   as a hand-off to the rayon pool (the path before the team), and on one thread its cost
//!   next to `step_many` (the copy of each chunk).
//! * `team`: `step_many` at N from outside any pool through `run_batch(Some(k))`, 1 -> 2
//!   threads on the team, next to the pool from outside; and `handoff, team`: an empty
//!   parallel loop (2 chunks) through the team and through the pool, both from outside.
//! * `layout`: 2 plain threads stepping alternating chunks of 16 rows of one shared batch
//!   (the team's cutting, output lines next to each other at the chunk edges) vs each its own
//!   private batch: whether memory layout (false sharing at chunk edges, the output writes)
//!   rather than the pool limits the 2-thread row.
use offsetquad::batch::{step_in_place_with, step_many_params_kernel, with_threads, Inputs};
use offsetquad::cancel::NEVER;
use offsetquad::lanes::Kernel;
use offsetquad::parallel::{for_chunks, run_batch};
use offsetquad::test_support::bench_states as states;
use offsetquad::{Params, STATE_DIM};
use std::time::Instant;

/// One call: N systems stepped from `x` into `out`.
fn step(x: &[f64], out: &mut [f64], kernel: Option<Kernel>, parallel: bool) {
    let (p, thrust, moment) = ([Params::paper()], [5.7], [1e-3, -2e-3, 0.0]);
    step_many_params_kernel(&p, x, Inputs { thrust: &thrust, moment: &moment }, 1e-3, out, parallel, kernel, &NEVER).unwrap();
}

/// Seconds of `f`, the median of `reps` runs.
fn median(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

/// Medians of the named cases, measured in `rounds` interleaved rounds (the median of each
/// case over the rounds), so that a change of the machine's load hits every case alike.
fn interleaved(rounds: usize, cases: &mut [(&str, &mut dyn FnMut() -> f64)]) -> Vec<f64> {
    let mut all = vec![Vec::new(); cases.len()];
    for _ in 0..rounds {
        for (k, (_, f)) in cases.iter_mut().enumerate() {
            all[k].push(f());
        }
    }
    all.into_iter()
        .map(|mut v| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect()
}

fn main() {
    let rounds = 15;
    // cpu: 1 thread doing the work once vs 2 threads each doing it once (private buffers).
    for (name, kernel, n) in [("lanes", Some(Kernel::Auto), 1000usize), ("scalar", None, 1000), ("lanes", Some(Kernel::Auto), 10_000)] {
        let work = move || {
            let (x, mut out) = (states(n), vec![0.0; n * STATE_DIM]);
            median(5, || {
                for _ in 0..20 {
                    step(&x, &mut out, kernel, false);
                }
            })
        };
        // Each thread times its own repetitions; with two, both run at once.
        let mut one = || std::thread::scope(|s| s.spawn(work).join().unwrap());
        let mut two = || {
            std::thread::scope(|s| {
                let (a, b) = (s.spawn(work), s.spawn(work));
                a.join().unwrap().max(b.join().unwrap())
            })
        };
        let m = interleaved(rounds, &mut [("1", &mut one), ("2", &mut two)]);
        println!(
            "cpu {name:6}: 1 thread {:.3} ms per 20 steps of N = {n:5}; 2 threads, each as much: x{:.2}",
            m[0] * 1e3,
            2.0 * m[0] / m[1]
        );
    }
    // pool: from inside (criterion) and from outside (Python) a k-thread pool.
    for n in [1000usize, 10_000] {
        let x = states(n);
        let mut out = vec![0.0; n * STATE_DIM];
        let mut row = |k: usize, inside: bool| {
            let reps = (2_000_000 / n).max(20);
            if inside {
                with_threads(Some(k), || median(reps, || step(&x, &mut out, Some(Kernel::Auto), true))).unwrap()
            } else {
                median(reps, || with_threads(Some(k), || step(&x, &mut out, Some(Kernel::Auto), true)).unwrap())
            }
        };
        let (mut a, mut b, mut c, mut d) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..rounds {
            a += row(1, true);
            b += row(2, true);
            c += row(1, false);
            d += row(2, false);
        }
        println!("pool N = {n:5}: from inside the pool 1 -> 2 threads x{:.2}; from outside (each call handed over) x{:.2}", a / b, c / d);
    }
    // halves: the batch's tasks vs 2 static halves, on the 2-thread pool from inside.
    for n in [1000usize, 10_000] {
        let x = states(n);
        let mut out = vec![0.0; n * STATE_DIM];
        let reps = (2_000_000 / n).max(20);
        let half = n.div_ceil(8) * 4 * STATE_DIM;
        let (mut tasks, mut halves) = (0.0, 0.0);
        for _ in 0..rounds {
            tasks += with_threads(Some(2), || median(reps, || step(&x, &mut out, Some(Kernel::Auto), true))).unwrap();
            halves += with_threads(Some(2), || {
                median(reps, || {
                    let ((xa, xb), (oa, ob)) = (x.split_at(half), out.split_at_mut(half));
                    rayon::join(|| step(xa, oa, Some(Kernel::Auto), false), || step(xb, ob, Some(Kernel::Auto), false));
                })
            })
            .unwrap();
        }
        println!("halves N = {n:5}: 2-thread pool, the batch's tasks -> 2 static halves: x{:.2}", tasks / halves);
    }
    // handoff: an empty call through a k-thread pool (None: the global one), from outside it.
    for k in [Some(1usize), Some(2), None] {
        let t = median(2001, || with_threads(k, || std::hint::black_box(0)).map(drop).unwrap());
        println!("handoff, threads = {k:?}: {:.2} us per call", t * 1e6);
    }
    // handoff, team: an empty parallel loop of 2 chunks, through the team and the pool.
    fn empty(team: bool) {
        let mut two = [0u8; 2];
        let mut lp = || {
            for_chunks(&mut two, 1, |_, c| {
                c[0] = std::hint::black_box(1);
                Ok(())
            })
            .unwrap()
        };
        if team {
            run_batch(Some(2), true, |_| lp()).unwrap()
        } else {
            with_threads(Some(2), lp).unwrap()
        }
    }
    let m = interleaved(rounds, &mut [("team", &mut || median(201, || empty(true))), ("pool", &mut || median(201, || empty(false)))]);
    println!(
        "handoff, team: an empty 2-chunk loop on 2 threads from outside: team {:.2} us, pool {:.2} us per call",
        m[0] * 1e6,
        m[1] * 1e6
    );
    // team: step_many from outside, 1 -> 2 threads on the team, and the pool from outside.
    for n in [1000usize, 10_000] {
        let x = states(n);
        let mut out = vec![0.0; n * STATE_DIM];
        let reps = (2_000_000 / n).max(20);
        let mut row = |k: usize, team: bool| {
            let mut call = || step(&x, &mut out, Some(Kernel::Auto), k > 1);
            if team {
                median(reps, || run_batch(Some(k), true, |_| call()).unwrap())
            } else {
                median(reps, || with_threads(Some(k), &mut call).unwrap())
            }
        };
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for _ in 0..rounds {
            a += row(1, true);
            b += row(2, true);
            c += row(2, false);
        }
        println!("team N = {n:5}: from outside, 1 -> 2 threads on the team x{:.2}; 2 threads, pool -> team x{:.2}", a / b, c / b);
    }
    // layout: 2 plain threads on alternating 16-row chunks of one batch vs private batches.
    for n in [1000usize, 10_000] {
        let rows = 16 * STATE_DIM;
        let x = states(n);
        let mut shared_out = vec![0.0; n * STATE_DIM];
        let reps = (2_000_000 / n).max(20);
        let mut shared = || {
            let (x, out) = (&x, &mut shared_out);
            median(reps, || {
                let mut halves: [Vec<(usize, &mut [f64])>; 2] = [Vec::new(), Vec::new()];
                for (c, chunk) in out.chunks_mut(rows).enumerate() {
                    halves[c % 2].push((c, chunk));
                }
                std::thread::scope(|s| {
                    for h in halves {
                        s.spawn(move || {
                            for (c, chunk) in h {
                                let len = chunk.len();
                                step(&x[c * rows..][..len], chunk, Some(Kernel::Auto), false);
                            }
                        });
                    }
                });
            })
        };
        let half = n.div_ceil(2);
        let mut private = || {
            let x = &x;
            median(reps, || {
                std::thread::scope(|s| {
                    for _ in 0..2 {
                        s.spawn(move || {
                            let mut out = vec![0.0; half * STATE_DIM];
                            step(&x[..half * STATE_DIM], &mut out, Some(Kernel::Auto), false);
                        });
                    }
                });
            })
        };
        let m = interleaved(rounds, &mut [("shared", &mut shared), ("private", &mut private)]);
        println!(
            "layout N = {n:5}: 2 plain threads, private halves -> alternating 16-row chunks of one batch x{:.2} (1.00: no layout cost)",
            m[1] / m[0]
        );
    }
    // in place: Batch.step's native call, from outside the pool, as Python makes it.
    for n in [1000usize, 10_000] {
        let (x, mut next, mut out) = (states(n), vec![0.0; n * STATE_DIM], vec![0.0; n * STATE_DIM]);
        let (p, thrust, moment) = ([Params::paper()], [5.7], [1e-3, -2e-3, 0.0]);
        let u = Inputs { thrust: &thrust, moment: &moment };
        let reps = (2_000_000 / n).max(20);
        let mut y = x.clone();
        let mut in_place = |k: usize, pool: bool| {
            // Each call steps from the same states (reset first), by the same dt as `step`.
            median(reps, || {
                y.copy_from_slice(&x);
                let mut call = |par| step_in_place_with(&p, &mut y, &mut next, u, 1e-3, par, &NEVER).unwrap();
                match pool {
                    true => with_threads(Some(k), || call(true)).unwrap(),
                    false => run_batch(Some(k), true, call).unwrap(),
                }
            })
        };
        let (mut a, mut b, mut c, mut d) = (0.0, 0.0, 0.0, 0.0);
        let mut y2 = x.clone();
        for _ in 0..rounds {
            a += in_place(1, false);
            b += in_place(2, false);
            d += in_place(2, true);
            c += median(reps, || {
                y2.copy_from_slice(&x);
                step(std::hint::black_box(&y2), &mut out, Some(Kernel::Auto), false);
            });
        }
        println!(
            "in place N = {n:5}: threads 1 (on the caller) -> 2 (the team) x{:.2}, -> 2 (pool, from outside) x{:.2}; on 1 thread, step_many (+ the same reset) -> in place x{:.2}",
            a / b,
            a / d,
            c / a
        );
    }
    // member: a fresh thread builds a 2-thread pool that it belongs to (it can belong to one
    // pool only, hence not the main thread, which used the pools above).
    for n in [1000usize, 10_000] {
        let (serial, pooled) = std::thread::spawn(move || {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(2).use_current_thread().build().unwrap();
            let (x, mut out) = (states(n), vec![0.0; n * STATE_DIM]);
            let reps = (2_000_000 / n).max(20);
            let (mut a, mut b) = (0.0, 0.0);
            for _ in 0..rounds {
                a += median(reps, || step(&x, &mut out, Some(Kernel::Auto), false));
                b += median(reps, || pool.install(|| step(&x, &mut out, Some(Kernel::Auto), true)));
            }
            (a, b)
        })
        .join()
        .unwrap();
        println!("member N = {n:5}: serial on the caller -> a 2-thread pool the caller is part of: x{:.2}", serial / pooled);
    }
}

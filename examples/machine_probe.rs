//! The machine's own 1 → 2 thread scaling at the time of a benchmark run (issue 15, goal 6):
//! `cargo run --release --example machine_probe` (about a second) prints one JSON line.
//!
//! Two workloads, each run alone on one thread and then on two plain OS threads at once
//! (each thread the same work, on its own data: no pool, no team, nothing shared), in
//! `ROUNDS` interleaved rounds; a round's ratio is `2 t₁ / t₂` (2.0: the two vCPUs do twice
//! the work of one in the same time):
//!
//! * `fp`: independent multiply-add chains in registers (no memory traffic): the cores'
//!   arithmetic throughput alone. Two vCPUs that the host runs as SMT siblings of one
//!   physical core, or shares with another guest, show well under 2.
//! * `lanes`: this crate's lane kernel stepping a private batch of N = 1000 (the batch rows'
//!   work without their threads).
//! * `fresh_writes`: 48 MiB of fresh memory written once per thread (a recorded run's
//!   output: page faults, the kernel's zeroing, the writes), bound by the memory's bandwidth,
//!   which the two vCPUs share.
//!
//! And `handover_ns`: the time to hand a cache line from one thread to the other (half a
//! round trip of a ping-pong on one atomic).
//!
//! On a 2-vCPU VM the host's placement changes over minutes: on the same VM, with nothing
//! else running in it, this gave near 2 in one hour and well under in the next. `benches/compare.py` runs it around its rows and stores what it printed, so that a
//! thread-scaling row can be read next to what the machine itself gave at the time.
use offsetquad::batch::{step_many_params_kernel, Inputs};
use offsetquad::cancel::NEVER;
use offsetquad::lanes::Kernel;
use offsetquad::test_support::bench_states as states;
use offsetquad::{Params, STATE_DIM};
use std::hint::black_box;
use std::time::Instant;

const ROUNDS: usize = 9;

/// 16 independent chains `x ← x a + b` (a multiply and an add each, no FMA: Rust does not
/// contract), `n` times: throughput-bound on the floating-point units, nothing in memory.
fn fp(n: usize) -> f64 {
    let (a, b) = (black_box(0.999_999_9), black_box(1e-7));
    let mut x = [0.0f64; 16];
    for (i, v) in x.iter_mut().enumerate() {
        *v = i as f64;
    }
    for _ in 0..n {
        for v in x.iter_mut() {
            *v = *v * a + b;
        }
        x = black_box(x);
    }
    x.iter().sum()
}

/// 100 lane-kernel steps of a private batch of 1000 systems.
fn lanes() -> f64 {
    let (x, mut out) = (states(1000), vec![0.0; 1000 * STATE_DIM]);
    let (p, thrust, moment) = ([Params::paper()], [5.7], [1e-3, -2e-3, 0.0]);
    for _ in 0..100 {
        let u = Inputs { thrust: &thrust, moment: &moment };
        step_many_params_kernel(&p, black_box(&x), u, 1e-3, &mut out, false, Some(Kernel::Auto), &NEVER).unwrap();
    }
    out[0]
}

/// 48 MiB of fresh memory written once, in order (as `simulate_many` writes a run's record
/// into its stacked output: zeroed pages, advised huge, touched first by the writer): the
/// page faults, the kernel's zeroing and the writes, all bound by the memory's bandwidth.
/// Above glibc's largest mmap threshold (32 MiB), so every round gets fresh pages, not
/// memory a previous round freed.
fn fresh_writes() -> f64 {
    let n = 6 << 20;
    let mut v = vec![0.0f64; n];
    offsetquad::alloc::advise_huge(&mut v);
    for (i, x) in v.iter_mut().enumerate() {
        *x = i as f64;
    }
    black_box(&v)[n / 2]
}

/// Seconds of `work` on one thread, and on two at once (the slower's).
fn one_and_two(work: fn() -> f64) -> (f64, f64) {
    let timed = move || {
        let t0 = Instant::now();
        black_box(work());
        t0.elapsed().as_secs_f64()
    };
    let one = std::thread::scope(|s| s.spawn(timed).join().unwrap());
    let two = std::thread::scope(|s| {
        let (a, b) = (s.spawn(timed), s.spawn(timed));
        a.join().unwrap().max(b.join().unwrap())
    });
    (one, two)
}

/// Nanoseconds of one hand-over of a cache line between the two threads (half a round trip
/// of a ping-pong on one atomic): what data written by one core and read by the other
/// costs per line (near 2x more between two L3s of the host than within one).
fn ping_pong(trips: u64) -> f64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    let flag = AtomicU64::new(0);
    let t0 = Instant::now();
    std::thread::scope(|s| {
        s.spawn(|| {
            for k in 0..trips {
                while flag.load(Ordering::Acquire) != 2 * k + 1 {
                    std::hint::spin_loop();
                }
                flag.store(2 * k + 2, Ordering::Release);
            }
        });
        for k in 0..trips {
            flag.store(2 * k + 1, Ordering::Release);
            while flag.load(Ordering::Acquire) != 2 * k + 2 {
                std::hint::spin_loop();
            }
        }
    });
    t0.elapsed().as_secs_f64() / (2 * trips) as f64 * 1e9
}

/// `{"median": .., "min": .., "max": ..}` of the rounds' ratios.
fn summary(mut r: Vec<f64>) -> String {
    r.sort_by(f64::total_cmp);
    format!("{{\"median\": {:.3}, \"min\": {:.3}, \"max\": {:.3}}}", r[r.len() / 2], r[0], r[r.len() - 1])
}

fn main() {
    let (mut f, mut l, mut h, mut w) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    black_box(lanes()); // the lazy initialisations (kernel choice) out of the first round
    for _ in 0..ROUNDS {
        let (a, b) = one_and_two(|| fp(8_000_000));
        f.push(2.0 * a / b);
        let (a, b) = one_and_two(lanes);
        l.push(2.0 * a / b);
        h.push(ping_pong(20_000));
        let (a, b) = one_and_two(fresh_writes);
        w.push(2.0 * a / b);
    }
    println!(
        "{{\"fp\": {}, \"lanes\": {}, \"fresh_writes\": {}, \"handover_ns\": {}, \"rounds\": {ROUNDS}}}",
        summary(f),
        summary(l),
        summary(w),
        summary(h)
    );
}

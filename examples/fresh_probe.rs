//! Where a fresh 40 s paper run's time goes (issue 15, goal 3): runs, interleaved in one
//! process, a fresh controller (table filled during the run), the same controller again
//! (table reused) and a fresh controller whose map counts its evaluations on and off the
//! loop's thread; prints medians, their ratio, the minor page faults per run and the map
//! counts. `cargo run --release --example fresh_probe -- [ROUNDS]`. Timings on a loaded
//! machine mean little: read the ratios and the counts.
use offsetquad::control::geometric::{PaperMap, ReferenceMap, Variant};
use offsetquad::control::{Controller, Gains, GeometricController};
use offsetquad::flatness::FlatReference;
use offsetquad::sim::{simulate, SimOptions};
use offsetquad::trajectory::{Circle, Trajectory};
use offsetquad::{Params, TautState};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::ThreadId;
use std::time::Instant;

/// The paper's map, counting evaluations on the loop's thread and off it.
struct Counted {
    inner: PaperMap,
    loop_thread: Mutex<Option<ThreadId>>,
    on: AtomicUsize,
    off: AtomicUsize,
}

impl ReferenceMap for Counted {
    fn at(&self, t: f64) -> FlatReference {
        let on = *self.loop_thread.lock().unwrap() == Some(std::thread::current().id());
        (if on { &self.on } else { &self.off }).fetch_add(1, Ordering::Relaxed);
        self.inner.at(t)
    }
}

/// Minor page faults of this process so far (Linux; 0 elsewhere).
fn minflt() -> u64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Field 10 (minflt), counted after the command name's closing parenthesis.
    s.rsplit(')').next().and_then(|r| r.split_whitespace().nth(7)).and_then(|v| v.parse().ok()).unwrap_or(0)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let rounds: usize = std::env::args().nth(1).map_or(15, |a| a.parse().expect("ROUNDS: an integer"));
    let p = Params::paper();
    let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
    let x0 = TautState::paper_initial();
    let opts = SimOptions::default();
    let proto = GeometricController::paper(p, traj.clone(), Gains::default()).unwrap();
    rayon::broadcast(|_| ()); // the pool exists and its threads have run once
    let (mut fresh, mut reused, mut faults_fresh, mut faults_reused) = (vec![], vec![], vec![], vec![]);
    let mut counts = vec![];
    for r in 0..rounds {
        let mut c = proto.clone();
        let (f0, t0) = (minflt(), Instant::now());
        let n = simulate(&p, &mut c, &x0, &opts).unwrap().len();
        let (dt, df) = (t0.elapsed().as_secs_f64(), minflt() - f0);
        c.reset();
        let (f1, t1) = (minflt(), Instant::now());
        let n2 = simulate(&p, &mut c, &x0, &opts).unwrap().len();
        let (dt2, df2) = (t1.elapsed().as_secs_f64(), minflt() - f1);
        assert_eq!(n, n2);
        if r == 0 {
            println!("first round (a new process): fresh {:.1} ms, {df} faults; reused {:.1} ms, {df2} faults", dt * 1e3, dt2 * 1e3);
        }
        fresh.push(dt);
        reused.push(dt2);
        faults_fresh.push(df as f64);
        faults_reused.push(df2 as f64);
        let map = Arc::new(Counted {
            inner: PaperMap { model: p, traj: traj.clone() },
            loop_thread: Mutex::new(None),
            on: 0.into(),
            off: 0.into(),
        });
        *map.loop_thread.lock().unwrap() = Some(std::thread::current().id());
        let mut cc = GeometricController::with_map(p, traj.clone(), map.clone(), Gains::default(), Variant::Paper).unwrap();
        simulate(&p, &mut cc, &x0, &opts).unwrap();
        counts.push((map.on.load(Ordering::Relaxed), map.off.load(Ordering::Relaxed)));
    }
    let (f, u) = (median(&mut fresh), median(&mut reused));
    println!("median of {rounds}: fresh {:.2} ms, reused {:.2} ms, fresh/reused {:.3}", f * 1e3, u * 1e3, f / u);
    println!("minor faults per run (median): fresh {}, reused {}", median(&mut faults_fresh), median(&mut faults_reused));
    let grid = opts.steps().unwrap() + 1;
    for (on, off) in counts.iter().take(5) {
        println!(
            "maps: {on} on the loop's thread, {off} by the helper ({} grid points; loop's beyond its share {})",
            grid,
            (on + off) as i64 - grid as i64
        );
    }
}

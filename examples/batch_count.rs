//! Steps a batch of N systems a few times, scalar or on lanes of 4, for instruction counts
//! that do not depend on the machine's load (the Criterion timings of `benches/batch.rs` do):
//! `valgrind --tool=callgrind target/release/examples/batch_count 10000 10 lanes`
//! (arguments: N, steps, `lanes` (the AVX2 kernel where the CPU has it), `portable` (the
//! portable kernel) or `scalar`). Prints a checksum of the final states (the same in every
//! mode). Per system-step: (count at 4 steps − count at 2 steps) / (2 N).
use offsetquad::batch::{step_many_params_kernel, Inputs};
use offsetquad::cancel::NEVER;
use offsetquad::lanes::Kernel;
use offsetquad::Params;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(10_000, |a| a.parse().expect("N"));
    let steps: usize = args.get(2).map_or(10, |a| a.parse().expect("steps"));
    let kernel = match args.get(3).map_or("lanes", |a| a.as_str()) {
        "lanes" => Some(Kernel::Auto),
        "portable" => Some(Kernel::Portable),
        "scalar" => None,
        other => panic!("mode {other:?}: expected lanes, portable or scalar"),
    };
    let mut x = offsetquad::test_support::bench_states(n);
    let thrust: Vec<f64> = (0..n).map(|i| 5.7 + 1e-5 * i as f64).collect();
    let moment = [1e-3, -2e-3, 0.0];
    let mut next = vec![0.0; x.len()];
    let params = [Params::paper()];
    for _ in 0..steps {
        let u = Inputs { thrust: &thrust, moment: &moment };
        step_many_params_kernel(&params, &x, u, 1e-3, &mut next, false, kernel, &NEVER).unwrap();
        std::mem::swap(&mut x, &mut next);
    }
    println!("{}", x.iter().sum::<f64>());
}

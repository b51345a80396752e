//! A libFuzzer-free, stable-toolchain driver of the fuzz body in `fuzz/body.rs` (the same
//! function the `cargo fuzz` target `dynamics` runs): random byte strings from a seeded
//! RNG, so every run is reproducible. Nothing may panic and every `Ok` must be finite.
//!
//! `OFFSETQUAD_FUZZ_ITERS` sets the number of inputs (default 20 000, ~2 s in release);
//! `OFFSETQUAD_FUZZ_SEED` the seed (default 8). A failing input is printed in hex; replay
//! it with `cargo fuzz run dynamics <file>` after `xxd -r -p`.

#[path = "../fuzz/body.rs"]
mod body;

use rand::{rngs::StdRng, Rng, SeedableRng};
use std::panic::{catch_unwind, AssertUnwindSafe};

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// `OFFSETQUAD_FUZZ_REPLAY=file.hex cargo test --release --test fuzz_stable replay -- --nocapture`
/// runs one printed failing input again; without the variable it replays the committed
/// input `tests/data/fuzz_replay.hex` (so the replay path itself is always exercised).
#[test]
fn replay() {
    let path = std::env::var_os("OFFSETQUAD_FUZZ_REPLAY")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz_replay.hex"));
    let text = std::fs::read_to_string(&path).expect("a hex file");
    let text: String = text.chars().filter(|c| c.is_ascii_hexdigit()).collect();
    let data: Vec<u8> = (0..text.len() / 2).map(|i| u8::from_str_radix(&text[2 * i..2 * i + 2], 16).unwrap()).collect();
    assert!(data.len() >= 100, "{}: expected a hex input of at least 100 bytes", path.display());
    body::run(&data);
}

#[test]
fn the_fuzz_body_never_panics_on_random_bytes() {
    let iters = env_u64("OFFSETQUAD_FUZZ_ITERS", 20_000);
    let seed = env_u64("OFFSETQUAD_FUZZ_SEED", 8);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut prev: Vec<u8> = Vec::new();
    let start = std::time::Instant::now();
    for i in 0..iters {
        // Fresh random inputs, and mutations of the previous one (a cheap stand-in for
        // coverage guidance: small byte changes explore near a reached path).
        let len = rng.random_range(0..1200);
        let data: Vec<u8> = if i % 2 == 1 && !prev.is_empty() {
            let mut d = prev.clone();
            for _ in 0..rng.random_range(1..8) {
                let k = rng.random_range(0..d.len());
                d[k] = rng.random();
            }
            d
        } else {
            (0..len).map(|_| rng.random()).collect()
        };
        let result = catch_unwind(AssertUnwindSafe(|| body::run(&data)));
        if result.is_err() {
            let hex: String = data.iter().map(|b| format!("{b:02x}")).collect();
            panic!("fuzz input {i} (seed {seed}) panicked; input bytes (hex):\n{hex}");
        }
        prev = data;
    }
    eprintln!("fuzz_stable: {iters} inputs, seed {seed}, 0 panics, {:.2} s", start.elapsed().as_secs_f64());
}

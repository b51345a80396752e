//! `cargo fuzz run dynamics`: arbitrary bytes, read as f64s, fed to the checked batch
//! entry points, `advance`, the controllers and `simulate` (see `../body.rs`, shared with
//! the stable driver `tests/fuzz_stable.rs`). Nothing may panic; every `Ok` is finite.
#![no_main]

#[path = "../body.rs"]
mod body;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    body::run(data);
});

//! Fuzz target `weights`: see `harness::weights` in `crates/lifebuoy-darknet/tests/hostile/harness.rs`.
#![no_main]

#[path = "../../crates/lifebuoy-darknet/tests/hostile/harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::weights(data));

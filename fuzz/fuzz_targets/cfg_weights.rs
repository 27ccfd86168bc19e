//! Fuzz target `cfg_weights`: see `harness::cfg_weights` in `crates/lifebuoy-core/tests/hostile/harness.rs`.
#![no_main]

#[path = "../../crates/lifebuoy-core/tests/hostile/harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::cfg_weights(data));

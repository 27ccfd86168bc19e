//! Fuzz target `cfg_forward`: see `harness::cfg_forward` in `crates/lifebuoy-core/tests/hostile/harness.rs`.
#![no_main]

#[path = "../../crates/lifebuoy-core/tests/hostile/harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::cfg_forward(data));

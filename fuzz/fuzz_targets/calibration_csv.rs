//! Fuzz target `calibration_csv`: see `crates/lifebuoy-ranging/tests/hostile/harness.rs`.
#![no_main]

#[path = "../../crates/lifebuoy-ranging/tests/hostile/harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::calibration_csv(data));

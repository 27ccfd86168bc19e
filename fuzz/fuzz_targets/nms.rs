//! Fuzz target `nms`: see `crates/lifebuoy-postprocess/tests/hostile/harness.rs`.
#![no_main]

#[path = "../../crates/lifebuoy-postprocess/tests/hostile/harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::nms_target(data));

//! Fuzz target `voc_labels`: see `harness::voc_labels` in `crates/lifebuoy-eval/tests/hostile/harness.rs`.
#![no_main]

#[path = "../../crates/lifebuoy-eval/tests/hostile/harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::voc_labels(data));

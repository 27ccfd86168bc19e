//! The committed corpora of hostile cfg and weights inputs (`tests/hostile/{cfg,weights}/`),
//! replayed through the harness the `cfg` and `weights` fuzz targets run. The hand-written
//! cases with their exact errors are in lifebuoy-core's `tests/hostile_inputs.rs` (through the
//! network loader); `HOSTILE_INPUTS.md` at the repository root tabulates them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "hostile/harness.rs"]
mod harness;

use lifebuoy_test_support::replay;

#[test]
fn replay_cfg_corpus() {
    replay!("cfg", harness::cfg);
}

#[test]
fn replay_weights_corpus() {
    replay!("weights", harness::weights);
}

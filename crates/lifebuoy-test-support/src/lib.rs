//! Test helpers shared by the lifebuoy crates' tests and benches (not published):
//! - [`shared_dir`], [`shared`], [`shared_models`]: the project's test data in `../shared`
//!   (not redistributed with the code; `LIFEBUOY_SHARED` overrides the location). A missing
//!   directory or file is a test failure, never a skip.
//! - [`replay!`]: runs a crate's committed corpus of hostile inputs through a fuzz harness.
//! - [`max_abs_diff`], [`max_rel_diff`]: the largest element-wise difference of two lists of
//!   equal length (a length mismatch fails the test, so an empty output never passes).
//!
//! Burn-free and dependency-free, so the `no_std` crates can use it as a dev-dependency.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code may panic: that is the failure
#![forbid(unsafe_code)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The shared data directory: `$LIFEBUOY_SHARED`, else `../shared` beside the workspace root.
pub fn shared_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("LIFEBUOY_SHARED") {
        return PathBuf::from(dir);
    }
    // Find the workspace root above the package under test. `cargo test` sets
    // CARGO_MANIFEST_DIR for the test process (and runs it in that directory); it is read at run
    // time, not baked in with `env!`, so an artifact built in another checkout that shares the
    // target directory still looks beside *this* checkout.
    let start = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .or_else(|| std::env::current_dir().ok())
        .unwrap_or_else(|| PathBuf::from("."));
    let mut dir = start.clone();
    loop {
        if dir.join(".git").exists() || dir.join(".ci").exists() {
            break;
        }
        if !dir.pop() {
            panic!("cannot find the workspace root above {}", start.display());
        }
    }
    let shared = dir.join("../shared");
    assert!(
        shared.join("README.md").exists(),
        "test data not found at {} (set LIFEBUOY_SHARED)",
        shared.display()
    );
    shared
}

/// A file under the shared directory, which must exist.
pub fn shared(rel: &str) -> PathBuf {
    let p = shared_dir().join(rel);
    assert!(p.exists(), "missing test data file {}", p.display());
    p
}

/// The models in `../shared/models`: (name, cfg, weights, names), each file of which must
/// exist. The name is the one darknet's reference outputs use (`reference/darknet/<name>.json`).
pub fn shared_models() -> Vec<(&'static str, PathBuf, PathBuf, PathBuf)> {
    [
        (
            "yolo-fastest-1.1",
            "yolo-fastest-1.1/yolo-fastest-1.1.cfg",
            "yolo-fastest-1.1/yolo-fastest-1.1.weights",
            "yolo-fastest-1.1/coco.names",
        ),
        (
            "yolo-fastest-1.1-body",
            "yolo-fastest-1.1-body/yolo-fastest-1.1_body.cfg",
            "yolo-fastest-1.1-body/yolo-fastest-1.1_body.weights",
            "yolo-fastest-1.1-body/body.names",
        ),
        (
            "mobilenetv2-yolov3-nano-coco",
            "mobilenetv2-yolov3-nano-coco/MobileNetV2-YOLOv3-Nano-coco.cfg",
            "mobilenetv2-yolov3-nano-coco/MobileNetV2-YOLOv3-Nano-coco.weights",
            "mobilenetv2-yolov3-nano-coco/coco.names",
        ),
        (
            "mobilenetv2-yolo-fastest-voc-v2",
            "mobilenetv2-yolo-fastest-voc-v2/MobileNetV2-YOLO-Fastest-voc-v2.cfg",
            "mobilenetv2-yolo-fastest-voc-v2/MobileNetV2-YOLO-Fastest-voc-v2.weights",
            "mobilenetv2-yolo-fastest-voc-v2/voc.names",
        ),
    ]
    .into_iter()
    .map(|(name, cfg, weights, names)| {
        (
            name,
            shared(&format!("models/{cfg}")),
            shared(&format!("models/{weights}")),
            shared(&format!("models/{names}")),
        )
    })
    .collect()
}

/// The largest `|a[i] - b[i]|`; fails the test when the lengths differ or both are empty
/// (nothing compared is no evidence of agreement).
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_same_len(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max)
}

/// The largest `|a[i] - b[i]| / max(|b[i]|, 1)` (`b` is the reference); fails the test when
/// the lengths differ or both are empty.
pub fn max_rel_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_same_len(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0f32, f32::max)
}

/// The largest `|v|` of a list, at least 1: the scale of a head for tolerances.
pub fn max_abs_or_one(values: &[f32]) -> f32 {
    values.iter().fold(1f32, |m, v| m.max(v.abs()))
}

#[track_caller]
fn assert_same_len(a: usize, b: usize) {
    assert_eq!(a, b, "the compared lists differ in length");
    assert!(a > 0, "the compared lists are empty");
}

/// The committed inputs of `target` under `crate_dir/tests/hostile/`, sorted by name; an empty
/// or missing corpus fails.
pub fn corpus(crate_dir: &Path, target: &str) -> Vec<PathBuf> {
    let dir = crate_dir.join("tests/hostile").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no inputs in {}", dir.display());
    files
}

/// Runs every committed input of `target` (in `crate_dir/tests/hostile/<target>/`) through
/// `run`; each must finish without a panic within a generous bound (the fuzzer's own timeout
/// is 30 s on an optimised build). [`replay!`] passes the calling crate's directory.
pub fn replay_corpus(crate_dir: &Path, target: &str, run: fn(&[u8])) {
    for path in corpus(crate_dir, target) {
        let data = std::fs::read(&path).unwrap();
        let started = Instant::now();
        let outcome = std::panic::catch_unwind(|| run(&data));
        let took = started.elapsed();
        assert!(outcome.is_ok(), "{}: panicked", path.display());
        assert!(
            took < Duration::from_secs(60),
            "{}: took {took:?}",
            path.display()
        );
    }
}

/// `replay!("cfg", harness::cfg)`: replays the calling crate's committed corpus
/// `tests/hostile/cfg/` through the harness (see [`replay_corpus`]).
#[macro_export]
macro_rules! replay {
    ($target:expr, $run:expr) => {
        $crate::replay_corpus(
            ::std::path::Path::new(env!("CARGO_MANIFEST_DIR")),
            $target,
            $run,
        )
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_are_the_largest_element_wise() {
        assert_eq!(max_abs_diff(&[1.0, 2.0, 3.0], &[1.5, 2.0, 1.0]), 2.0);
        assert_eq!(max_rel_diff(&[1.0, 8.0], &[0.5, 4.0]), 1.0);
        assert_eq!(max_abs_or_one(&[0.5, -3.0]), 3.0);
    }

    #[test]
    #[should_panic(expected = "differ in length")]
    fn lists_of_different_lengths_fail() {
        max_abs_diff(&[1.0, 2.0], &[1.0]);
    }

    #[test]
    #[should_panic(expected = "empty")]
    fn empty_lists_fail() {
        max_abs_diff(&[], &[]);
    }
}

//! Replays a committed corpus of hostile inputs (`tests/hostile/<target>/` of the crate that
//! includes this file) through a fuzz target's harness. Shared by every crate's
//! `tests/hostile_inputs.rs` (`#[path]`-included, as `shared.rs` is).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The committed inputs of `target`, sorted by name; an empty or missing corpus fails.
pub fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/hostile")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no inputs in {}", dir.display());
    files
}

/// Runs every committed input of `target` through `run`; each must finish without a panic
/// within a generous bound (the fuzzer's own timeout is 30 s on an optimised build).
pub fn replay(target: &str, run: fn(&[u8])) {
    for path in corpus(target) {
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

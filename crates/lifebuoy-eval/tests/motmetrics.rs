//! CLEAR MOT and IDF1 against py-motmetrics 1.4.0 on the fixtures of `tools/mot_fixture.py`
//! (seeded random sequences with misses, false positives, id swaps, fragmentation and objects
//! entering and leaving, plus hand-made edge cases; see that script).
//!
//! Counts must be equal. MOTA, MOTP and IDF1 must agree to 1e-9: both sides compute them in
//! f64 from the same float64 positions (3-decimal values that parse identically), with the
//! same squared distances and the same matches, so they can differ only by summation order
//! (pandas sums the distances of the matches pairwise, Rust sequentially). Non-finite
//! expected values are stored as the strings "nan", "inf", "-inf".

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use lifebuoy_eval::{MotFrame, MotSummary, evaluate_mot};
use serde::Deserialize;
use serde_json::Value;

#[derive(Deserialize)]
struct Expected {
    num_frames: usize,
    num_objects: usize,
    num_matches: usize,
    num_switches: usize,
    num_false_positives: usize,
    num_misses: usize,
    mota: Value,
    motp: Value,
    idtp: usize,
    idfp: usize,
    idfn: usize,
    idf1: Value,
    num_unique_objects: usize,
}

#[derive(Deserialize)]
struct Fixture {
    motmetrics_version: String,
    max_distance: f64,
    frames: Vec<MotFrame>,
    expected: Expected,
}

fn number(value: &Value) -> f64 {
    match value {
        Value::String(s) if s == "nan" => f64::NAN,
        Value::String(s) if s == "inf" => f64::INFINITY,
        Value::String(s) if s == "-inf" => f64::NEG_INFINITY,
        other => other
            .as_f64()
            .unwrap_or_else(|| panic!("not a number: {other}")),
    }
}

fn assert_close(name: &str, what: &str, got: f64, want: f64) {
    let ok = if want.is_finite() {
        (got - want).abs() <= 1e-9
    } else {
        got.is_nan() && want.is_nan() || got == want
    };
    assert!(ok, "{name}: {what} = {got}, motmetrics {want}");
}

fn fixture_dir() -> PathBuf {
    let manifest = std::env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR is set by cargo");
    PathBuf::from(manifest).join("tests/fixtures/mot")
}

#[test]
fn matches_py_motmetrics() {
    let dir = fixture_dir();
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|path| path.extension().is_some_and(|ext| ext == "json"))
        .collect();
    paths.sort();
    assert!(
        paths.len() >= 8,
        "only {} fixtures in {}",
        paths.len(),
        dir.display()
    );
    for path in &paths {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let text = std::fs::read_to_string(path).unwrap();
        let fixture: Fixture =
            serde_json::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(fixture.motmetrics_version, "1.4.0", "{name}");
        let got: MotSummary = evaluate_mot(&fixture.frames, fixture.max_distance).unwrap();
        let want = &fixture.expected;
        let counts = |s: &MotSummary| {
            [
                s.num_frames,
                s.num_objects,
                s.num_matches,
                s.num_switches,
                s.num_false_positives,
                s.num_misses,
                s.idtp,
                s.idfp,
                s.idfn,
                s.num_unique_objects,
            ]
        };
        let expected_counts = [
            want.num_frames,
            want.num_objects,
            want.num_matches,
            want.num_switches,
            want.num_false_positives,
            want.num_misses,
            want.idtp,
            want.idfp,
            want.idfn,
            want.num_unique_objects,
        ];
        assert_eq!(
            counts(&got),
            expected_counts,
            "{name}: [frames, objects, matches, switches, FP, misses, IDTP, IDFP, IDFN, unique]"
        );
        assert_close(&name, "MOTA", got.mota, number(&want.mota));
        assert_close(&name, "MOTP", got.motp, number(&want.motp));
        assert_close(&name, "IDF1", got.idf1, number(&want.idf1));
        // IDF1 is also 2 IDTP / (2 IDTP + IDFP + IDFN).
        let denominator = 2 * got.idtp + got.idfp + got.idfn;
        if denominator > 0 {
            assert_close(
                &name,
                "IDF1 (counts)",
                got.idf1,
                (2 * got.idtp) as f64 / denominator as f64,
            );
        }
    }
}

//! Hostile calibration CSV files: the committed corpus (`tests/hostile/calibration_csv/`,
//! replayed through the fuzz target's harness) and hand-written cases with their exact errors.
//! `HOSTILE_INPUTS.md` at the repository root tabulates them; `--nocapture` prints them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "hostile/harness.rs"]
mod harness;

use lifebuoy_test_support::replay;

use std::time::{Duration, Instant};

use lifebuoy_ranging::calibrate::{fit_calibration, parse_calibration_csv};
use lifebuoy_ranging::{CsvIssue, RangingError, RealSizeTable};

#[test]
fn replay_calibration_csv_corpus() {
    replay!("calibration_csv", harness::calibration_csv);
}

const HEADER: &str = "class,xmin,ymin,xmax,ymax,distance_m\n";

fn csv_err(case: &str, text: &str) -> RangingError {
    let err = parse_calibration_csv(text, &RealSizeTable::with_person()).unwrap_err();
    println!("CASE {case}: {err}");
    err
}

fn csv(line: usize, issue: CsvIssue) -> RangingError {
    RangingError::Csv { line, issue }
}

#[test]
fn hostile_calibration_csv_files() {
    assert_eq!(csv_err("csv empty", ""), csv(1, CsvIssue::BadHeader));
    assert_eq!(
        csv_err("csv binary", "\u{0}\u{1}\u{2}garbage\n"),
        csv(1, CsvIssue::BadHeader)
    );
    assert_eq!(
        csv_err("csv header only (with BOM)", &format!("\u{feff}{HEADER}")),
        csv(1, CsvIssue::NoData)
    );
    assert_eq!(
        csv_err("csv NaN distance", &format!("{HEADER}face,1,2,3,4,NaN\n")),
        csv(
            2,
            CsvIssue::BadNumber {
                column: "distance_m"
            }
        )
    );
    assert_eq!(
        csv_err(
            "csv 1e400 coordinate",
            &format!("{HEADER}face,1e400,2,3,4,5\n")
        ),
        csv(2, CsvIssue::BadNumber { column: "xmin" })
    );
    assert_eq!(
        csv_err("csv inf coordinate", &format!("{HEADER}face,1,2,inf,4,5\n")),
        csv(2, CsvIssue::BadNumber { column: "xmax" })
    );
    assert_eq!(
        csv_err("csv quoted field", &format!("{HEADER}\"face\",1,2,3,4,5\n")),
        csv(
            2,
            CsvIssue::UnknownClass {
                class: "\"face\"".into()
            }
        )
    );
    let long = format!("{HEADER}face{}\n", ",1".repeat(1 << 20));
    assert_eq!(
        csv_err("csv a million fields", &long),
        csv(
            2,
            CsvIssue::FieldCount {
                found: (1 << 20) + 1
            }
        )
    );
    assert_eq!(
        csv_err("csv inverted box", &format!("{HEADER}face,5,2,3,4,5\n")),
        csv(2, CsvIssue::NonPositiveSize)
    );
    assert_eq!(
        csv_err(
            "csv negative distance",
            &format!("{HEADER}face,1,2,3,4,-5\n")
        ),
        csv(2, CsvIssue::NonPositiveDistance)
    );
    // Error on the last of 200k lines: found in one pass.
    let started = Instant::now();
    let mut text = String::from(HEADER);
    for i in 0..200_000 {
        text.push_str(&format!("face,{i},0,{},100,7.5\n", i + 120));
    }
    text.push_str("boat,1,2,3,4,5\n");
    assert_eq!(
        csv_err("csv error on line 200002", &text),
        csv(
            200_002,
            CsvIssue::UnknownClass {
                class: "boat".into()
            }
        )
    );
    assert!(started.elapsed() < Duration::from_secs(60));
}

#[test]
fn extreme_but_finite_samples_fit_or_fail_without_nan() {
    let table = RealSizeTable::with_person();
    // Boxes spanning +-1e308 px: the diagonal overflows to infinity, W/w is 0.
    let text = format!("{HEADER}face,-1e308,-1e308,1e308,1e308,5\nhand,0,0,30,40,9\n");
    let samples = parse_calibration_csv(&text, &table).unwrap();
    let err = fit_calibration(&samples, 1920, 1080).unwrap_err();
    println!("CASE csv box of 2e308 px: {err}");
    assert_eq!(err, RangingError::InvalidSample { index: 0 });
    // Distances of 1e300 m: the sums of squares overflow.
    let text =
        format!("{HEADER}face,0,0,30,40,1e300\nhand,0,0,60,80,1.5e300\nface,0,0,300,400,1e299\n");
    let samples = parse_calibration_csv(&text, &table).unwrap();
    harness::calibration_csv(text.as_bytes());
    // Before the scaled sums: rmse_m = inf and r_squared = Some(NaN).
    let fit = fit_calibration(&samples, 1920, 1080).unwrap();
    println!("CASE csv distances of 1e300 m: {fit:?}");
    assert!(fit.rmse_m.is_finite() && fit.rmse_m > 1e298);
    let r2 = fit.r_squared.unwrap();
    assert!(r2.is_finite() && (0.0..=1.0).contains(&r2), "{r2}");
    // Distances near f64::MAX with a W/w spread that makes a * W/w overflow.
    let text = format!(
        "{HEADER}face,0,0,30,40,1.7e308
face,0,0,3e8,4e8,1e-300
"
    );
    let samples = parse_calibration_csv(&text, &table).unwrap();
    let err = fit_calibration(&samples, 1920, 1080).unwrap_err();
    println!("CASE csv distance 1.7e308: {err}");
    harness::calibration_csv(text.as_bytes());
}

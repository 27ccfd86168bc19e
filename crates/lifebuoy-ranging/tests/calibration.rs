//! Calibration (Eq. 9 least squares) against independent solutions, and the fitted
//! calibration used for ranging at another resolution.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use lifebuoy_ranging::calibrate::{
    CalibrationSample, fit_calibration, fit_calibration_csv, parse_calibration_csv,
};
use lifebuoy_ranging::{BBox, Camera, FrameRanger, PartObservation, RangingConfig, RealSizeTable};

const FIXTURE_CSV: &str = include_str!("data/calibration_pinhole.csv");
const FIXTURE_EXPECTED: &str = include_str!("data/calibration_pinhole.expected");

fn expected(key: &str) -> f64 {
    FIXTURE_EXPECTED
        .lines()
        .find_map(|line| line.strip_prefix(key)?.strip_prefix(' '))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("{key} missing from the fixture"))
}

/// Relative agreement to 1e-9 (absolute below 1).
fn assert_close(what: &str, actual: f64, expected: f64) {
    let ok = (actual - expected).abs() <= 1e-9 * expected.abs().max(1.0);
    assert!(ok, "{what}: {actual} vs {expected}");
}

/// Closed form through the normal equations (a different formula from the library's centred
/// sums): a = (nΣxy − ΣxΣy) / (nΣx² − (Σx)²), b = (Σy − aΣx) / n.
fn normal_equations(samples: &[CalibrationSample]) -> (f64, f64) {
    let n = samples.len() as f64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for s in samples {
        let (x, y) = (s.real_size_cm / s.box_diagonal_px, s.distance_m);
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    let a = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    (a, (sy - a * sx) / n)
}

#[test]
fn fixture_fit_equals_numpy_lstsq_to_1e_9() {
    let (w, h) = (expected("width_px") as u32, expected("height_px") as u32);
    let fit = fit_calibration_csv(FIXTURE_CSV, &RealSizeTable::default(), w, h).unwrap();
    assert_eq!(fit.samples, 100);
    assert_close("a", fit.calibration.a, expected("a"));
    assert_close("b", fit.calibration.b, expected("b"));
    assert_close("rmse_m", fit.rmse_m, expected("rmse_m"));
    assert_close(
        "fit.r_squared.unwrap()",
        fit.r_squared.unwrap(),
        expected("r_squared"),
    );
    assert_eq!(
        (
            fit.calibration.reference_width_px,
            fit.calibration.reference_height_px
        ),
        (w, h)
    );
    // The noisy pinhole data recover the pinhole slope f_px / 100 within a few percent.
    assert!((fit.calibration.a / expected("pinhole_a") - 1.0).abs() < 0.05);
}

#[test]
fn synthetic_pinhole_set_with_noise_equals_the_closed_form() {
    // Pinhole camera of the paper (ω = 120°, 1920 px): w = f·W / (100·D), with ±5 % box
    // jitter and ±0.2 m label noise from a fixed LCG.
    let f_px = Camera::default().focal_length_px();
    let mut seed: u64 = 42;
    let mut noise = || {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let sizes = [30.0, 30.0, 50.0, 20.0, 70.0, 70.0];
    let samples: Vec<CalibrationSample> = (0..200)
        .map(|i| {
            let real_size_cm = sizes[i % sizes.len()];
            let distance_m = 1.0 + 0.1 * i as f64;
            let box_diagonal_px = f_px * real_size_cm / 100.0 / distance_m * (1.0 + 0.05 * noise());
            CalibrationSample {
                real_size_cm,
                box_diagonal_px,
                distance_m: distance_m + 0.2 * noise(),
            }
        })
        .collect();
    let fit = fit_calibration(&samples, 1920, 1080).unwrap();
    let (a, b) = normal_equations(&samples);
    assert_close("a", fit.calibration.a, a);
    assert_close("b", fit.calibration.b, b);
    assert!(fit.r_squared.unwrap() > 0.9);
}

#[test]
fn fitted_calibration_ranges_frames_of_another_resolution() {
    // Calibrated on 1280 x 720 images; frames arrive at 1920 x 1080 (the same lens).
    let fit = fit_calibration_csv(FIXTURE_CSV, &RealSizeTable::default(), 1280, 720).unwrap();
    let config = RangingConfig {
        calibration: fit.calibration,
        ..RangingConfig::default()
    };
    let ranger = FrameRanger::try_new(config).unwrap();
    let samples = parse_calibration_csv(FIXTURE_CSV, &RealSizeTable::default()).unwrap();
    for sample in samples.iter().take(10) {
        // The same part, its box 1.5 times larger in the bigger frame.
        let d_px = sample.box_diagonal_px * 1.5;
        let bbox = BBox::new(900.0, 500.0, 900.0 + 0.6 * d_px, 500.0 + 0.8 * d_px);
        let class = RealSizeTable::default()
            .iter()
            .find(|e| e.real_size_cm == sample.real_size_cm)
            .map(|e| e.class_name.clone())
            .unwrap();
        let m = ranger
            .locate(&[PartObservation::new(&class, bbox, 0.9)])
            .unwrap();
        let at_reference = fit
            .calibration
            .eq9_distance_m(sample.real_size_cm, sample.box_diagonal_px);
        assert!((m.distance_m.unwrap() - at_reference.max(0.0)).abs() < 1e-9);
    }
}

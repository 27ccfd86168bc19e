//! What the `calibration_csv` fuzz target does with one input, shared by the fuzz target
//! (`fuzz/fuzz_targets/calibration_csv.rs` includes this file) and the replay test
//! (`tests/hostile_inputs.rs`). A panic is a bug.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use lifebuoy_ranging::RealSizeTable;
use lifebuoy_ranging::calibrate::{fit_calibration, parse_calibration_csv};

/// Target `calibration_csv`: the bytes (invalid UTF-8 replaced) through the CSV reader with
/// Table I plus `person`; samples that parse go through the Eq. 9 fit at 1920 x 1080, whose
/// result, when it is one, must be finite throughout.
pub fn calibration_csv(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let samples = match parse_calibration_csv(&text, &RealSizeTable::with_person()) {
        Ok(samples) => samples,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    assert!(!samples.is_empty());
    for s in &samples {
        assert!(s.real_size_cm.is_finite() && s.real_size_cm > 0.0, "{s:?}");
        assert!(s.distance_m.is_finite() && s.distance_m > 0.0, "{s:?}");
        assert!(
            !s.box_diagonal_px.is_nan() && s.box_diagonal_px > 0.0,
            "{s:?}"
        );
    }
    if let Ok(fit) = fit_calibration(&samples, 1920, 1080) {
        let c = fit.calibration;
        assert!(c.a.is_finite() && c.a > 0.0 && c.b.is_finite(), "{fit:?}");
        assert!(fit.rmse_m.is_finite() && fit.rmse_m >= 0.0, "{fit:?}");
        if let Some(r2) = fit.r_squared {
            assert!(r2.is_finite(), "{fit:?}");
        }
        assert_eq!(fit.samples, samples.len());
    }
}

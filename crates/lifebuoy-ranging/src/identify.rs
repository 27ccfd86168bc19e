//! Drowning identification (§V.A, Eq. 4).

/// Default identification threshold P_thresh of Eq. 4 (the paper's 0.8).
pub const PAPER_IDENTIFICATION_THRESHOLD: f64 = 0.8;

/// The result of Eq. 4 for one frame. (With the `serde` feature, `Serialize` only.)
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Identification {
    /// Σ P_i over the body-part detections of the frame.
    pub confidence_sum: f64,
    /// IR of Eq. 4: `confidence_sum > threshold` (strictly greater).
    pub identified: bool,
}

/// Eq. 4: `IR = 1` iff the sum of the body-part confidences exceeds `threshold`.
///
/// Only the confidences of body parts (classes of the
/// [`RealSizeTable`](crate::RealSizeTable)) are to be passed. An empty input gives a sum of
/// 0 and `identified == false` for any threshold ≥ 0.
pub fn identify(confidences: impl IntoIterator<Item = f64>, threshold: f64) -> Identification {
    // Not `sum()`: the empty f64 sum is -0.0, which would print as "-0.00".
    let confidence_sum: f64 = confidences.into_iter().fold(0.0, |acc, p| acc + p);
    Identification {
        confidence_sum,
        identified: confidence_sum > threshold,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq_4_is_a_strict_threshold_on_the_sum() {
        // Two weak parts together pass the paper's 0.8 where neither alone does.
        assert!(!identify([0.5], 0.8).identified);
        let both = identify([0.5, 0.45], 0.8);
        assert!((both.confidence_sum - 0.95).abs() < 1e-12);
        assert!(both.identified);
        // Exactly at the threshold is not identified (Eq. 4: ≤ P_thresh gives 0).
        assert!(!identify([0.5, 0.25], 0.75).identified);
    }

    #[test]
    fn nothing_detected_is_not_identified() {
        let none = identify(core::iter::empty(), PAPER_IDENTIFICATION_THRESHOLD);
        assert_eq!(
            none,
            Identification {
                confidence_sum: 0.0,
                identified: false
            }
        );
        assert!(!identify(core::iter::empty(), 0.0).identified);
        assert!(
            none.confidence_sum.is_sign_positive(),
            "an empty sum is +0.0, not -0.0"
        );
    }
}

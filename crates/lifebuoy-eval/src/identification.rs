//! Image-level drowning identification: the F-measure the paper reports as 95% (§V.A).
//!
//! An image is *actually positive* when it has any ground truth of a person-part class (the
//! paper's face, face_side, arm, hand, back, lifejacket — the classes of the ranging
//! real-size table). It is *predicted positive* when the identification rule fires, in the
//! paper Eq. 4: the sum of the confidences of the detected parts exceeds `P_thresh`. The rule
//! is the caller's (e.g. `RescuePipeline::locate(..).identified`); this module counts.

use serde::Serialize;

use crate::matching::{f1, ratio};
use crate::types::GroundTruth;

/// A binary confusion matrix with Eq. 1-3.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct BinaryCounts {
    /// Positive images identified.
    pub tp: usize,
    /// Negative images identified.
    pub fp: usize,
    /// Positive images missed.
    #[serde(rename = "fn")]
    pub fn_: usize,
    /// Negative images not identified.
    pub tn: usize,
}

impl BinaryCounts {
    /// Adds one image.
    pub fn record(&mut self, actual: bool, predicted: bool) {
        match (actual, predicted) {
            (true, true) => self.tp += 1,
            (false, true) => self.fp += 1,
            (true, false) => self.fn_ += 1,
            (false, false) => self.tn += 1,
        }
    }

    /// Counts `(actual, predicted)` pairs.
    pub fn from_pairs(pairs: impl IntoIterator<Item = (bool, bool)>) -> Self {
        let mut c = Self::default();
        for (a, p) in pairs {
            c.record(a, p);
        }
        c
    }

    /// Eq. 1 (0 when nothing was identified).
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }

    /// Eq. 2 (0 without positive images).
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }

    /// Eq. 3.
    pub fn f1(&self) -> f64 {
        f1(self.precision(), self.recall())
    }

    /// `(TP + TN) / all` (0 for no images).
    pub fn accuracy(&self) -> f64 {
        ratio(self.tp + self.tn, self.tp + self.fp + self.fn_ + self.tn)
    }
}

/// Whether an image is actually positive: any ground truth (difficult ones included) whose
/// class satisfies `is_part`.
pub fn image_is_positive(ground_truths: &[GroundTruth], is_part: impl Fn(usize) -> bool) -> bool {
    ground_truths.iter().any(|g| is_part(g.class_id))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_identification() {
        // 6 positive images, 4 negative; identified: 5 of the positives, 1 negative.
        let pairs = [
            (true, true),
            (true, true),
            (true, false),
            (true, true),
            (true, true),
            (true, true),
            (false, true),
            (false, false),
            (false, false),
            (false, false),
        ];
        let c = BinaryCounts::from_pairs(pairs);
        assert_eq!(
            c,
            BinaryCounts {
                tp: 5,
                fp: 1,
                fn_: 1,
                tn: 3
            }
        );
        assert!((c.precision() - 5.0 / 6.0).abs() < 1e-15);
        assert!((c.recall() - 5.0 / 6.0).abs() < 1e-15);
        assert!((c.f1() - 5.0 / 6.0).abs() < 1e-15);
        assert!((c.accuracy() - 0.8).abs() < 1e-15);
        assert_eq!(BinaryCounts::default().f1(), 0.0);
    }

    #[test]
    fn positives_by_part_classes() {
        let g = |c| GroundTruth::new(c, [0.0, 0.0, 1.0, 1.0]);
        let parts = |c: usize| c < 6;
        assert!(image_is_positive(&[g(9), g(3)], parts));
        assert!(!image_is_positive(&[g(9)], parts));
        assert!(!image_is_positive(&[], parts));
    }
}

//! NMS input and output records, and darknet's multi-label expansion.

use crate::bbox::BBox;

/// One scored, classified box before NMS.
///
/// For a darknet/YOLO head, `score` is darknet's `prob[j] = objectness * class_prob[j]`
/// (darknet `src/yolo_layer.c`, `get_yolo_detections`), and a box whose several classes pass
/// the threshold becomes several candidates, see [`expand_multilabel`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// The box, pixel `xyxy`.
    pub bbox: BBox,
    /// Confidence; must be finite. Only candidates with `score > score_threshold` take part.
    pub score: f32,
    /// Class index.
    pub class_id: usize,
}

impl Candidate {
    /// A candidate from its parts.
    #[must_use]
    pub const fn new(bbox: BBox, score: f32, class_id: usize) -> Self {
        Self {
            bbox,
            score,
            class_id,
        }
    }
}

/// One NMS survivor. (With the `serde` feature, `Serialize` only.)
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct KeptCandidate {
    /// The box: the candidate's own box, except for
    /// [`NmsMethod::WeightedDiou`](crate::NmsMethod::WeightedDiou), which replaces it by the mean
    /// of its cluster.
    pub bbox: BBox,
    /// The candidate's score, except for the soft-NMS methods, which return the decayed score.
    pub score: f32,
    /// The candidate's class.
    pub class_id: usize,
    /// Index of the surviving candidate in the input slice.
    pub index: usize,
}

/// Expands one box carrying per-class probabilities into one [`Candidate`] per class whose
/// probability is strictly greater than `threshold`, in class order.
///
/// This is darknet's multi-label case: `get_yolo_detections` keeps `prob[j]` when
/// `prob > thresh` and stores 0 otherwise (darknet `src/yolo_layer.c`), and
/// `draw_detections_v3` / the JSON output report the box once per class with a non-zero
/// probability (darknet `src/image.c`), so one box can be listed as both a cat and a dog.
///
/// Per-class NMS ([`NmsConfig::class_agnostic`](crate::NmsConfig::class_agnostic) `= false`)
/// over these candidates equals darknet's `diounms_sort` and `do_nms_sort` (darknet
/// `src/box.c`): for each class `k` they sort every detection by `prob[k]`, skip the entries with
/// `prob[k] == 0` (which this expansion never creates) and zero `prob[k]` of the later boxes the
/// current one suppresses; a zeroed entry is exactly a candidate NMS removed. The only possible
/// difference is the order among exactly equal probabilities, which darknet leaves to `qsort`
/// and this crate fixes by input index.
///
/// NaN probabilities are never `> threshold` and so never expanded.
pub fn expand_multilabel(
    bbox: BBox,
    class_probs: &[f32],
    threshold: f32,
) -> impl Iterator<Item = Candidate> + '_ {
    class_probs
        .iter()
        .enumerate()
        .filter(move |(_, p)| **p > threshold)
        .map(move |(class_id, &p)| Candidate::new(bbox, p, class_id))
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec::Vec;

    #[test]
    fn expansion_is_strict_and_in_class_order() {
        let b = BBox::new(0.0, 0.0, 1.0, 1.0);
        let probs = [0.9, 0.25, 0.0, f32::NAN, 0.250_001, 0.3];
        let got: Vec<_> = expand_multilabel(b, &probs, 0.25).collect();
        let classes: Vec<_> = got.iter().map(|c| c.class_id).collect();
        assert_eq!(classes, [0, 4, 5]);
        assert!(got.iter().all(|c| c.bbox == b && c.score > 0.25));
        assert_eq!(expand_multilabel(b, &[], 0.0).count(), 0);
    }
}

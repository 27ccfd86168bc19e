//! VOC-style matching of predictions to ground truths, and what follows from it: TP/FP/FN,
//! Precision, Recall and F1 (paper Eq. 1-3) at a confidence threshold, VOC all-point AP and
//! mAP@0.5, and the PR and F1-versus-threshold curves.
//!
//! Matching follows the Pascal VOC devkit (`VOCevaldet.m`) and darknet's `detector map`: per
//! class, predictions are taken by descending confidence; each one is compared with **all**
//! ground truths of its class in its image and takes the one of highest IoU (the first on a
//! tie). If that IoU is at least the threshold: a `difficult` ground truth makes the prediction
//! *ignored* (neither TP nor FP); an unmatched one makes it a TP and marks the ground truth;
//! an already matched one makes it a FP (a duplicate). Below the threshold it is a FP.
//! Unmatched non-difficult ground truths are the FN. The order of equal confidences is
//! stable: image order, then the order of [`crate::EvalImage::predictions`].
//!
//! Because a prediction's outcome depends only on predictions of higher confidence, the
//! outcome at any confidence threshold is a prefix of this one ranking: [`VocMatching`]
//! matches once and answers every threshold from cumulative counts.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::error::{EvalError, Result};
use crate::types::{EvalImage, check_iou_threshold, class_ids, validate};

/// What a prediction turned out to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Outcome {
    /// Matched an unmatched non-difficult ground truth.
    TruePositive,
    /// No ground truth at the IoU threshold, or a duplicate of a matched one.
    FalsePositive,
    /// Matched a `difficult` ground truth: not counted.
    Ignored,
}

/// A prediction in a class's ranking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RankedPrediction {
    /// Index of its image in the evaluated slice.
    pub image: usize,
    /// Index in that image's predictions.
    pub index: usize,
    /// Its confidence.
    pub confidence: f64,
    /// Its outcome.
    pub outcome: Outcome,
    /// TPs among the predictions ranked up to and including this one.
    pub cum_tp: usize,
    /// FPs among the predictions ranked up to and including this one.
    pub cum_fp: usize,
}

/// TP, FP and FN counts, with Precision, Recall and F1 of the paper's Eq. 1-3.
///
/// A ratio whose denominator is 0 is reported as 0 (no prediction: P = 0; no ground truth:
/// R = 0; P + R = 0: F1 = 0), so that every value is a finite number in `[0, 1]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// True positives.
    pub tp: usize,
    /// False positives.
    pub fp: usize,
    /// False negatives (missed non-difficult ground truths).
    #[serde(rename = "fn")]
    pub fn_: usize,
}

impl Counts {
    /// Eq. 1: `P = TP / (TP + FP)`.
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }

    /// Eq. 2: `R = TP / (TP + FN)`.
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }

    /// Eq. 3: `F1 = 2 P R / (P + R)`.
    pub fn f1(&self) -> f64 {
        f1(self.precision(), self.recall())
    }
}

impl std::ops::Add for Counts {
    type Output = Self;

    /// The element-wise sum.
    fn add(self, other: Self) -> Self {
        Self {
            tp: self.tp + other.tp,
            fp: self.fp + other.fp,
            fn_: self.fn_ + other.fn_,
        }
    }
}

pub(crate) fn ratio(num: usize, den: usize) -> f64 {
    if den == 0 {
        0.0
    } else {
        num as f64 / den as f64
    }
}

/// Eq. 3 from P and R; 0 when `P + R = 0`.
pub fn f1(precision: f64, recall: f64) -> f64 {
    let s = precision + recall;
    if s > 0.0 {
        2.0 * precision * recall / s
    } else {
        0.0
    }
}

/// P/R/F1 counts at one confidence threshold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ThresholdCounts {
    /// The confidence threshold: predictions with `confidence > threshold` count.
    pub threshold: f64,
    /// Per class id: every class that has a ground truth or a prediction.
    pub per_class: BTreeMap<usize, Counts>,
    /// Micro-average: the counts summed over classes (Eq. 1-3 on the totals).
    pub overall: Counts,
}

/// One point of a class's precision-recall curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PrPoint {
    /// Confidence of the prediction that adds this point (the curve's threshold).
    pub confidence: f64,
    /// Precision of the predictions down to this one.
    pub precision: f64,
    /// Recall of the predictions down to this one.
    pub recall: f64,
}

/// AP at one IoU threshold, per class and averaged.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApSummary {
    /// VOC all-point AP per class id, for classes with at least one non-difficult ground truth.
    pub per_class: BTreeMap<usize, f64>,
    /// Mean of [`ApSummary::per_class`] (0 when empty).
    pub map: f64,
}

/// One point of an F1-versus-threshold curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct F1Point {
    /// Confidence threshold (`confidence > threshold` counts).
    pub threshold: f64,
    /// The counts there.
    pub counts: Counts,
    /// Eq. 1.
    pub precision: f64,
    /// Eq. 2.
    pub recall: f64,
    /// Eq. 3.
    pub f1: f64,
}

/// The matching of one class.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassMatching {
    /// Class id.
    pub class_id: usize,
    /// Non-difficult ground truths (the denominator of recall).
    pub num_gt: usize,
    /// Difficult ground truths (ignored).
    pub num_difficult: usize,
    /// Predictions by descending confidence, with outcomes and cumulative counts.
    pub ranked: Vec<RankedPrediction>,
}

impl ClassMatching {
    /// Counts over predictions with `confidence > threshold`.
    pub fn counts_above(&self, threshold: f64) -> Counts {
        let n = self.ranked.partition_point(|r| r.confidence > threshold);
        let (tp, fp) = match n.checked_sub(1).and_then(|i| self.ranked.get(i)) {
            Some(r) => (r.cum_tp, r.cum_fp),
            None => (0, 0),
        };
        Counts {
            tp,
            fp,
            fn_: self.num_gt - tp,
        }
    }

    /// The raw PR curve: one point per counted (not ignored) prediction, by descending
    /// confidence. Empty without non-difficult ground truth.
    pub fn pr_curve(&self) -> Vec<PrPoint> {
        if self.num_gt == 0 {
            return Vec::new();
        }
        self.ranked
            .iter()
            .filter(|r| r.outcome != Outcome::Ignored)
            .map(|r| PrPoint {
                confidence: r.confidence,
                precision: ratio(r.cum_tp, r.cum_tp + r.cum_fp),
                recall: ratio(r.cum_tp, self.num_gt),
            })
            .collect()
    }

    /// VOC all-point AP ([`voc_ap`] of [`ClassMatching::pr_curve`]); `None` without
    /// non-difficult ground truth.
    pub fn average_precision(&self) -> Option<f64> {
        if self.num_gt == 0 {
            return None;
        }
        let curve = self.pr_curve();
        let recall: Vec<f64> = curve.iter().map(|p| p.recall).collect();
        let precision: Vec<f64> = curve.iter().map(|p| p.precision).collect();
        Some(voc_ap(&recall, &precision))
    }
}

/// VOC all-point interpolated AP (VOC 2010+ devkit, darknet `detector map`): with the curve
/// framed by `(0, 0)` and `(1, 0)`, precision is made monotone from the right,
/// `p(r) = max_{r' >= r} p(r')`, and summed over the recall steps,
/// `AP = Σ (r_{i+1} - r_i) p(r_{i+1})`. `recall` must be non-decreasing; extra entries of the
/// longer slice are ignored.
pub fn voc_ap(recall: &[f64], precision: &[f64]) -> f64 {
    let n = recall.len().min(precision.len());
    let mut mrec = Vec::with_capacity(n + 2);
    let mut mpre = Vec::with_capacity(n + 2);
    mrec.push(0.0);
    mpre.push(0.0);
    mrec.extend_from_slice(&recall[..n]);
    mpre.extend_from_slice(&precision[..n]);
    mrec.push(1.0);
    mpre.push(0.0);
    for i in (1..mpre.len()).rev() {
        if mpre[i] > mpre[i - 1] {
            mpre[i - 1] = mpre[i];
        }
    }
    let mut ap = 0.0;
    for i in 1..mrec.len() {
        if mrec[i] != mrec[i - 1] {
            ap += (mrec[i] - mrec[i - 1]) * mpre[i];
        }
    }
    ap
}

/// The VOC-style matching of a data set at one IoU threshold (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct VocMatching {
    iou_threshold: f64,
    classes: BTreeMap<usize, ClassMatching>,
}

impl VocMatching {
    /// Matches every class of `images` at `iou_threshold` (in `(0, 1]`; a prediction needs
    /// `IoU >= iou_threshold`, as the devkit's `ovmax >= minoverlap`).
    pub fn new(images: &[EvalImage], iou_threshold: f64) -> Result<Self> {
        check_iou_threshold(iou_threshold)?;
        validate(images)?;
        let mut classes = BTreeMap::new();
        for class_id in class_ids(images) {
            classes.insert(class_id, match_class(images, class_id, iou_threshold));
        }
        Ok(Self {
            iou_threshold,
            classes,
        })
    }

    /// The IoU threshold.
    pub fn iou_threshold(&self) -> f64 {
        self.iou_threshold
    }

    /// Per class id: every class with a ground truth or a prediction.
    pub fn classes(&self) -> &BTreeMap<usize, ClassMatching> {
        &self.classes
    }

    /// Eq. 1-3 counts, per class and overall, over predictions with `confidence > threshold`
    /// (strictly, as darknet keeps detections and as Eq. 4 compares).
    pub fn counts(&self, threshold: f64) -> Result<ThresholdCounts> {
        if threshold.is_nan() {
            return Err(EvalError::InvalidInput(
                "confidence threshold is NaN".into(),
            ));
        }
        let per_class: BTreeMap<usize, Counts> = self
            .classes
            .iter()
            .map(|(&id, c)| (id, c.counts_above(threshold)))
            .collect();
        let overall = per_class
            .values()
            .fold(Counts::default(), |acc, &c| acc + c);
        Ok(ThresholdCounts {
            threshold,
            per_class,
            overall,
        })
    }

    /// VOC all-point AP per class (classes with non-difficult ground truth) and their mean:
    /// mAP@`iou_threshold` over all predictions given.
    pub fn average_precision(&self) -> ApSummary {
        let per_class: BTreeMap<usize, f64> = self
            .classes
            .iter()
            .filter_map(|(&id, c)| c.average_precision().map(|ap| (id, ap)))
            .collect();
        let map = if per_class.is_empty() {
            0.0
        } else {
            per_class.values().sum::<f64>() / per_class.len() as f64
        };
        ApSummary { per_class, map }
    }

    /// The F1-versus-threshold curve of one class (`Some(id)`) or of all classes pooled
    /// (`None`, micro-average) at each of `thresholds`.
    pub fn f1_curve(&self, class_id: Option<usize>, thresholds: &[f64]) -> Vec<F1Point> {
        thresholds
            .iter()
            .map(|&t| {
                let counts = match class_id {
                    Some(id) => self
                        .classes
                        .get(&id)
                        .map(|c| c.counts_above(t))
                        .unwrap_or_default(),
                    None => self
                        .classes
                        .values()
                        .fold(Counts::default(), |acc, c| acc + c.counts_above(t)),
                };
                F1Point {
                    threshold: t,
                    counts,
                    precision: counts.precision(),
                    recall: counts.recall(),
                    f1: counts.f1(),
                }
            })
            .collect()
    }
}

/// `0.00, 0.01, ..., 1.00`: the thresholds of the F1 curve (computed as `i / 100`).
pub fn default_thresholds() -> Vec<f64> {
    (0..=100).map(|i| f64::from(i) / 100.0).collect()
}

fn match_class(images: &[EvalImage], class_id: usize, iou_threshold: f64) -> ClassMatching {
    let mut num_gt = 0;
    let mut num_difficult = 0;
    // (image, index, confidence) of this class, in image order then input order.
    let mut order: Vec<(usize, usize, f64)> = Vec::new();
    for (i, image) in images.iter().enumerate() {
        for g in image
            .ground_truths
            .iter()
            .filter(|g| g.class_id == class_id)
        {
            if g.difficult {
                num_difficult += 1;
            } else {
                num_gt += 1;
            }
        }
        order.extend(
            image
                .predictions
                .iter()
                .enumerate()
                .filter(|(_, p)| p.class_id == class_id)
                .map(|(j, p)| (i, j, p.confidence)),
        );
    }
    // Stable: equal confidences keep image order, then input order.
    order.sort_by(|a, b| b.2.total_cmp(&a.2));
    let mut taken: Vec<Vec<bool>> = images
        .iter()
        .map(|im| vec![false; im.ground_truths.len()])
        .collect();
    let (mut cum_tp, mut cum_fp) = (0, 0);
    let mut ranked = Vec::with_capacity(order.len());
    for (i, j, confidence) in order {
        let (Some(image), Some(taken)) = (images.get(i), taken.get_mut(i)) else {
            continue;
        };
        let Some(pred) = image.predictions.get(j) else {
            continue;
        };
        let mut best: Option<(usize, f64)> = None;
        for (k, g) in image.ground_truths.iter().enumerate() {
            if g.class_id != class_id {
                continue;
            }
            let iou = pred.bbox.iou(&g.bbox);
            if best.is_none_or(|(_, b)| iou > b) {
                best = Some((k, iou));
            }
        }
        let outcome = match best {
            Some((k, iou)) if iou >= iou_threshold => {
                let difficult = image.ground_truths.get(k).is_some_and(|g| g.difficult);
                match taken.get_mut(k) {
                    _ if difficult => Outcome::Ignored,
                    Some(t) if !*t => {
                        *t = true;
                        Outcome::TruePositive
                    }
                    _ => Outcome::FalsePositive,
                }
            }
            _ => Outcome::FalsePositive,
        };
        match outcome {
            Outcome::TruePositive => cum_tp += 1,
            Outcome::FalsePositive => cum_fp += 1,
            Outcome::Ignored => {}
        }
        ranked.push(RankedPrediction {
            image: i,
            index: j,
            confidence,
            outcome,
            cum_tp,
            cum_fp,
        });
    }
    ClassMatching {
        class_id,
        num_gt,
        num_difficult,
        ranked,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{GroundTruth, Prediction};
    use lifebuoy_postprocess::BBox;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    /// Two images, class 0, hand-computed.
    ///
    /// Image A: GT a1 [0,0,10,10], a2 [20,20,30,30] (difficult), a3 [40,40,50,50].
    /// Image B: GT b1 [0,0,10,10].
    /// Predictions (confidence, box):
    ///   p1 0.9 A [0,0,10,10]     IoU 1 with a1            -> TP
    ///   p2 0.8 B [50,50,60,60]   no overlap               -> FP
    ///   p3 0.7 A [0,0,10,9]      IoU 0.9 with a1 (taken)  -> FP (duplicate)
    ///   p4 0.6 A [20,20,30,30]   difficult a2             -> ignored
    ///   p5 0.5 B [0,0,10,5]      IoU 0.5 with b1          -> TP (>= 0.5)
    ///   p6 0.3 A [40,40,50,44]   IoU 0.4 with a3          -> FP
    /// num_gt = 3 (a1, a3, b1).
    fn hand_set() -> Vec<EvalImage> {
        let a = EvalImage {
            ground_truths: vec![
                GroundTruth::new(0, [0.0, 0.0, 10.0, 10.0]),
                GroundTruth {
                    class_id: 0,
                    bbox: BBox::new(20.0, 20.0, 30.0, 30.0),
                    difficult: true,
                },
                GroundTruth::new(0, [40.0, 40.0, 50.0, 50.0]),
            ],
            predictions: vec![
                Prediction::new(0, 0.9, [0.0, 0.0, 10.0, 10.0]),
                Prediction::new(0, 0.7, [0.0, 0.0, 10.0, 9.0]),
                Prediction::new(0, 0.6, [20.0, 20.0, 30.0, 30.0]),
                Prediction::new(0, 0.3, [40.0, 40.0, 50.0, 44.0]),
            ],
        };
        let b = EvalImage {
            ground_truths: vec![GroundTruth::new(0, [0.0, 0.0, 10.0, 10.0])],
            predictions: vec![
                Prediction::new(0, 0.8, [50.0, 50.0, 60.0, 60.0]),
                Prediction::new(0, 0.5, [0.0, 0.0, 10.0, 5.0]),
            ],
        };
        vec![a, b]
    }

    #[test]
    fn outcomes_follow_the_voc_rules() {
        let m = VocMatching::new(&hand_set(), 0.5).unwrap();
        let c = &m.classes()[&0];
        assert_eq!((c.num_gt, c.num_difficult), (3, 1));
        let outcomes: Vec<Outcome> = c.ranked.iter().map(|r| r.outcome).collect();
        use Outcome::*;
        assert_eq!(
            outcomes,
            [
                TruePositive,
                FalsePositive,
                FalsePositive,
                Ignored,
                TruePositive,
                FalsePositive
            ]
        );
    }

    #[test]
    fn precision_recall_f1_at_thresholds_by_hand() {
        let m = VocMatching::new(&hand_set(), 0.5).unwrap();
        // > 0.55: p1 TP, p2 FP, p3 FP, p4 ignored -> TP 1, FP 2, FN 2.
        let c = m.counts(0.55).unwrap().overall;
        assert_eq!(
            c,
            Counts {
                tp: 1,
                fp: 2,
                fn_: 2
            }
        );
        assert!(close(c.precision(), 1.0 / 3.0));
        assert!(close(c.recall(), 1.0 / 3.0));
        assert!(close(c.f1(), 1.0 / 3.0));
        // > 0.25: all -> TP 2, FP 3, FN 1: P 0.4, R 2/3, F1 = 2*0.4*(2/3)/(0.4+2/3) = 0.5.
        let c = m.counts(0.25).unwrap().overall;
        assert_eq!(
            c,
            Counts {
                tp: 2,
                fp: 3,
                fn_: 1
            }
        );
        assert!(close(c.precision(), 0.4));
        assert!(close(c.recall(), 2.0 / 3.0));
        assert!(close(c.f1(), 0.5));
        // Strictly above: at 0.5 exactly, p5 (0.5) does not count.
        assert_eq!(m.counts(0.5).unwrap().overall.tp, 1);
        // Above everything: nothing predicted.
        let c = m.counts(0.95).unwrap().overall;
        assert_eq!(
            c,
            Counts {
                tp: 0,
                fp: 0,
                fn_: 3
            }
        );
        assert_eq!((c.precision(), c.recall(), c.f1()), (0.0, 0.0, 0.0));
    }

    #[test]
    fn voc_all_point_ap_by_hand() {
        let m = VocMatching::new(&hand_set(), 0.5).unwrap();
        // Counted points (ignored p4 skipped):
        //   p1 P 1    R 1/3
        //   p2 P 1/2  R 1/3
        //   p3 P 1/3  R 1/3
        //   p5 P 2/4  R 2/3
        //   p6 P 2/5  R 2/3
        // Envelope: at R 1/3 -> 1, at R 2/3 -> 1/2; AP = 1/3 * 1 + 1/3 * 1/2 = 0.5.
        let curve = m.classes()[&0].pr_curve();
        assert_eq!(curve.len(), 5);
        assert!(close(curve[3].precision, 0.5) && close(curve[3].recall, 2.0 / 3.0));
        let ap = m.average_precision();
        assert!(close(ap.per_class[&0], 0.5));
        assert!(close(ap.map, 0.5));
    }

    #[test]
    fn voc_ap_of_classic_curves() {
        // Perfect detector.
        assert!(close(voc_ap(&[0.5, 1.0], &[1.0, 1.0]), 1.0));
        // A precision dip filled by the envelope: (0.25,1) (0.25,0.5) (0.5,0.67) (0.75,0.6)
        // (1.0,0.5): envelope 1 on (0,.25], 2/3 on (.25,.5], .6 on (.5,.75], .5 on (.75,1].
        let r = [0.25, 0.25, 0.5, 0.75, 1.0];
        let p = [1.0, 0.5, 2.0 / 3.0, 0.6, 0.5];
        let want = 0.25 * (1.0 + 2.0 / 3.0 + 0.6 + 0.5);
        assert!(close(voc_ap(&r, &p), want));
        assert_eq!(voc_ap(&[], &[]), 0.0);
    }

    #[test]
    fn classes_without_ground_truth_have_no_ap_and_fp_only() {
        let images = vec![EvalImage {
            ground_truths: vec![GroundTruth::new(0, [0.0, 0.0, 4.0, 4.0])],
            predictions: vec![
                Prediction::new(1, 0.9, [0.0, 0.0, 4.0, 4.0]),
                Prediction::new(0, 0.4, [0.0, 0.0, 4.0, 4.0]),
            ],
        }];
        let m = VocMatching::new(&images, 0.5).unwrap();
        let ap = m.average_precision();
        assert_eq!(ap.per_class.keys().copied().collect::<Vec<_>>(), [0]);
        assert!(close(ap.map, 1.0));
        let counts = m.counts(0.25).unwrap();
        assert_eq!(
            counts.per_class[&1],
            Counts {
                tp: 0,
                fp: 1,
                fn_: 0
            }
        );
        assert_eq!(
            counts.overall,
            Counts {
                tp: 1,
                fp: 1,
                fn_: 0
            }
        );
    }

    #[test]
    fn best_iou_wins_even_if_taken_and_ties_take_the_first() {
        // Two GTs; a prediction overlapping both equally goes to the first.
        let images = vec![EvalImage {
            ground_truths: vec![
                GroundTruth::new(0, [0.0, 0.0, 10.0, 10.0]),
                GroundTruth::new(0, [10.0, 0.0, 20.0, 10.0]),
            ],
            predictions: vec![
                Prediction::new(0, 0.9, [5.0, 0.0, 15.0, 10.0]),
                Prediction::new(0, 0.8, [0.0, 0.0, 10.0, 10.0]),
            ],
        }];
        // At IoU 1/3 the first prediction takes GT 0 (tie), the second is a duplicate of it.
        let m = VocMatching::new(&images, 0.3).unwrap();
        let c = m.counts(0.0).unwrap().overall;
        assert_eq!(
            c,
            Counts {
                tp: 1,
                fp: 1,
                fn_: 1
            }
        );
    }

    #[test]
    fn f1_curve_matches_counts() {
        let m = VocMatching::new(&hand_set(), 0.5).unwrap();
        let curve = m.f1_curve(None, &default_thresholds());
        assert_eq!(curve.len(), 101);
        assert!(close(curve[25].f1, 0.5));
        assert_eq!(curve[25].counts, m.counts(0.25).unwrap().overall);
        let per_class = m.f1_curve(Some(0), &[0.55]);
        assert!(close(per_class[0].f1, 1.0 / 3.0));
        assert_eq!(m.f1_curve(Some(7), &[0.1])[0].counts, Counts::default());
    }

    #[test]
    fn rejects_bad_thresholds() {
        assert!(VocMatching::new(&[], 1.5).is_err());
        let m = VocMatching::new(&[], 0.5).unwrap();
        assert!(m.counts(f64::NAN).is_err());
        assert_eq!(m.average_precision().map, 0.0);
    }
}

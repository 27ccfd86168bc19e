//! The evaluation report: the JSON document of the `evaluate` example and its terminal table.

use std::fmt::Write as _;

use serde::Serialize;

use crate::coco::CocoSummary;
use crate::identification::BinaryCounts;
use crate::matching::{Counts, ThresholdCounts, VocMatching};

/// One class's row: VOC AP at the matching's IoU and Eq. 1-3 at the confidence threshold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassReport {
    /// Class id.
    pub class_id: usize,
    /// Class name.
    pub name: String,
    /// VOC all-point AP at the IoU threshold (0.5 by default), over all predictions.
    pub ap50: f64,
    /// Eq. 1-3 and the counts at the confidence threshold (flattened into the class's JSON
    /// object: `precision`, `recall`, `f1`, `tp`, `fp`, `fn`).
    #[serde(flatten)]
    pub prf: PrfReport,
}

/// Eq. 1-3 of a set of counts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PrfReport {
    /// Eq. 1.
    pub precision: f64,
    /// Eq. 2.
    pub recall: f64,
    /// Eq. 3.
    pub f1: f64,
    /// True positives.
    pub tp: usize,
    /// False positives.
    pub fp: usize,
    /// False negatives.
    #[serde(rename = "fn")]
    pub fn_: usize,
}

impl From<Counts> for PrfReport {
    fn from(c: Counts) -> Self {
        Self {
            precision: c.precision(),
            recall: c.recall(),
            f1: c.f1(),
            tp: c.tp,
            fp: c.fp,
            fn_: c.fn_,
        }
    }
}

/// Image-level identification (paper §V.A, Eq. 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IdentificationReport {
    /// Eq. 1 over images.
    pub precision: f64,
    /// Eq. 2 over images.
    pub recall: f64,
    /// Eq. 3 over images: the paper's identification F-measure.
    pub f1: f64,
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

impl From<BinaryCounts> for IdentificationReport {
    fn from(c: BinaryCounts) -> Self {
        Self {
            precision: c.precision(),
            recall: c.recall(),
            f1: c.f1(),
            tp: c.tp,
            fp: c.fp,
            fn_: c.fn_,
            tn: c.tn,
        }
    }
}

/// The whole evaluation, serialised as the `evaluate` example's JSON:
/// `{"images", "classes": [{"class_id", "name", "ap50", "precision", "recall", "f1", "tp",
/// "fp", "fn"}], "map50", "map50_95", "identification": {"precision", "recall", "f1", ..}}`
/// plus `iou_threshold`, `conf_threshold`, `overall` (micro-averaged Eq. 1-3, including the
/// false positives of classes without ground truth) and `map50_coco`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvaluationReport {
    /// Images evaluated.
    pub images: usize,
    /// Classes with at least one non-difficult ground truth, by id.
    pub classes: Vec<ClassReport>,
    /// Mean of the classes' `ap50` (VOC all-point).
    pub map50: f64,
    /// COCO mAP@[.5:.95] (101-point, pycocotools' semantics).
    pub map50_95: f64,
    /// COCO mAP@.5 (101-point), for comparison with `map50`.
    pub map50_coco: f64,
    /// IoU threshold of `ap50`, `map50` and the counts.
    pub iou_threshold: f64,
    /// Confidence threshold of the counts (`confidence > threshold`).
    pub conf_threshold: f64,
    /// All classes pooled.
    pub overall: PrfReport,
    /// Image-level identification.
    pub identification: IdentificationReport,
}

impl EvaluationReport {
    /// Assembles the report; `name` gives class names.
    pub fn new(
        images: usize,
        matching: &VocMatching,
        counts: &ThresholdCounts,
        coco: &CocoSummary,
        identification: BinaryCounts,
        name: &dyn Fn(usize) -> String,
    ) -> Self {
        let ap = matching.average_precision();
        let classes = ap
            .per_class
            .iter()
            .map(|(&class_id, &ap50)| {
                let c = counts.per_class.get(&class_id).copied().unwrap_or_default();
                ClassReport {
                    class_id,
                    name: name(class_id),
                    ap50,
                    prf: c.into(),
                }
            })
            .collect();
        Self {
            images,
            classes,
            map50: ap.map,
            map50_95: coco.map,
            map50_coco: coco.map50,
            iou_threshold: matching.iou_threshold(),
            conf_threshold: counts.threshold,
            overall: counts.overall.into(),
            identification: identification.into(),
        }
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// A fixed-width table for the terminal.
    pub fn to_table(&self) -> String {
        let width = self
            .classes
            .iter()
            .map(|c| c.name.chars().count())
            .chain([10])
            .max()
            .unwrap_or(10);
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{} images; AP at IoU {}; P/R/F1 at confidence > {}",
            self.images, self.iou_threshold, self.conf_threshold
        );
        let _ = writeln!(
            out,
            "{:>3}  {:<width$}  {:>6}  {:>6}  {:>6}  {:>6}  {:>6}  {:>6}  {:>6}",
            "id", "class", "AP50", "P", "R", "F1", "TP", "FP", "FN"
        );
        let row = |out: &mut String, id: &str, name: &str, ap: &str, p: &PrfReport| {
            let _ = writeln!(
                out,
                "{id:>3}  {name:<width$}  {ap:>6}  {:>6.3}  {:>6.3}  {:>6.3}  {:>6}  {:>6}  {:>6}",
                p.precision, p.recall, p.f1, p.tp, p.fp, p.fn_
            );
        };
        for c in &self.classes {
            row(
                &mut out,
                &c.class_id.to_string(),
                &c.name,
                &format!("{:.3}", c.ap50),
                &c.prf,
            );
        }
        row(
            &mut out,
            "",
            "all",
            &format!("{:.3}", self.map50),
            &self.overall,
        );
        let _ = writeln!(
            out,
            "mAP@0.5 (VOC all-point) {:.4}   mAP@0.5 (COCO) {:.4}   mAP@[.5:.95] (COCO) {:.4}",
            self.map50, self.map50_coco, self.map50_95
        );
        let i = &self.identification;
        let _ = writeln!(
            out,
            "identification (Eq. 4): P {:.3}  R {:.3}  F1 {:.3}  (TP {} FP {} FN {} TN {})",
            i.precision, i.recall, i.f1, i.tp, i.fp, i.fn_, i.tn
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coco::{CocoConfig, coco_evaluate};
    use crate::types::{EvalImage, GroundTruth, Prediction};

    #[test]
    fn json_has_the_documented_shape() {
        let images = vec![EvalImage {
            ground_truths: vec![GroundTruth::new(1, [0.0, 0.0, 10.0, 10.0])],
            predictions: vec![
                Prediction::new(1, 0.9, [0.0, 0.0, 10.0, 10.0]),
                Prediction::new(4, 0.8, [0.0, 0.0, 10.0, 10.0]),
            ],
        }];
        let m = VocMatching::new(&images, 0.5).unwrap();
        let counts = m.counts(0.25).unwrap();
        let coco = coco_evaluate(&images, CocoConfig::default()).unwrap();
        let ident = BinaryCounts::from_pairs([(true, true)]);
        let name = |id: usize| format!("c{id}");
        let r = EvaluationReport::new(1, &m, &counts, &coco, ident, &name);
        let v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
        assert_eq!(v["images"], 1);
        let c = &v["classes"][0];
        assert_eq!(v["classes"].as_array().unwrap().len(), 1);
        for key in [
            "class_id",
            "name",
            "ap50",
            "precision",
            "recall",
            "f1",
            "tp",
            "fp",
            "fn",
        ] {
            assert!(!c[key].is_null(), "{key}");
        }
        assert_eq!(c["name"], "c1");
        assert_eq!(c["ap50"], 1.0);
        assert_eq!(v["map50"], 1.0);
        assert!((v["map50_95"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(v["identification"]["f1"], 1.0);
        // The class-4 false positive shows in the pooled counts only.
        assert_eq!(v["overall"]["fp"], 1);
        let table = r.to_table();
        assert!(
            table.contains("c1") && table.contains("identification"),
            "{table}"
        );
    }
}

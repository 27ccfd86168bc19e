//! # lifebuoy-eval
//!
//! Evaluation of a drowning-part detector as the paper "Drowning Detection Algorithm for
//! Intelligent Lifebuoy" does it (§IV.C), plus the standard detection metrics. Burn-free.
//!
//! - Label readers ([`labels`]): Pascal VOC XML as labelImg writes it, YOLO `.txt` and
//!   `.names`, with typed errors that name the file and line or element, and images paired
//!   with labels by file stem.
//! - [`split_dataset`]: the paper's seeded 8:1:1 train / validation / test split (§IV.B).
//! - [`VocMatching`]: VOC-style matching at an IoU threshold, then per class and overall
//!   TP/FP/FN with Precision (Eq. 1), Recall (Eq. 2) and F1 (Eq. 3) at a confidence
//!   threshold, VOC all-point AP and mAP@0.5, the PR curves and the F1-versus-threshold curve.
//! - [`coco_evaluate`]: COCO mAP@[.5:.95], matching pycocotools' `COCOeval` (bbox,
//!   `maxDets=100`, area `all`) to 1e-4 on a generated fixture set.
//! - [`evaluate_mot`] ([`mot`]): multi-object-tracking CLEAR MOT (MOTA, MOTP, switches) and
//!   IDF1, matching py-motmetrics 1.4.0 exactly on a generated fixture set.
//! - [`BinaryCounts`]: image-level drowning identification P/R/F1 (§V.A, Eq. 4 decides).
//! - [`write_curves`]: CSV files and PNG plots (plotters, no system fonts).
//! - [`EvaluationReport`]: the JSON and terminal table of the `evaluate` example.
//!
//! ```
//! use lifebuoy_eval::{EvalImage, GroundTruth, Prediction, VocMatching, coco_evaluate, CocoConfig};
//!
//! # fn main() -> lifebuoy_eval::Result<()> {
//! let images = vec![EvalImage {
//!     ground_truths: vec![GroundTruth::new(0, [10.0, 10.0, 50.0, 90.0])],
//!     predictions: vec![
//!         Prediction::new(0, 0.9, [12.0, 10.0, 50.0, 88.0]),
//!         Prediction::new(0, 0.3, [100.0, 10.0, 140.0, 90.0]),
//!     ],
//! }];
//! let matching = VocMatching::new(&images, 0.5)?;
//! let at = matching.counts(0.25)?.overall; // Eq. 1-3
//! assert_eq!((at.tp, at.fp, at.fn_), (1, 1, 0));
//! assert_eq!(at.precision(), 0.5);
//! assert_eq!(matching.average_precision().map, 1.0); // VOC all-point mAP@0.5
//! let coco = coco_evaluate(&images, CocoConfig::default())?;
//! assert!(coco.map < 1.0); // IoU 0.9 fails the 0.95 threshold
//! # Ok(())
//! # }
//! ```
//!
//! Inputs are plain pixel boxes `[xmin, ymin, xmax, ymax]` with class ids, so the crate
//! evaluates any detector; the `lifebuoy` crate's `evaluate` example feeds it the pipeline's
//! detections.

// Library code returns typed errors instead of panicking; tests may unwrap.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]
#![forbid(unsafe_code)]

pub mod coco;
pub mod curves;
pub mod error;
pub mod identification;
pub mod labels;
pub mod matching;
pub mod mot;
pub mod plot;
pub mod report;
pub mod split;
pub mod text;
pub mod types;

pub use coco::{
    CocoClassAp, CocoConfig, CocoSummary, coco_evaluate, coco_iou_thresholds,
    coco_recall_thresholds,
};
pub use curves::{interpolated_pr, write_curves};
pub use error::{EvalError, LabelErrorKind, Location, Result};
pub use identification::{BinaryCounts, image_is_positive};
pub use labels::{
    ClassNames, DatasetItem, ImageLabels, LabelConfig, LabelFormat, LabelWarning, OutOfImage,
    Pairing, UnknownClass, VocAnnotation, load_labels, pair_by_stem, parse_voc, parse_yolo,
    read_voc, read_yolo,
};
pub use lifebuoy_postprocess::BBox;
pub use matching::{
    ApSummary, ClassMatching, Counts, F1Point, Outcome, PrPoint, RankedPrediction, ThresholdCounts,
    VocMatching, default_thresholds, voc_ap,
};
pub use mot::{MotFrame, MotObject, MotSummary, evaluate_mot};
pub use report::{ClassReport, EvaluationReport, IdentificationReport, PrfReport};
pub use split::{SplitMix64, shuffle, split_dataset};
pub use types::{EvalImage, GroundTruth, Prediction, class_ids, validate};

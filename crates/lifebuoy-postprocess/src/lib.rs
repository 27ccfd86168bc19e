//! Non-maximum suppression for YOLO detectors, `no_std + alloc`, over plain slices.
//!
//! One entry point, [`nms`] (or [`nms_into`] to reuse memory), runs any of the methods of
//! [`NmsMethod`] on [`Candidate`]s (pixel `xyxy` box, score, class) and returns
//! [`Detection`]s, highest score first, ties by input index:
//!
//! - [`NmsMethod::Greedy`]: classic IoU NMS (torchvision `batched_nms`, ensemble-boxes `nms`,
//!   darknet `do_nms_sort`).
//! - [`NmsMethod::DarknetGreedy`] and [`NmsMethod::Diou`]: darknet's `greedynms` and `diounms`
//!   kinds, with darknet's arithmetic (`IoU - (d/c)^beta`, `pow` in double) and, given
//!   [`NmsConfig::reference_size`], darknet's relative coordinates, which change the answer for
//!   non-square images. [`NmsMethod::from_darknet_nms_kind`] maps a cfg's `nms_kind`.
//! - [`NmsMethod::SoftLinear`], [`NmsMethod::SoftGaussian`]: soft-NMS (Bodla et al. 2017).
//! - [`NmsMethod::WeightedDiou`]: the lifebuoy paper's weighted DIoU-NMS (§IV.A, "Drowning
//!   Detection Algorithm for Intelligent Lifebuoy"): DIoU-NMS decisions, and each kept box
//!   replaced by the mean of the boxes it suppressed and itself, because the lifebuoy ranges
//!   from the box itself.
//!
//! Per-class (default) or class-agnostic; darknet's multi-label boxes go through
//! [`expand_multilabel`]. CLI names (`greedy|diou|darknet|soft-linear|soft-gaussian|weighted-diou`)
//! parse with [`NmsMethodName`].
//!
//! ```
//! use lifebuoy_postprocess::{nms, BBox, Candidate, NmsConfig, NmsMethod};
//!
//! let candidates = [
//!     Candidate::new(BBox::new(100.0, 100.0, 200.0, 300.0), 0.9, 0),
//!     Candidate::new(BBox::new(104.0, 98.0, 206.0, 296.0), 0.8, 0), // same person
//!     Candidate::new(BBox::new(400.0, 120.0, 450.0, 220.0), 0.7, 0), // another one
//!     Candidate::new(BBox::new(101.0, 101.0, 201.0, 301.0), 0.2, 0), // below 0.25
//! ];
//! let config = NmsConfig {
//!     method: NmsMethod::weighted_diou(),
//!     reference_size: Some((1280.0, 720.0)), // darknet's relative coordinates
//!     ..NmsConfig::default()
//! };
//! let kept = nms(&candidates, &config)?;
//! assert_eq!(kept.iter().map(|d| d.index).collect::<Vec<_>>(), [0, 2]);
//! // The kept box is the mean of itself and the box it suppressed.
//! assert_eq!(kept[0].bbox, BBox::new(102.0, 99.0, 203.0, 298.0));
//! # Ok::<(), lifebuoy_postprocess::NmsError>(())
//! ```
//!
//! # Robustness
//! Every candidate is validated ([`BBox::validate`], finite score) and the config too
//! ([`NmsConfig::validate`]); bad input is an [`NmsError`] (or skipped, with
//! [`InvalidInput::Skip`]), never a panic, and no output score or coordinate is ever NaN.
//! Zero-area boxes are valid: their IoU with anything is 0, so they are kept (if above the score
//! threshold) and never suppress anything.
//!
//! # Complexity
//! With `n` candidates, `m` of them above the score threshold and `k` kept: `O(n)` validation,
//! one `O(m log m)` sort, an `O(m)` spatial grid per class, then each kept box examines only the
//! boxes in grid cells it can overlap. For YOLO-like candidate sets (clusters of overlapping
//! boxes) that is `O(m log m)` overall; the worst case (every box overlapping every other
//! without suppressing it) is the `O(m k)` of the classic algorithm. Soft-NMS adds an
//! `O(log m)` heap update per decayed score. Memory is `O(m)`.
//!
//! # Darknet compatibility
//! Darknet decisions follow AlexeyAB darknet's sources, cited where used: `src/box.c`
//! (`box_iou`, `box_diou`, `box_diounms`, `do_nms_sort`, `diounms_sort`, `nms_comparator_v3`),
//! `src/parser.c` (`nms_kind`, `beta_nms`), `src/detector.c` (`test_detector`: NMS threshold
//! `.45`, `do_nms_sort` vs `diounms_sort`), `src/yolo_layer.c` (`get_yolo_detections`:
//! `prob > thresh`, relative boxes).
//!
//! # Features
//! `std` (default) only enables `std` integration of the error type; the crate never needs
//! `std` (`cargo build --no-default-features` proves it).
#![no_std]
// `!(x > t)` is deliberate throughout: it sends NaN to the "no" branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod bbox;
mod candidate;
mod config;
mod error;
mod nms;

pub use bbox::{BBox, BoxDefect};
pub use candidate::{Candidate, Detection, expand_multilabel};
pub use config::{InvalidInput, NmsConfig, NmsMethod, NmsMethodName, Weighting};
pub use error::NmsError;
pub use nms::{NmsScratch, nms, nms_into};

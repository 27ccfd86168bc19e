//! Non-maximum suppression for YOLO detectors, `no_std + alloc`, over plain slices.
//!
//! One entry point, [`nms`] (or [`nms_into`] to reuse memory), runs any of the methods of
//! [`NmsMethod`] on [`Candidate`]s (pixel `xyxy` box, score, class) and returns
//! [`KeptCandidate`]s, highest score first, ties by input index:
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
//! With `n` candidates, `m` of them above the score threshold and `k` kept:
//! - `O(n)` validation and one stable radix sort of the `m` scores (`O(m)`; its last pass also
//!   groups the classes when they are few, otherwise a counting sort by class follows), so each
//!   class is a bucket already in processing order;
//! - per bucket, an `O(m)` multi-level spatial grid; each kept box then examines only the
//!   pending boxes in grid cells it can overlap, suppressed boxes leave the grid (amortised
//!   `O(1)`), so the work is `O(m + k + P)` with `P` the number of (kept, pending) pairs that
//!   actually overlap, which for YOLO-like sets (clusters of overlapping boxes) is a small
//!   multiple of `m`;
//! - the DIoU rules only evaluate darknet's double `pow` for pairs within 0.1% of the threshold
//!   (a cheap bound decides the others, with the same result);
//! - soft-NMS adds an `O(log m)` heap update per decayed score.
//!
//! The worst case, every box overlapping every other without suppressing it, is the classic
//! `O(m k)` (`O(m k log m)` for soft-NMS). Memory is `O(n)`, reusable across calls through
//! [`NmsScratch`]. Measured figures are in the crate's `README.md` (`cargo bench`).
//!
//! # Darknet compatibility
//! Darknet decisions follow AlexeyAB darknet's sources (the lineage of the Yolo-Fastest fork
//! that produced the project's reference outputs), cited where used: `src/box.c` (`box_iou`,
//! `box_diou`, `box_diounms`, `do_nms_sort`, `diounms_sort`, `nms_comparator_v3`),
//! `src/parser.c` (`parse_yolo`: `nms_kind`, `beta_nms`), `src/detector.c` (`test_detector`:
//! `float nms = .45`, `do_nms_sort` for `DEFAULT_NMS`, else `diounms_sort` with the last
//! layer's kind and `beta_nms`), `src/yolo_layer.c` (`get_yolo_detections`: `prob > thresh`,
//! relative boxes), `src/image.c` (`draw_detections_v3`: one line per class above threshold).
//! [`NmsConfig::darknet`] sets all of it up. What can differ, by design:
//! - exactly equal probabilities: darknet's order is whatever `qsort` leaves, this crate's is
//!   by input index;
//! - darknet evaluates its formulas on its own relative centre/size boxes, this crate on pixel
//!   corners divided by [`NmsConfig::reference_size`]: the criterion agrees to `f32` rounding
//!   (~1e-7), so only a pair within that of the threshold could be decided differently;
//! - an `nms_kind` darknet does not know is an error here, where darknet silently uses
//!   `DEFAULT_NMS` ([`NmsMethod::from_darknet_nms_kind`]).
//!
//! # Features
//! `std` (default) only enables `std` integration of the error type; the crate never needs
//! `std` (`cargo build --no-default-features` proves it).
//!
//! `serde` (off by default, still `no_std`: serde with `alloc` only) adds `Serialize` and
//! `Deserialize` to [`NmsConfig`], [`NmsMethod`], [`NmsMethodName`] (the CLI strings),
//! [`Weighting`] and [`InvalidInput`], `Serialize` to [`KeptCandidate`], and both to [`BBox`] (as the
//! array `[xmin, ymin, xmax, ymax]`). A loaded
//! configuration has passed its `validate`: an unknown key or an out-of-range value is an
//! error naming the key. See [`NmsConfig`] for the TOML form.
#![no_std]
#![deny(unsafe_code)]
// Library code returns typed errors instead of panicking; tests may unwrap.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
// `!(x > t)` is deliberate throughout: it sends NaN to the "no" branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod bbox;
mod candidate;
mod config;
pub mod darknet_defaults;
mod error;
mod nms;
#[cfg(test)]
mod test_util;

pub use bbox::{BBox, BoxDefect, Coord};
pub use candidate::{Candidate, KeptCandidate, expand_multilabel};
pub use config::{InvalidInput, NmsConfig, NmsMethod, NmsMethodName, Weighting};
pub use error::NmsError;
pub use nms::{NmsScratch, nms, nms_into};

//! # lifebuoy
//!
//! Drowning detection for an autonomous rescue lifebuoy, after "Drowning Detection Algorithm
//! for Intelligent Lifebuoy": a Darknet YOLO detector in pure Rust on Burn, the NMS family with
//! the paper's weighted DIoU-NMS, and the paper's ranging — identification (Eq. 4), bearing
//! (Eq. 5-6), distance (Eq. 7-10), temporal correction (Eq. 11-12 or Kalman) and speed levels.
//!
//! ```no_run
//! use lifebuoy::{ImageLimits, PipelineConfig, RescuePipeline, cpu_device, decode_image_file};
//!
//! # fn main() -> lifebuoy::Result<()> {
//! let mut pipeline = RescuePipeline::from_files(
//!     "yolov4-lifebuoy.cfg", "yolov4-lifebuoy.weights", None, PipelineConfig::default(), &cpu_device())?;
//! let frame = decode_image_file("frame.jpg", &ImageLimits::default())?; // size-capped decoding
//! let report = pipeline.process(&frame, 2.0, 0.1)?; // own speed 2 m/s, 100 ms since the last frame
//! if report.identified {
//!     println!("person at {:?} deg, {:?} m: {:?}", report.bearing_deg, report.distance_filtered_m, report.command);
//! }
//! # Ok(())
//! # }
//! ```
//!
//! The crates are re-exported as [`core`] (network, Darknet files), [`postprocess`] (NMS),
//! [`ranging`] and [`eval`] (datasets and detection metrics); the items a pipeline user needs
//! are re-exported at the root.

#![warn(missing_docs)]
#![forbid(unsafe_code)]
// Library code returns typed errors instead of panicking; tests may unwrap.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
// `Error` carries the file, line, layer and byte offsets a user needs to fix a model, and the
// fused kernels hand their input tensor back on `Err` for the fallback path: neither is on a
// hot path, so their size is not boxed away.
#![allow(clippy::result_large_err)]

pub mod autopilot;
pub mod classes;
pub mod config;
pub mod draw;
pub mod error;
pub mod live;
pub mod pipeline;
pub mod report;
pub mod source;
pub mod steering;

pub use lifebuoy_core as core;
pub use lifebuoy_eval as eval;
pub use lifebuoy_postprocess as postprocess;
pub use lifebuoy_ranging as ranging;

pub use classes::ClassNames;
pub use error::{Error, Result};
/// The `image` crate, whose `DynamicImage` the pipeline takes: a dependent needs no
/// `image` dependency of its own (and gets the same version).
pub use image;
pub use lifebuoy_core::{
    DarknetNetwork, DetectConfig, Detector, Device, ExecutionPolicy, IMAGE_EXTENSIONS, ImageLimits,
    Precision, ResizeMode, YoloNetwork, cpu_device, decode_image, decode_image_file,
};
pub use lifebuoy_postprocess::{BBox, NmsMethod, NmsMethodName};
pub use lifebuoy_ranging::{
    Camera, KalmanConfig, RangingConfig, RealSizeTable, SpeedCommand, SpeedConfig, SpeedLevel,
    TemporalConfig,
};
pub use live::{FrameRecord, JSONL_SCHEMA_VERSION, LiveConfig, LoopStats, RescueLoop};
pub use pipeline::{
    Detection, FrameReport, NmsChoice, PersonReport, PipelineConfig, RescuePipeline,
};
pub use report::ImageReport;
pub use source::{
    FfmpegSource, FolderSource, Frame, FrameFault, FrameSource, RawFormat, RawSource, SourceError,
};
pub use steering::Steering;

/// The README's Rust snippets, compiled and run as doctests against this crate alone.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

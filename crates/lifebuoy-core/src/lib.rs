//! lifebuoy-core: Darknet-compatible YOLO networks in Burn.
//!
//! Load any YOLOv4-family Darknet `.cfg` + `.weights` pair and run it with darknet's own
//! semantics (preprocessing, forward pass, `[yolo]` decoding), or build the lifebuoy paper's
//! improved 4-head YOLOv4 as typed Burn modules.

#![warn(missing_docs)]
// Library code returns typed errors instead of panicking; tests may unwrap.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
// `Error` carries the file, line, layer and byte offsets a user needs to fix a model, and the
// fused kernels hand their input tensor back on `Err` for the fallback path: neither is on a
// hot path, so their size is not boxed away.
#![allow(clippy::result_large_err)]
// The CPU kernels (and the two affinity calls of `affinity`) are the only unsafe code of the
// project: every unsafe operation sits in its own block with the reason it is sound.
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

/// The Darknet file formats (`lifebuoy-darknet`): cfg, typed layers, weights, names.
pub use lifebuoy_darknet as darknet;
mod affinity;
pub mod decode;
pub mod detector;
pub mod error;
pub mod graph;
pub mod nn;
pub mod npy;
pub mod preprocess;
pub mod yolov4;

pub use affinity::pinned_thread_pool;
pub use detector::{DetectConfig, Detector, ImageCandidates, YoloNetwork};
pub use error::{CfgError, Error, InputError, Result, WeightsError};
pub use graph::{DarknetNetwork, ExecutionPolicy};
pub use nn::Precision;
pub use preprocess::{IMAGE_EXTENSIONS, ImageLimits, ResizeMode, decode_image, decode_image_file};
/// The rayon crate, whose `ThreadPool` an [`ExecutionPolicy`] takes.
pub use rayon;

/// Burn types users need to drive the detector.
pub use burn::tensor::{Device, Tensor, TensorData};

/// The CPU device this crate was built for: burn-flex by default, or the deprecated
/// burn-ndarray when built with `--no-default-features --features ndarray`.
///
/// Prefer this to `Device::default()`, which picks a GPU backend whenever one is compiled in
/// (and panics on an unknown `BURN_DEVICE` environment variable).
#[cfg(feature = "flex")]
pub fn cpu_device() -> Device {
    Device::flex()
}

/// The CPU device this crate was built for (burn-ndarray build).
#[cfg(all(not(feature = "flex"), feature = "ndarray"))]
#[allow(deprecated)]
pub fn cpu_device() -> Device {
    Device::ndarray()
}

/// The crate README's Rust snippets, compiled (and run where they can) as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

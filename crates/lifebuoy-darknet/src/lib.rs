//! lifebuoy-darknet: the Darknet file formats, free of any tensor library.
//!
//! - [`cfg`](mod@cfg): the `.cfg` text → sections with line numbers ([`parse_cfg`]);
//! - [`layers`] and the per-section parsers behind them: typed layer specs with shapes,
//!   parameter counts, BFLOPs and darknet's layer table ([`NetworkSpec`]), within resource
//!   [`Limits`] checked before anything large is allocated;
//! - [`weights`]: the `.weights` binary (header, exact size check, darknet's float order,
//!   batch-norm folding) and its writer;
//! - [`writer`]: cfg text from typed sections ([`CfgWriter`]);
//! - [`names`]: `.names` class lists ([`ClassNames`]);
//! - [`random`]: deterministic random weights for a cfg, and the project's PRNG
//!   ([`SplitMix64`]).
//!
//! Every error names the line, layer, option or byte offset it is about ([`CfgError`],
//! [`WeightsError`]). `lifebuoy-core` runs these networks with Burn; this crate is what a
//! tool needs to read, check, summarise or write darknet models without it.
//!
//! ```
//! use lifebuoy_darknet::NetworkSpec;
//! let spec = NetworkSpec::from_cfg(
//!     "[net]\nwidth=32\nheight=32\nchannels=3\n\
//!      [convolutional]\nfilters=18\nsize=3\npad=1\nactivation=leaky\n\
//!      [yolo]\nmask=0,1,2\nanchors=1,2,3,4,5,6\nclasses=1\nnum=3\n",
//! )?;
//! assert_eq!(spec.layers[0].output.to_string(), "32 x 32 x 18");
//! assert_eq!(spec.parameter_count(), 18 + 18 * 3 * 3 * 3);
//! # Ok::<(), lifebuoy_darknet::CfgError>(())
//! ```

#![warn(missing_docs)]
#![forbid(unsafe_code)]
// Library code returns typed errors instead of panicking; tests may unwrap.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
// `CfgError` and `WeightsError` carry the line, layer and byte offsets a user needs to fix a
// model; they are not on a hot path.
#![allow(clippy::result_large_err)]

pub mod cfg;
pub mod error;
pub mod layers;
pub mod names;
mod parse;
pub mod random;
pub mod weights;
pub mod writer;

pub use cfg::{CfgOption, CfgSection, parse_cfg, parse_cfg_bytes};
pub use error::{CfgError, InputShapeError, NamesError, WeightsError};
pub use layers::{
    Activation, ConvSpec, DarknetNmsKind, Layer, LayerKind, Limits, MaxPoolSpec, NetSpec,
    NetworkSpec, ParseConfig, RouteSpec, ScaleChannelsSpec, Shape, ShortcutSpec, UnusedOption,
    UpsampleSpec, YoloSpec,
};
pub use names::ClassNames;
pub use random::SplitMix64;
pub use weights::{
    ConvWeights, ConvWeightsReader, FoldedConv, WeightsHeader, read_conv_weights, write_weights,
};
pub use writer::CfgWriter;

/// The crate README's Rust snippets, compiled (and run where they can) as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

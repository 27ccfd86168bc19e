//! Darknet file formats: the `.cfg` text, its typed layers, and the `.weights` binary.

pub mod cfg;
pub mod layers;
pub mod random;
pub mod weights;
pub mod writer;

pub use cfg::{CfgOption, CfgSection, parse_cfg, parse_cfg_bytes};
pub use layers::{
    Activation, ConvSpec, DarknetNmsKind, Layer, LayerKind, Limits, MaxPoolSpec, NetSpec,
    NetworkSpec, ParseOptions, RouteSpec, ScaleChannelsSpec, Shape, ShortcutSpec, UnusedOption,
    UpsampleSpec, YoloSpec,
};
pub use weights::{
    ConvWeights, ConvWeightsReader, FoldedConv, WeightsHeader, read_conv_weights, write_weights,
};
pub use writer::CfgWriter;

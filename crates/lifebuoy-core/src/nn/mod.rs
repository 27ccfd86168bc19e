//! Building blocks shared by every network: the conv block (conv + folded batch norm +
//! activation), darknet's activations and its pooling, upsampling and routing operations.

pub mod activation;
#[cfg(all(feature = "flex", target_arch = "x86_64"))]
pub mod amx;
pub mod buffers;
pub mod conv;
pub mod cpu;
#[cfg(feature = "flex")]
pub mod cpu_conv;
#[cfg(feature = "flex")]
pub mod cpu_ops;
pub mod ops;
pub mod source;

pub use activation::activate;
pub use conv::{ConvBlock, ConvBlockConfig, Precision};
pub use source::{ConvSource, DarknetWeights, RandomInit};

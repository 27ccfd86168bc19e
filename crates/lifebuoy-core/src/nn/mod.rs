//! Building blocks shared by every network: the conv block (conv + folded batch norm +
//! activation), darknet's activations and its pooling, upsampling and routing operations.
//!
//! The CPU kernels behind them (fused convolutions, bf16 on AMX or AVX-512 BF16, the bf16
//! feature maps between bf16 layers, the buffer pool, the single-pass
//! route/shortcut/upsample) are private to this crate: they take raw geometries and slices,
//! check them once per call, and are reached only through the tensor-level blocks here.

pub mod activation;
pub(crate) mod buffers;
pub mod conv;
mod cpu;
#[cfg(all(feature = "flex", target_arch = "x86_64"))]
mod cpu_bf16;
#[cfg(feature = "flex")]
mod cpu_conv;
#[cfg(all(feature = "flex", target_arch = "x86_64"))]
mod cpu_depthwise_blocked;
#[cfg(feature = "flex")]
pub(crate) mod cpu_maps;
#[cfg(feature = "flex")]
mod cpu_ops;
#[cfg(all(feature = "flex", target_arch = "x86_64"))]
mod cpu_winograd;
pub mod ops;
pub mod source;

pub use activation::activate;
pub use conv::{ConvBlock, ConvBlockConfig, Precision};
pub(crate) use cpu::is_flex as is_cpu_tensor;
pub use source::{ConvSource, DarknetWeights, RandomInit};

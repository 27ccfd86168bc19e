//! The convolution block every darknet network is built of: convolution with batch norm
//! folded in (so it has a bias), then an activation.

use burn::module::{Module, Param};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::prelude::*;
use burn::tensor::Distribution;

use crate::darknet::{Activation, FoldedConv};
use crate::nn::activate;

/// Configuration of a [`ConvBlock`].
#[derive(Config, Debug, PartialEq)]
pub struct ConvBlockConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels (`filters`).
    pub filters: usize,
    /// Kernel size.
    pub size: usize,
    /// Stride `[y, x]`.
    #[config(default = "[1, 1]")]
    pub stride: [usize; 2],
    /// Zero padding on every side.
    #[config(default = 0)]
    pub padding: usize,
    /// Dilation.
    #[config(default = 1)]
    pub dilation: usize,
    /// Channel groups.
    #[config(default = 1)]
    pub groups: usize,
    /// Activation.
    #[config(default = "Activation::Linear")]
    pub activation: Activation,
}

impl ConvBlockConfig {
    /// darknet's `pad=1` convention: a "same" block of kernel `size` and `stride`.
    pub fn same(
        in_channels: usize,
        filters: usize,
        size: usize,
        stride: usize,
        activation: Activation,
    ) -> Self {
        Self::new(in_channels, filters, size)
            .with_stride([stride, stride])
            .with_padding(size / 2)
            .with_activation(activation)
    }

    /// Kernel shape `[filters, in_channels / groups, size, size]`.
    pub fn kernel_shape(&self) -> [usize; 4] {
        [
            self.filters,
            self.in_channels / self.groups,
            self.size,
            self.size,
        ]
    }

    /// A block with small random weights (for tests, benchmarks and shape checks).
    pub fn init(&self, device: &Device) -> ConvBlock {
        let fan_in = (self.in_channels / self.groups * self.size * self.size).max(1) as f64;
        let bound = (1.0 / fan_in).sqrt();
        let weight = Tensor::random(
            self.kernel_shape(),
            Distribution::Uniform(-bound, bound),
            device,
        );
        let bias = Tensor::zeros([self.filters], device);
        self.build(weight, bias)
    }

    /// A block with the given folded weights (darknet order, OIHW).
    pub fn init_with(&self, folded: FoldedConv, device: &Device) -> ConvBlock {
        let weight = Tensor::from_data(TensorData::new(folded.kernel, self.kernel_shape()), device);
        let bias = Tensor::from_data(TensorData::new(folded.bias, [self.filters]), device);
        self.build(weight, bias)
    }

    /// A block with empty tensors, for code that only needs the module structure.
    pub(crate) fn placeholder(&self, device: &Device) -> ConvBlock {
        self.build(
            Tensor::zeros([0, 0, 0, 0], device),
            Tensor::zeros([0], device),
        )
    }

    fn build(&self, weight: Tensor<4>, bias: Tensor<1>) -> ConvBlock {
        let p = self.padding;
        let conv = Conv2d {
            weight: Param::from_tensor(weight),
            bias: Some(Param::from_tensor(bias)),
            stride: self.stride,
            kernel_size: [self.size, self.size],
            dilation: [self.dilation, self.dilation],
            groups: self.groups,
            padding: PaddingConfig2d::Explicit(p, p, p, p),
        };
        ConvBlock {
            conv,
            activation: self.activation,
            #[cfg(all(feature = "flex", target_arch = "x86_64"))]
            bf16: None,
        }
    }
}

/// Arithmetic of the fused CPU convolutions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    /// f32 throughout (darknet's arithmetic; the default).
    #[default]
    F32,
    /// Weights and inputs of each convolution rounded to bf16, products summed in f32, on
    /// Intel AMX (`tdpbf16ps`) or, without it, AVX-512 BF16 (`vdpbf16ps`: Cooper Lake, AMD
    /// Zen 4 and later). On AVX-512 BF16 the stride-1 3x3 convolutions of large enough maps
    /// run by Winograd's F(2x2, 3x3), their transformed inputs and kernels rounded to bf16
    /// instead (the first pass makes each such block's transformed kernels, 16/9 the size of
    /// its bf16 weights, kept with them). In a [`crate::DarknetNetwork`] the feature maps
    /// that only bf16 convolutions read (directly or through routes, shortcuts and
    /// upsampling) are kept in bf16 too: the layer that writes one rounds it once, after bias
    /// and activation (where the next convolution would have rounded its input), so a map
    /// takes half the bytes to write and read; a shortcut of such maps adds them in f32 and
    /// rounds the sum. An explicit opt-in: faster on large networks, with the accuracy cost
    /// measured in the README. Depthwise convolutions and every other layer stay f32.
    Bf16,
}

impl Precision {
    /// Whether this precision can run here: always for [`Precision::F32`]; for
    /// [`Precision::Bf16`], an x86_64 CPU with AMX-BF16 whose OS grants the tile state (Linux)
    /// or with AVX-512 BF16, with the `flex` backend compiled in.
    pub fn is_available(self) -> bool {
        match self {
            Precision::F32 => true,
            #[cfg(all(feature = "flex", target_arch = "x86_64"))]
            Precision::Bf16 => crate::nn::cpu_bf16::available(),
            #[cfg(not(all(feature = "flex", target_arch = "x86_64")))]
            Precision::Bf16 => false,
        }
    }
}

/// Convolution (with folded batch norm and bias) followed by an activation.
#[derive(Module, Debug)]
pub struct ConvBlock {
    /// The convolution, bias included.
    pub conv: Conv2d,
    /// The activation.
    #[module(skip)]
    pub activation: Activation,
    /// The weights rounded to bf16 when this block runs in [`Precision::Bf16`].
    #[cfg(all(feature = "flex", target_arch = "x86_64"))]
    #[module(skip)]
    bf16: Option<std::sync::Arc<crate::nn::cpu_bf16::PackedBf16>>,
}

/// Fewest output channels a convolution runs in bf16 with. A bf16 convolution rounds its
/// input to bf16 once per job, work that its output channels share: under 32 of them that cost
/// as much as the bf16 products saved. On the Zen 4 VM (AVX-512 BF16, per layer, f32 and bf16
/// passes alternating) yolo-fastest-1.1's 1x1 projections to 4-24 channels took 1.06-1.52x
/// their f32 time in bf16, its expansions to 32-96 channels 0.74-0.87x.
pub const BF16_MIN_OUT_CHANNELS: usize = 32;

/// Fewest products per output (`in_c * k * k`) a convolution runs in bf16 with. Every output
/// of a bf16 convolution pays for its column pairs' packing and its f32 sums' store whatever
/// its depth; under 32 products the f32 kernels, which read their input as it is, are faster.
/// On the Zen 4 VM (AVX-512 BF16, per layer, f32 and bf16 passes alternating, 40 rounds)
/// yolo-fastest-1.1's 1x1 expansions from 8 channels took 1.17-1.73x their f32 time in bf16
/// (to 32 channels at 80 x 80, to 48 at 40 x 40), from 24 channels (to 136 at 20 x 20) 1.30x,
/// from 16 (to 96 at 40 x 40) 0.97-1.10x.
pub const BF16_MIN_DEPTH: usize = 32;

impl ConvBlock {
    /// Sets the arithmetic of this block's fused CPU convolution and returns the one in effect:
    /// [`Precision::Bf16`] needs AMX or AVX-512 BF16, an ungrouped, undilated block on flex,
    /// at least [`BF16_MIN_OUT_CHANNELS`] output channels and [`BF16_MIN_DEPTH`] products per
    /// output, otherwise the block stays
    /// [`Precision::F32`]. The bf16 weights are a copy taken now: call this again after
    /// changing the weights.
    pub fn set_precision(&mut self, precision: Precision) -> Precision {
        #[cfg(all(feature = "flex", target_arch = "x86_64"))]
        {
            self.bf16 = None;
            let [out_c, in_c, k, k2] = self.conv.weight.dims();
            if precision == Precision::Bf16
                && precision.is_available()
                && self.conv.groups == 1
                && self.conv.dilation == [1, 1]
                && out_c >= BF16_MIN_OUT_CHANNELS
                && in_c * k * k2 >= BF16_MIN_DEPTH
            {
                let weight = self.conv.weight.val().into_data();
                if let Ok(values) = weight.as_slice::<f32>() {
                    self.bf16 = (k == k2)
                        .then(|| crate::nn::cpu_bf16::PackedBf16::new(values, out_c, in_c, k))
                        .flatten()
                        .map(std::sync::Arc::new);
                }
            }
            if self.bf16.is_some() {
                return Precision::Bf16;
            }
        }
        let _ = precision;
        Precision::F32
    }

    /// The arithmetic of this block's fused CPU convolution (see [`Self::set_precision`]).
    pub fn precision(&self) -> Precision {
        #[cfg(all(feature = "flex", target_arch = "x86_64"))]
        if self.bf16.is_some() {
            return Precision::Bf16;
        }
        Precision::F32
    }

    /// `[batch, in_channels, h, w]` → `[batch, filters, h', w']`.
    ///
    /// On the flex CPU backend, undilated ungrouped blocks run as one fused tiled
    /// im2col + GEMM + bias + activation pass (stride-1 3x3 ones on large enough maps as a
    /// fused Winograd F(2x2, 3x3) pass, on x86-64 with AVX2 and FMA), and depthwise blocks as a
    /// fused direct
    /// convolution (the crate-private fused kernels); otherwise Burn's convolution followed by
    /// [`activate`].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.forward_map(x, false)
    }

    /// [`Self::forward`], also of a bf16 map (`cpu_maps`: what the network passes between
    /// bf16 layers), giving a bf16 map where `bf16_out` is set and the block runs in bf16 on
    /// flex (otherwise f32).
    pub(crate) fn forward_map(&self, x: Tensor<4>, bf16_out: bool) -> Tensor<4> {
        let x = if self.precision() == Precision::Bf16 {
            x
        } else {
            crate::nn::ops::widened(x)
        };
        let _ = bf16_out;
        #[cfg(feature = "flex")]
        let x = match (&self.conv.bias, &self.conv.padding) {
            (Some(bias), PaddingConfig2d::Explicit(t, l, b, r))
                if self.conv.dilation == [1, 1] && t == l && t == b && t == r =>
            {
                let (weight, bias) = (self.conv.weight.val(), bias.val());
                let fused = if self.conv.groups == 1 {
                    #[cfg(target_arch = "x86_64")]
                    let bf16 = self.bf16.as_deref();
                    #[cfg(not(target_arch = "x86_64"))]
                    let bf16 = None;
                    crate::nn::cpu_conv::conv_block(
                        x,
                        &weight,
                        &bias,
                        self.conv.stride,
                        *t,
                        self.activation,
                        bf16,
                        bf16_out,
                    )
                } else {
                    crate::nn::cpu_conv::depthwise_block(
                        x,
                        &weight,
                        &bias,
                        self.conv.stride,
                        *t,
                        self.activation,
                    )
                };
                match fused {
                    Ok(y) => return y,
                    Err(x) => x,
                }
            }
            _ => x,
        };
        activate(
            self.conv.forward(crate::nn::ops::widened(x)),
            self.activation,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// bf16 takes blocks with enough output channels and products per output only (where
    /// bf16 is available at all); going back to f32 always works.
    #[test]
    fn bf16_needs_enough_output_channels_and_depth() {
        let device = crate::cpu_device();
        // (input channels, kernel size, filters): depths 8-288 (the 3x3 kernels' 9 products per
        // channel count), filters around the threshold.
        let mut cases: Vec<(usize, usize, usize)> =
            [1, 16, BF16_MIN_OUT_CHANNELS - 1, BF16_MIN_OUT_CHANNELS, 96]
                .map(|filters| (48, 1, filters))
                .to_vec();
        cases.extend([
            (8, 1, 48),
            (24, 1, 136),
            (31, 1, 64),
            (32, 1, 64),
            (3, 3, 64),
            (4, 3, 64),
        ]);
        for (in_c, k, filters) in cases {
            let mut block =
                ConvBlockConfig::same(in_c, filters, k, 1, Activation::Leaky).init(&device);
            let enough = filters >= BF16_MIN_OUT_CHANNELS && in_c * k * k >= BF16_MIN_DEPTH;
            let want = if Precision::Bf16.is_available() && enough {
                Precision::Bf16
            } else {
                Precision::F32
            };
            let case = format!("{in_c} channels, {k} x {k}, {filters} filters");
            assert_eq!(block.set_precision(Precision::Bf16), want, "{case}");
            assert_eq!(block.precision(), want, "{case}");
            assert_eq!(block.set_precision(Precision::F32), Precision::F32);
        }
    }
}

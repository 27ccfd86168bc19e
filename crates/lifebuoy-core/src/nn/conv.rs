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
}

impl ConvBlock {
    /// `[batch, in_channels, h, w]` → `[batch, filters, h', w']`.
    ///
    /// On the flex CPU backend, undilated ungrouped blocks run as one fused tiled
    /// im2col + GEMM + bias + activation pass, and depthwise blocks as a fused direct
    /// convolution ([`crate::nn::cpu_conv`]); otherwise Burn's convolution followed by
    /// [`activate`].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        #[cfg(feature = "flex")]
        let x = match (&self.conv.bias, &self.conv.padding) {
            (Some(bias), PaddingConfig2d::Explicit(t, l, b, r))
                if self.conv.dilation == [1, 1] && t == l && t == b && t == r =>
            {
                let (weight, bias) = (self.conv.weight.val(), bias.val());
                let fused = if self.conv.groups == 1 {
                    crate::nn::cpu_conv::conv_block(
                        x,
                        &weight,
                        &bias,
                        self.conv.stride,
                        *t,
                        self.activation,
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
        activate(self.conv.forward(x), self.activation)
    }
}

//! The YOLO detection head: a 3x3 conv then a linear 1x1 conv to `anchors * (5 + classes)`
//! channels, which a `[yolo]` layer decodes.

use burn::prelude::*;

use crate::darknet::{Activation, CfgWriter, ConvSpec};
use crate::error::WeightsError;
use crate::nn::{ConvBlock, ConvSource};
use crate::yolov4::blocks::{conv_bn, conv_layer};

/// Config of [`YoloHead`].
#[derive(Config, Debug)]
pub struct YoloHeadConfig {
    /// Input channels (the PAN level's width).
    pub in_channels: usize,
    /// Anchors of this head.
    pub anchors: usize,
    /// Classes.
    pub classes: usize,
}

/// conv 3x3 (twice the input width, leaky, BN) → conv 1x1 (linear, with bias, no BN).
#[derive(Module, Debug)]
pub struct YoloHead {
    /// The 3x3 conv.
    pub conv: ConvBlock,
    /// The output conv.
    pub output: ConvBlock,
}

impl YoloHeadConfig {
    /// Output channels: `anchors * (5 + classes)`.
    pub fn out_channels(&self) -> usize {
        self.anchors * (5 + self.classes)
    }

    /// Builds the head and writes its two conv sections (the caller writes the `[yolo]`).
    pub fn init_with(
        &self,
        source: &mut impl ConvSource,
        cfg: &mut CfgWriter,
    ) -> Result<YoloHead, WeightsError> {
        let (conv, _) = conv_layer(
            &conv_bn(2 * self.in_channels, 3, 1, Activation::Leaky),
            self.in_channels,
            source,
            cfg,
        )?;
        let out = ConvSpec {
            batch_normalize: false,
            ..conv_bn(self.out_channels(), 1, 1, Activation::Linear)
        };
        let (output, _) = conv_layer(&out, 2 * self.in_channels, source, cfg)?;
        Ok(YoloHead { conv, output })
    }
}

impl YoloHead {
    /// `[b, in_channels, h, w]` → raw head `[b, anchors * (5 + classes), h, w]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.output.forward(self.conv.forward(x))
    }
}

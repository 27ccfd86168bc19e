//! The YOLOv4 neck: SPP on the stride-32 features, then PAN — a top-down path (upsample and
//! fuse with the backbone's lateral features) and a bottom-up path (stride-2 convs fusing back).

use burn::prelude::*;

use crate::darknet::{Activation, CfgWriter};
use crate::error::WeightsError;
use crate::nn::ops::{darknet_max_pool, upsample_nearest};
use crate::nn::{ConvBlock, ConvSource};
use crate::yolov4::blocks::{ConvStack, ConvStackConfig, conv_bn, conv_layer};

/// Config of [`Spp`].
#[derive(Config, Debug)]
pub struct SppConfig {
    /// Input channels (the backbone's 1024).
    pub in_channels: usize,
    /// Width of the block (512).
    pub channels: usize,
}

/// Spatial pyramid pooling between two three-conv stacks: max-pools of 5, 9 and 13 (stride 1,
/// same size) concatenated `[13, 9, 5, input]` as in `yolov4.cfg`.
#[derive(Module, Debug)]
pub struct Spp {
    /// 1x1, 3x3, 1x1 before the pools.
    pub before: ConvStack,
    /// 1x1, 3x3, 1x1 after the concatenation.
    pub after: ConvStack,
}

impl SppConfig {
    /// Builds the block and writes its cfg sections.
    pub fn init_with(
        &self,
        source: &mut impl ConvSource,
        cfg: &mut CfgWriter,
    ) -> Result<Spp, WeightsError> {
        let before =
            ConvStackConfig::new(self.in_channels, self.channels, 3).init_with(source, cfg)?;
        let input = cfg.last();
        let p5 = cfg.maxpool(5, 1);
        cfg.route(&[input]);
        let p9 = cfg.maxpool(9, 1);
        cfg.route(&[input]);
        let p13 = cfg.maxpool(13, 1);
        cfg.route(&[p13, p9, p5, input]);
        let after =
            ConvStackConfig::new(4 * self.channels, self.channels, 3).init_with(source, cfg)?;
        Ok(Spp { before, after })
    }
}

impl Spp {
    /// `[b, in_channels, h, w]` → `[b, channels, h, w]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = self.before.forward(x);
        let pool = |size: usize| darknet_max_pool(x.clone(), size, [1, 1], size - 1);
        let pooled = Tensor::cat(vec![pool(13), pool(9), pool(5), x.clone()], 1);
        self.after.forward(pooled)
    }
}

/// Config of [`TopDownLevel`].
#[derive(Config, Debug)]
pub struct TopDownLevelConfig {
    /// Channels of the coarser level's output.
    pub coarse_channels: usize,
    /// Channels of the backbone feature at this level.
    pub lateral_channels: usize,
    /// Width of this level.
    pub channels: usize,
}

/// One top-down PAN step: reduce and upsample the coarser output, reduce the backbone feature,
/// concatenate `[lateral, upsampled]`, then a five-conv stack.
#[derive(Module, Debug)]
pub struct TopDownLevel {
    /// 1x1 conv on the coarser output before upsampling.
    pub reduce: ConvBlock,
    /// 1x1 conv on the backbone's lateral feature.
    pub lateral: ConvBlock,
    /// Five-conv stack after the concatenation.
    pub fuse: ConvStack,
}

impl TopDownLevelConfig {
    /// Builds the level and writes its cfg sections; `coarse` and `lateral` are the darknet
    /// layer indices of its two inputs.
    pub fn init_with(
        &self,
        coarse: usize,
        lateral: usize,
        source: &mut impl ConvSource,
        cfg: &mut CfgWriter,
    ) -> Result<TopDownLevel, WeightsError> {
        let c = self.channels;
        if coarse != cfg.last() {
            cfg.route(&[coarse]);
        }
        let (reduce, _) = conv_layer(
            &conv_bn(c, 1, 1, Activation::Leaky),
            self.coarse_channels,
            source,
            cfg,
        )?;
        let up = cfg.upsample(2);
        cfg.route(&[lateral]);
        let (lateral, lateral_layer) = conv_layer(
            &conv_bn(c, 1, 1, Activation::Leaky),
            self.lateral_channels,
            source,
            cfg,
        )?;
        cfg.route(&[lateral_layer, up]);
        let fuse = ConvStackConfig::new(2 * c, c, 5).init_with(source, cfg)?;
        Ok(TopDownLevel {
            reduce,
            lateral,
            fuse,
        })
    }
}

impl TopDownLevel {
    /// coarse `[b, coarse_channels, h/2, w/2]`, lateral `[b, lateral_channels, h, w]` →
    /// `[b, channels, h, w]`.
    pub fn forward(&self, coarse: Tensor<4>, lateral: Tensor<4>) -> Tensor<4> {
        let up = upsample_nearest(self.reduce.forward(coarse), 2, 1.0);
        let lateral = self.lateral.forward(lateral);
        self.fuse.forward(Tensor::cat(vec![lateral, up], 1))
    }
}

/// Config of [`BottomUpLevel`].
#[derive(Config, Debug)]
pub struct BottomUpLevelConfig {
    /// Channels of the finer level's output.
    pub fine_channels: usize,
    /// Width of this (coarser) level; its top-down output has the same width.
    pub channels: usize,
}

/// One bottom-up PAN step: a 3x3 stride-2 conv on the finer output, concatenated
/// `[down, top_down]` with this level's top-down output, then a five-conv stack.
#[derive(Module, Debug)]
pub struct BottomUpLevel {
    /// 3x3 stride-2 conv.
    pub down: ConvBlock,
    /// Five-conv stack after the concatenation.
    pub fuse: ConvStack,
}

impl BottomUpLevelConfig {
    /// Builds the level and writes its cfg sections; `fine` and `top_down` are the darknet
    /// layer indices of its inputs.
    pub fn init_with(
        &self,
        fine: usize,
        top_down: usize,
        source: &mut impl ConvSource,
        cfg: &mut CfgWriter,
    ) -> Result<BottomUpLevel, WeightsError> {
        let c = self.channels;
        if fine != cfg.last() {
            cfg.route(&[fine]);
        }
        let (down, down_layer) = conv_layer(
            &conv_bn(c, 3, 2, Activation::Leaky),
            self.fine_channels,
            source,
            cfg,
        )?;
        cfg.route(&[down_layer, top_down]);
        let fuse = ConvStackConfig::new(2 * c, c, 5).init_with(source, cfg)?;
        Ok(BottomUpLevel { down, fuse })
    }
}

impl BottomUpLevel {
    /// fine `[b, fine_channels, 2h, 2w]`, top_down `[b, channels, h, w]` → `[b, channels, h, w]`.
    pub fn forward(&self, fine: Tensor<4>, top_down: Tensor<4>) -> Tensor<4> {
        let down = self.down.forward(fine);
        self.fuse.forward(Tensor::cat(vec![down, top_down], 1))
    }
}

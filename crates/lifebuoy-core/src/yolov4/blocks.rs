//! The repeated pieces of YOLOv4: the CSP residual block, the CSP stage, and the five-conv
//! stack of the neck. Each config builds its blocks in darknet order through a
//! [`ConvSource`] and writes the equivalent cfg sections through a [`CfgWriter`].

use burn::prelude::*;

use crate::darknet::{Activation, CfgWriter, ConvSpec};
use crate::error::WeightsError;
use crate::nn::{ConvBlock, ConvSource};

/// A darknet "CBL"/"CBM" block: conv + batch norm + activation, padded to keep the size.
pub fn conv_bn(filters: usize, size: usize, stride: usize, activation: Activation) -> ConvSpec {
    ConvSpec {
        filters,
        size,
        stride_x: stride,
        stride_y: stride,
        dilation: 1,
        padding: size / 2,
        groups: 1,
        batch_normalize: true,
        activation,
    }
}

/// Builds one conv and writes its cfg section; returns the block and its layer index.
pub(crate) fn conv_layer(
    spec: &ConvSpec,
    in_channels: usize,
    source: &mut impl ConvSource,
    cfg: &mut CfgWriter,
) -> Result<(ConvBlock, usize), WeightsError> {
    let block = source.conv(spec, in_channels)?;
    Ok((block, cfg.conv(spec)))
}

/// Config of a [`ResidualBlock`].
#[derive(Config, Debug)]
pub struct ResidualBlockConfig {
    /// Input and output channels.
    pub channels: usize,
    /// Channels of the 1x1 bottleneck.
    pub hidden: usize,
}

/// `x + conv3x3(conv1x1(x))` (darknet: two convs and a `[shortcut] from=-3`).
#[derive(Module, Debug)]
pub struct ResidualBlock {
    /// 1x1 reduction.
    pub reduce: ConvBlock,
    /// 3x3 expansion back to `channels`.
    pub expand: ConvBlock,
}

impl ResidualBlockConfig {
    /// Builds the block in darknet order and writes its three cfg sections after layer `input`.
    pub fn init_with(
        &self,
        input: usize,
        source: &mut impl ConvSource,
        cfg: &mut CfgWriter,
    ) -> Result<ResidualBlock, WeightsError> {
        let (reduce, _) = conv_layer(
            &conv_bn(self.hidden, 1, 1, Activation::Mish),
            self.channels,
            source,
            cfg,
        )?;
        let (expand, _) = conv_layer(
            &conv_bn(self.channels, 3, 1, Activation::Mish),
            self.hidden,
            source,
            cfg,
        )?;
        cfg.shortcut(input);
        Ok(ResidualBlock { reduce, expand })
    }
}

impl ResidualBlock {
    /// `[b, channels, h, w]` → `[b, channels, h, w]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.expand.forward(self.reduce.forward(x.clone()));
        x + y
    }
}

/// Config of a [`CspStage`].
#[derive(Config, Debug)]
pub struct CspStageConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels (after the transition conv).
    pub out_channels: usize,
    /// Channels of each of the two CSP parts.
    pub part_channels: usize,
    /// Bottleneck channels inside the residual blocks.
    pub block_hidden: usize,
    /// Number of residual blocks.
    pub blocks: usize,
}

/// A cross-stage-partial stage of CSPDarknet53: a stride-2 conv, then the feature map split
/// into a bypass part and a main part that runs through residual blocks, concatenated
/// `[main, bypass]` and mixed by a 1x1 transition conv.
#[derive(Module, Debug)]
pub struct CspStage {
    /// 3x3 stride-2 downsampling.
    pub down: ConvBlock,
    /// 1x1 conv of the bypass part.
    pub bypass: ConvBlock,
    /// 1x1 conv entering the main part.
    pub main_in: ConvBlock,
    /// Residual blocks of the main part.
    pub blocks: Vec<ResidualBlock>,
    /// 1x1 conv leaving the main part.
    pub main_out: ConvBlock,
    /// 1x1 transition conv after the concatenation.
    pub transition: ConvBlock,
}

impl CspStageConfig {
    /// Builds the stage in darknet order and writes its cfg sections (after the last layer).
    pub fn init_with(
        &self,
        source: &mut impl ConvSource,
        cfg: &mut CfgWriter,
    ) -> Result<CspStage, WeightsError> {
        let p = self.part_channels;
        let (down, down_layer) = conv_layer(
            &conv_bn(self.out_channels, 3, 2, Activation::Mish),
            self.in_channels,
            source,
            cfg,
        )?;
        let (bypass, bypass_layer) = conv_layer(
            &conv_bn(p, 1, 1, Activation::Mish),
            self.out_channels,
            source,
            cfg,
        )?;
        cfg.route(&[down_layer]);
        let (main_in, mut last) = conv_layer(
            &conv_bn(p, 1, 1, Activation::Mish),
            self.out_channels,
            source,
            cfg,
        )?;
        let mut blocks = Vec::with_capacity(self.blocks);
        for _ in 0..self.blocks {
            blocks
                .push(ResidualBlockConfig::new(p, self.block_hidden).init_with(last, source, cfg)?);
            last = cfg.last();
        }
        let (main_out, main_out_layer) =
            conv_layer(&conv_bn(p, 1, 1, Activation::Mish), p, source, cfg)?;
        cfg.route(&[main_out_layer, bypass_layer]);
        let (transition, _) = conv_layer(
            &conv_bn(self.out_channels, 1, 1, Activation::Mish),
            2 * p,
            source,
            cfg,
        )?;
        Ok(CspStage {
            down,
            bypass,
            main_in,
            blocks,
            main_out,
            transition,
        })
    }
}

impl CspStage {
    /// `[b, in_channels, h, w]` → `[b, out_channels, h/2, w/2]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let down = self.down.forward(x);
        let bypass = self.bypass.forward(down.clone());
        let mut main = self.main_in.forward(down);
        for block in &self.blocks {
            main = block.forward(main);
        }
        let main = self.main_out.forward(main);
        self.transition.forward(Tensor::cat(vec![main, bypass], 1))
    }
}

/// Config of a [`ConvStack`].
#[derive(Config, Debug)]
pub struct ConvStackConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels (the 1x1 convs); the 3x3 convs use twice as many.
    pub channels: usize,
    /// Number of convs: 1x1 and 3x3 alternating, starting and ending with 1x1 (3 or 5).
    pub depth: usize,
}

/// The neck's alternating 1x1 / 3x3 conv stack (leaky).
#[derive(Module, Debug)]
pub struct ConvStack {
    /// The convs in order.
    pub convs: Vec<ConvBlock>,
}

impl ConvStackConfig {
    /// Builds the stack in darknet order and writes its cfg sections.
    pub fn init_with(
        &self,
        source: &mut impl ConvSource,
        cfg: &mut CfgWriter,
    ) -> Result<ConvStack, WeightsError> {
        let mut convs = Vec::with_capacity(self.depth);
        let mut in_c = self.in_channels;
        for i in 0..self.depth {
            let spec = if i % 2 == 0 {
                conv_bn(self.channels, 1, 1, Activation::Leaky)
            } else {
                conv_bn(2 * self.channels, 3, 1, Activation::Leaky)
            };
            convs.push(conv_layer(&spec, in_c, source, cfg)?.0);
            in_c = spec.filters;
        }
        Ok(ConvStack { convs })
    }
}

impl ConvStack {
    /// `[b, in_channels, h, w]` → `[b, channels, h, w]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.convs.iter().fold(x, |x, conv| conv.forward(x))
    }
}

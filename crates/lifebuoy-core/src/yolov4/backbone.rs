//! CSPDarknet53, the YOLOv4 backbone (darknet `yolov4.cfg` layers 0-104).

use burn::prelude::*;

use crate::darknet::{Activation, CfgWriter};
use crate::error::WeightsError;
use crate::nn::{ConvBlock, ConvSource};
use crate::yolov4::blocks::{CspStage, CspStageConfig, conv_bn, conv_layer};

/// Config of [`CspDarknet53`]: the standard stage widths of YOLOv4.
#[derive(Config, Debug)]
pub struct CspDarknet53Config {
    /// Input channels.
    #[config(default = 3)]
    pub in_channels: usize,
}

/// The five CSP stages after a 3x3 stem; all activations are Mish.
#[derive(Module, Debug)]
pub struct CspDarknet53 {
    /// 3x3 stem conv, 32 channels.
    pub stem: ConvBlock,
    /// Stages at strides 2, 4, 8, 16, 32 with 64, 128, 256, 512, 1024 output channels.
    pub stages: Vec<CspStage>,
}

/// Backbone outputs: the stride-4, 8, 16 and 32 feature maps, with their darknet layer indices.
#[derive(Debug, Clone)]
pub struct BackboneFeatures {
    /// `[b, 128, h/4, w/4]`, `[b, 256, h/8, w/8]`, `[b, 512, h/16, w/16]`, `[b, 1024, h/32, w/32]`.
    pub maps: [Tensor<4>; 4],
}

/// Stage shapes: (out channels, part channels, residual bottleneck, residual blocks).
const STAGES: [(usize, usize, usize, usize); 5] = [
    (64, 64, 32, 1),
    (128, 64, 64, 2),
    (256, 128, 128, 8),
    (512, 256, 256, 8),
    (1024, 512, 512, 4),
];

/// Output channels of the stride-4, 8, 16 and 32 backbone features.
pub const FEATURE_CHANNELS: [usize; 4] = [128, 256, 512, 1024];

impl CspDarknet53Config {
    /// Builds the backbone in darknet order and writes its cfg sections. Returns the module and
    /// the darknet layer indices of the stride-4, 8, 16 and 32 outputs.
    pub fn init_with(
        &self,
        source: &mut impl ConvSource,
        cfg: &mut CfgWriter,
    ) -> Result<(CspDarknet53, [usize; 4]), WeightsError> {
        let (stem, _) = conv_layer(
            &conv_bn(32, 3, 1, Activation::Mish),
            self.in_channels,
            source,
            cfg,
        )?;
        let mut stages = Vec::with_capacity(STAGES.len());
        let mut outputs = Vec::new();
        let mut in_c = 32;
        for (out, part, hidden, blocks) in STAGES {
            stages
                .push(CspStageConfig::new(in_c, out, part, hidden, blocks).init_with(source, cfg)?);
            outputs.push(cfg.last());
            in_c = out;
        }
        Ok((
            CspDarknet53 { stem, stages },
            [outputs[1], outputs[2], outputs[3], outputs[4]],
        ))
    }
}

impl CspDarknet53 {
    /// `[b, 3, h, w]` → the stride-4, 8, 16 and 32 features (`h`, `w` multiples of 32).
    pub fn forward(&self, x: Tensor<4>) -> BackboneFeatures {
        let mut x = self.stem.forward(x);
        let mut maps = Vec::with_capacity(4);
        for (i, stage) in self.stages.iter().enumerate() {
            x = stage.forward(x);
            if i >= 1 {
                maps.push(x.clone());
            }
        }
        let [c2, c3, c4, c5]: [Tensor<4>; 4] = match maps.try_into() {
            Ok(m) => m,
            Err(_) => unreachable!("CSPDarknet53 has five stages"),
        };
        BackboneFeatures {
            maps: [c2, c3, c4, c5],
        }
    }
}

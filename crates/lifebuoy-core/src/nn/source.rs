//! Where conv blocks get their parameters: random initialisation or a darknet weights file.
//!
//! Both the cfg-driven [`crate::graph::DarknetNetwork`] and the typed
//! [`crate::yolov4::YoloV4`] build their blocks in darknet order through a [`ConvSource`], so
//! weight filling is written once.

use std::io::Read;

use burn::tensor::Device;

use crate::darknet::{ConvSpec, ConvWeightsReader, NetworkSpec, WeightsHeader};
use crate::error::WeightsError;
use crate::graph::conv_block_config;
use crate::nn::ConvBlock;

/// Supplies the parameters of conv blocks, requested in darknet order.
pub trait ConvSource {
    /// The next block: a darknet conv layer `spec` on `in_channels` input channels.
    fn conv(&mut self, spec: &ConvSpec, in_channels: usize) -> Result<ConvBlock, WeightsError>;
}

/// Small random weights (for shape checks, tests and benchmarks). Never fails.
#[derive(Debug, Clone)]
pub struct RandomInit {
    device: Device,
}

impl RandomInit {
    /// Random blocks on `device`.
    pub fn new(device: &Device) -> Self {
        Self {
            device: device.clone(),
        }
    }
}

impl ConvSource for RandomInit {
    fn conv(&mut self, spec: &ConvSpec, in_channels: usize) -> Result<ConvBlock, WeightsError> {
        Ok(conv_block_config(spec, in_channels).init(&self.device))
    }
}

/// Blocks read from a darknet weights stream laid out for `spec`; every requested block must
/// match the cfg's next conv layer. Batch norm is folded as each layer is read.
pub struct DarknetWeights<'s, R: Read> {
    reader: ConvWeightsReader<'s, R>,
    device: Device,
}

impl<'s, R: Read> DarknetWeights<'s, R> {
    /// Reads the header and checks the stream length (`len` bytes) against `spec`.
    pub fn new(
        spec: &'s NetworkSpec,
        reader: R,
        len: u64,
        device: &Device,
    ) -> Result<Self, WeightsError> {
        Ok(Self {
            reader: ConvWeightsReader::new(spec, reader, len)?,
            device: device.clone(),
        })
    }

    /// Checks that every conv layer was used and returns the header.
    pub fn finish(self) -> Result<WeightsHeader, WeightsError> {
        self.reader.finish()
    }
}

impl<R: Read> ConvSource for DarknetWeights<'_, R> {
    fn conv(&mut self, spec: &ConvSpec, in_channels: usize) -> Result<ConvBlock, WeightsError> {
        let (in_c, weights) = self.reader.next_conv(Some((spec, in_channels)))?;
        Ok(conv_block_config(spec, in_c).init_with(weights.fold(), &self.device))
    }
}

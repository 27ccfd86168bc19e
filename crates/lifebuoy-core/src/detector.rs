//! Image in, decoded candidates out: preprocessing, the forward pass and `[yolo]` decoding,
//! for any network that produces darknet heads.

use std::path::Path;

use burn::prelude::*;
use image::DynamicImage;

use crate::darknet::{DarknetNmsKind, LayerKind, NetSpec, NetworkSpec, ParseConfig, YoloSpec};
use crate::decode::{AnchorPrediction, decode_head};
use crate::error::{Error, InputError};
use crate::graph::DarknetNetwork;
use crate::preprocess::{ImageMapping, PlanarImage, ResizeMode, fit_to_network};

/// A network whose outputs are darknet `[yolo]` heads.
pub trait YoloNetwork {
    /// The network description (input size, yolo layers, NMS kind).
    fn spec(&self) -> &NetworkSpec;

    /// `[batch, channels, height, width]` → raw heads `[batch, anchors * (5 + classes), h, w]`,
    /// one per `[yolo]` layer in darknet order.
    fn forward_heads(&self, input: Tensor<4>) -> Result<Vec<Tensor<4>>, InputError>;
}

impl YoloNetwork for DarknetNetwork {
    fn spec(&self) -> &NetworkSpec {
        DarknetNetwork::spec(self)
    }

    fn forward_heads(&self, input: Tensor<4>) -> Result<Vec<Tensor<4>>, InputError> {
        self.forward(input)
    }
}

/// Options for [`Detector::detect`] and [`Detector::detect_batch`]. In a config file, a table of these keys (a missing key
/// takes darknet's default, an unknown one is an error).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectConfig {
    /// Keep candidates with `objectness > thresh`, and classes with `objectness * p > thresh`
    /// (darknet's `-thresh`, default 0.25).
    pub thresh: f32,
    /// How images are fitted to the network input.
    pub resize: ResizeMode,
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            thresh: lifebuoy_postprocess::darknet_defaults::DETECTION_THRESHOLD,
            resize: ResizeMode::FromCfg,
        }
    }
}

/// The candidates found in one image, boxes relative to that image (darknet's
/// `relative_coordinates`), before NMS.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageCandidates {
    /// How the image was fitted to the network.
    pub mapping: ImageMapping,
    /// Candidates in darknet's order (head, cell, anchor).
    pub candidates: Vec<AnchorPrediction>,
}

/// A YOLO detector: a network plus the device it runs on.
#[derive(Debug)]
pub struct Detector<N: YoloNetwork = DarknetNetwork> {
    network: N,
    device: Device,
    yolo: Vec<YoloSpec>,
}

impl Detector<DarknetNetwork> {
    /// Loads a darknet cfg and weights file onto `device`.
    pub fn from_files(
        cfg: impl AsRef<Path>,
        weights: impl AsRef<Path>,
        options: &ParseConfig,
        device: &Device,
    ) -> Result<Self, Error> {
        Ok(Self::new(
            DarknetNetwork::from_files(cfg, weights, options, device)?,
            device.clone(),
        ))
    }
}

impl<N: YoloNetwork> Detector<N> {
    /// Wraps a network that runs on `device`.
    pub fn new(network: N, device: Device) -> Self {
        let yolo = network
            .spec()
            .layers
            .iter()
            .filter_map(|l| match &l.kind {
                LayerKind::Yolo(y) => Some(y.clone()),
                _ => None,
            })
            .collect();
        Self {
            network,
            device,
            yolo,
        }
    }

    /// The network.
    pub fn network(&self) -> &N {
        &self.network
    }

    /// The network, to change it in place (e.g. [`DarknetNetwork::set_precision`]).
    pub fn network_mut(&mut self) -> &mut N {
        &mut self.network
    }

    /// The device.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The `[net]` section.
    pub fn input(&self) -> &NetSpec {
        &self.network.spec().net
    }

    /// The `[yolo]` layers in order.
    pub fn yolo_layers(&self) -> &[YoloSpec] {
        &self.yolo
    }

    /// Number of classes (of the first yolo layer).
    pub fn num_classes(&self) -> usize {
        self.yolo.first().map_or(0, |y| y.classes)
    }

    /// The NMS darknet's detector would apply: the last layer's `nms_kind` and `beta_nms`.
    pub fn darknet_nms(&self) -> (DarknetNmsKind, f32) {
        self.network.spec().darknet_nms()
    }

    fn letterbox(&self, mode: ResizeMode) -> bool {
        match mode {
            ResizeMode::FromCfg => self.input().letter_box,
            ResizeMode::Stretch => false,
            ResizeMode::Letterbox => true,
        }
    }

    /// Fits an image to the network input: planar `[3, h, w]` floats and the box mapping.
    pub fn preprocess(
        &self,
        image: &DynamicImage,
        resize: ResizeMode,
    ) -> Result<(PlanarImage, ImageMapping), InputError> {
        let planar = PlanarImage::from_image(image)?;
        let net = self.input();
        // Images are RGB: a network with another channel count needs tensor input.
        net.check_input([1, 3, net.height, net.width])?;
        Ok(fit_to_network(
            &planar,
            net.width,
            net.height,
            self.letterbox(resize),
        ))
    }

    /// Detects on a batch of images (one forward pass). The project's naming rule: `x` takes
    /// one item, `x_batch` a slice of them.
    pub fn detect_batch(
        &self,
        images: &[&DynamicImage],
        options: &DetectConfig,
    ) -> Result<Vec<ImageCandidates>, InputError> {
        if images.is_empty() {
            return Ok(Vec::new());
        }
        let net = self.input().clone();
        let mut data = Vec::with_capacity(images.len() * 3 * net.width * net.height);
        let mut mappings = Vec::with_capacity(images.len());
        for image in images {
            let (fitted, mapping) = self.preprocess(image, options.resize)?;
            data.extend_from_slice(&fitted.data);
            mappings.push(mapping);
        }
        let input = Tensor::from_data(
            TensorData::new(data, [images.len(), 3, net.height, net.width]),
            &self.device,
        );
        let heads = self.network.forward_heads(input)?;
        self.decode(heads, &mappings, options.thresh)
    }

    /// Detects on one image.
    pub fn detect(
        &self,
        image: &DynamicImage,
        options: &DetectConfig,
    ) -> Result<ImageCandidates, InputError> {
        let mut all = self.detect_batch(&[image], options)?;
        all.pop().ok_or(InputError::Decode("no output".into()))
    }

    /// Decodes raw heads of a batch; `mappings[b]` maps image `b`'s boxes back to it.
    pub fn decode(
        &self,
        heads: Vec<Tensor<4>>,
        mappings: &[ImageMapping],
        thresh: f32,
    ) -> Result<Vec<ImageCandidates>, InputError> {
        let net = self.input();
        let mut out: Vec<ImageCandidates> = mappings
            .iter()
            .map(|m| ImageCandidates {
                mapping: *m,
                candidates: Vec::new(),
            })
            .collect();
        for (h, (head, spec)) in heads.into_iter().zip(&self.yolo).enumerate() {
            let [batch, _, gh, gw] = head.dims();
            let values = head
                .into_data()
                .try_into_vec::<f32>()
                .map_err(|e| InputError::Decode(format!("{e:?}")))?;
            let per_image = values.len() / batch.max(1);
            for (b, image) in out.iter_mut().enumerate().take(batch) {
                let slice = &values[b * per_image..(b + 1) * per_image];
                let found = decode_head(spec, h, slice, (gh, gw), (net.width, net.height), thresh);
                image.candidates.extend(found.into_iter().map(|mut c| {
                    c.bbox = image.mapping.to_image(c.bbox);
                    c
                }));
            }
        }
        Ok(out)
    }
}

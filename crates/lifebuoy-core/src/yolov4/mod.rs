//! The lifebuoy paper's improved YOLOv4 (§IV.A, Fig. 3) as typed Burn modules: CSPDarknet53,
//! SPP and PAN, with YOLO heads at strides 8, 16 and 32 — plus, with `scales = 4`, a fourth
//! head at stride 4 fed from the stride-4 backbone stage for small objects (distant hands).
//!
//! The 4-scale network extends PAN's top-down path one level further (reduce and upsample the
//! stride-8 output, fuse it with the reduced stride-4 CSP stage output, five-conv stack), puts
//! the first head there, and runs the bottom-up path from stride 4 through 8, 16 and 32.
//!
//! [`YoloV4Config::to_cfg`] emits the equivalent darknet cfg, so a model can be trained with
//! darknet and loaded back ([`YoloV4Config::load_darknet`]); with `scales = 3` and the COCO
//! settings the cfg describes exactly `yolov4.cfg`'s network.

pub mod backbone;
pub mod blocks;
pub mod head;
pub mod neck;

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

use burn::prelude::*;

use crate::darknet::{CfgWriter, NetworkSpec};
use crate::detector::YoloNetwork;
use crate::error::{Error, InputError, WeightsError};
use crate::nn::{ConvSource, DarknetWeights, RandomInit};

pub use backbone::{CspDarknet53, CspDarknet53Config};
pub use blocks::{ConvStack, CspStage, ResidualBlock};
pub use head::{YoloHead, YoloHeadConfig};
pub use neck::{BottomUpLevel, Spp, TopDownLevel};

use backbone::FEATURE_CHANNELS;
use neck::{BottomUpLevelConfig, SppConfig, TopDownLevelConfig};

/// The paper's six labels (§IV.B), in class-id order.
pub const LIFEBUOY_CLASSES: [&str; 6] = ["face", "face_side", "arm", "hand", "back", "lifejacket"];

/// `yolov4.cfg`'s nine anchors (COCO, 608 input), smallest first.
pub const YOLOV4_ANCHORS: [(f32, f32); 9] = [
    (12.0, 16.0),
    (19.0, 36.0),
    (40.0, 28.0),
    (36.0, 75.0),
    (76.0, 55.0),
    (72.0, 146.0),
    (142.0, 110.0),
    (192.0, 243.0),
    (459.0, 401.0),
];

/// Twelve anchors for the 4-scale network: three small ones for the stride-4 head, then
/// `yolov4.cfg`'s nine. The small ones are this library's assumption for hands and faces a few
/// pixels wide, not from the paper: recompute all twelve for your data (`darknet detector
/// calc_anchors ... -num_of_clusters 12`).
pub const LIFEBUOY_ANCHORS: [(f32, f32); 12] = concat_anchors(SMALL_OBJECT_ANCHORS, YOLOV4_ANCHORS);

/// The three anchors of the stride-4 head (the first three of [`LIFEBUOY_ANCHORS`]).
pub const SMALL_OBJECT_ANCHORS: [(f32, f32); 3] = [(5.0, 7.0), (8.0, 15.0), (15.0, 11.0)];

const fn concat_anchors(small: [(f32, f32); 3], rest: [(f32, f32); 9]) -> [(f32, f32); 12] {
    let mut out = [(0.0, 0.0); 12];
    let mut i = 0;
    while i < 12 {
        out[i] = if i < 3 { small[i] } else { rest[i - 3] };
        i += 1;
    }
    out
}

/// Configuration of [`YoloV4`].
#[derive(Config, Debug)]
pub struct YoloV4Config {
    /// Number of classes.
    pub num_classes: usize,
    /// Detection scales: 3 (YOLOv4: strides 8, 16, 32) or 4 (adds stride 4).
    #[config(default = 4)]
    pub scales: usize,
    /// Input width (multiple of 32).
    #[config(default = 416)]
    pub width: usize,
    /// Input height (multiple of 32).
    #[config(default = 416)]
    pub height: usize,
    /// `3 * scales` anchors (width, height) in input pixels, smallest first.
    pub anchors: Vec<(f32, f32)>,
}

impl YoloV4Config {
    /// `yolov4.cfg`: 80 COCO classes, 3 scales, 608x608.
    pub fn yolov4_coco() -> Self {
        Self::new(80, YOLOV4_ANCHORS.to_vec())
            .with_scales(3)
            .with_width(608)
            .with_height(608)
    }

    /// The lifebuoy network: the paper's 6 labels, 4 scales, 416x416.
    pub fn lifebuoy() -> Self {
        Self::new(LIFEBUOY_CLASSES.len(), LIFEBUOY_ANCHORS.to_vec())
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), Error> {
        if !(3..=4).contains(&self.scales) {
            return Err(Error::Config(format!(
                "scales must be 3 or 4, got {}",
                self.scales
            )));
        }
        if self.anchors.len() != 3 * self.scales {
            return Err(Error::Config(format!(
                "{} scales need {} anchors, got {}",
                self.scales,
                3 * self.scales,
                self.anchors.len()
            )));
        }
        if self.num_classes == 0 {
            return Err(Error::Config("num_classes must be at least 1".into()));
        }
        if self.width == 0
            || self.height == 0
            || !self.width.is_multiple_of(32)
            || !self.height.is_multiple_of(32)
        {
            return Err(Error::Config(format!(
                "input {}x{} must be positive multiples of 32",
                self.width, self.height
            )));
        }
        if self
            .anchors
            .iter()
            .any(|&(w, h)| !(w > 0.0 && h > 0.0 && w.is_finite() && h.is_finite()))
        {
            return Err(Error::Config("anchors must be positive and finite".into()));
        }
        Ok(())
    }

    /// Level widths from the finest head to the coarsest (stride 4: 64, 8: 128, 16: 256, 32: 512).
    fn widths(&self) -> Vec<usize> {
        [64, 128, 256, 512][4 - self.scales..].to_vec()
    }

    /// `scale_x_y` per head, finest first (yolov4.cfg: 1.2, 1.1, 1.05; the stride-4 head 1.2).
    fn scale_x_y(&self) -> Vec<f32> {
        [1.2, 1.2, 1.1, 1.05][4 - self.scales..].to_vec()
    }

    fn net_section(&self) -> String {
        format!(
            "# Training (the paper, §IV.C: batch 32, learning rate 0.00261, 40000 iterations)\n\
             batch=32\nsubdivisions=8\nwidth={}\nheight={}\nchannels=3\nmomentum=0.949\ndecay=0.0005\n\
             angle=0\nsaturation = 1.5\nexposure = 1.5\nhue=.1\n\nlearning_rate=0.00261\nburn_in=1000\n\
             max_batches = 40000\npolicy=steps\nsteps=32000,36000\nscales=.1,.1\n\nmosaic=1\n",
            self.width, self.height
        )
    }

    fn yolo_section(&self, head: usize) -> String {
        let anchors: Vec<String> = self
            .anchors
            .iter()
            .map(|(w, h)| format!("{w}, {h}"))
            .collect();
        format!(
            "mask = {},{},{}\nanchors = {}\nclasses={}\nnum={}\njitter=.3\nignore_thresh = .7\ntruth_thresh = 1\n\
             scale_x_y = {}\niou_thresh=0.213\ncls_normalizer=1.0\niou_normalizer=0.07\niou_loss=ciou\n\
             nms_kind=greedynms\nbeta_nms=0.6\nmax_delta=5\n",
            3 * head,
            3 * head + 1,
            3 * head + 2,
            anchors.join(", "),
            self.num_classes,
            self.anchors.len(),
            self.scale_x_y()[head]
        )
    }

    /// Builds every block in darknet order from `source` and writes the cfg alongside.
    fn build(&self, source: &mut impl ConvSource) -> Result<(YoloV4Parts, String), WeightsError> {
        let mut cfg = CfgWriter::new(&self.net_section());
        cfg.comment("CSPDarknet53 backbone");
        let (backbone, features) = CspDarknet53Config::new().init_with(source, &mut cfg)?;
        cfg.comment("SPP");
        let widths = self.widths();
        let spp = SppConfig::new(FEATURE_CHANNELS[3], widths[widths.len() - 1])
            .init_with(source, &mut cfg)?;
        // Top-down path, coarsest to finest: level i fuses backbone feature (4 - scales + i).
        let first_feature = 4 - self.scales;
        let mut top_down_layers = vec![0; self.scales];
        top_down_layers[self.scales - 1] = cfg.last();
        let mut top_down = Vec::new();
        for level in (0..self.scales - 1).rev() {
            cfg.comment(&format!(
                "PAN top-down, stride {}",
                4 << (first_feature + level)
            ));
            let config = TopDownLevelConfig::new(
                widths[level + 1],
                FEATURE_CHANNELS[first_feature + level],
                widths[level],
            );
            top_down.push(config.init_with(
                top_down_layers[level + 1],
                features[first_feature + level],
                source,
                &mut cfg,
            )?);
            top_down_layers[level] = cfg.last();
        }
        top_down.reverse();
        // Heads and the bottom-up path, finest to coarsest, in darknet's order.
        let mut heads = Vec::new();
        let mut bottom_up = Vec::new();
        let mut fine_layer = top_down_layers[0];
        for level in 0..self.scales {
            cfg.comment(&format!(
                "YOLO head, stride {}",
                4 << (first_feature + level)
            ));
            let head = YoloHeadConfig::new(widths[level], 3, self.num_classes);
            heads.push(head.init_with(source, &mut cfg)?);
            cfg.yolo(self.yolo_section(level));
            if level + 1 < self.scales {
                cfg.comment(&format!(
                    "PAN bottom-up, stride {}",
                    8 << (first_feature + level)
                ));
                let config = BottomUpLevelConfig::new(widths[level], widths[level + 1]);
                bottom_up.push(config.init_with(
                    fine_layer,
                    top_down_layers[level + 1],
                    source,
                    &mut cfg,
                )?);
                fine_layer = cfg.last();
            }
        }
        Ok((
            YoloV4Parts {
                backbone,
                spp,
                top_down,
                bottom_up,
                heads,
            },
            cfg.finish(),
        ))
    }

    /// The equivalent darknet cfg (train it with darknet, load it with any darknet tool).
    pub fn to_cfg(&self) -> Result<String, Error> {
        self.validate()?;
        let mut shapes = ShapeOnly(crate::cpu_device());
        let (_, cfg) = self.build(&mut shapes)?;
        Ok(cfg)
    }

    /// The parsed [`NetworkSpec`] of [`Self::to_cfg`].
    pub fn to_spec(&self) -> Result<NetworkSpec, Error> {
        let text = self.to_cfg()?;
        NetworkSpec::from_cfg(&text).map_err(Error::from)
    }

    /// The network with small random weights.
    pub fn init(&self, device: &Device) -> Result<YoloV4, Error> {
        let spec = self.to_spec()?;
        let (parts, _) = self.build(&mut RandomInit::new(device))?;
        Ok(YoloV4::from_parts(parts, spec))
    }

    /// Loads darknet weights trained for [`Self::to_cfg`] from a stream of `len` bytes.
    pub fn load_weights<R: Read>(
        &self,
        reader: R,
        len: u64,
        device: &Device,
    ) -> Result<YoloV4, Error> {
        let spec = self.to_spec()?;
        let parts = {
            let mut source = DarknetWeights::new(&spec, reader, len, device)?;
            let (parts, _) = self.build(&mut source)?;
            source.finish()?;
            parts
        };
        Ok(YoloV4::from_parts(parts, spec))
    }

    /// Loads a darknet `.weights` file trained for [`Self::to_cfg`].
    pub fn load_darknet(
        &self,
        weights: impl AsRef<Path>,
        device: &Device,
    ) -> Result<YoloV4, Error> {
        let path = weights.as_ref();
        let file = File::open(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        let len = file
            .metadata()
            .map_err(|source| Error::Io {
                path: path.into(),
                source,
            })?
            .len();
        self.load_weights(BufReader::with_capacity(1 << 20, file), len, device)
            .map_err(|e| match e {
                Error::Weights { source, .. } => Error::Weights {
                    path: Some(path.into()),
                    source,
                },
                other => other,
            })
    }
}

/// A [`ConvSource`] for emitting the cfg only: its blocks hold empty tensors and are dropped.
struct ShapeOnly(Device);

impl ConvSource for ShapeOnly {
    fn conv(
        &mut self,
        spec: &crate::darknet::ConvSpec,
        in_channels: usize,
    ) -> Result<crate::nn::ConvBlock, WeightsError> {
        Ok(crate::graph::conv_block_config(spec, in_channels).placeholder(&self.0))
    }
}

struct YoloV4Parts {
    backbone: CspDarknet53,
    spp: Spp,
    top_down: Vec<TopDownLevel>,
    bottom_up: Vec<BottomUpLevel>,
    heads: Vec<YoloHead>,
}

/// The improved YOLOv4 (3 or 4 scales).
#[derive(Module, Debug)]
pub struct YoloV4 {
    /// CSPDarknet53.
    pub backbone: CspDarknet53,
    /// SPP on the stride-32 features.
    pub spp: Spp,
    /// Top-down PAN levels, finest first (strides 4 or 8 up to 16).
    pub top_down: Vec<TopDownLevel>,
    /// Bottom-up PAN levels, finest first (into strides 8 or 16 up to 32).
    pub bottom_up: Vec<BottomUpLevel>,
    /// YOLO heads, finest first.
    pub heads: Vec<YoloHead>,
    #[module(skip)]
    spec: NetworkSpec,
}

impl YoloV4 {
    fn from_parts(p: YoloV4Parts, spec: NetworkSpec) -> Self {
        Self {
            backbone: p.backbone,
            spp: p.spp,
            top_down: p.top_down,
            bottom_up: p.bottom_up,
            heads: p.heads,
            spec,
        }
    }

    /// Number of detection scales.
    pub fn scales(&self) -> usize {
        self.heads.len()
    }

    /// `[b, 3, h, w]` → raw heads, finest first: `[b, 3 * (5 + classes), h / s, w / s]` for
    /// s = 4 (4-scale only), 8, 16, 32.
    pub fn forward(&self, x: Tensor<4>) -> Vec<Tensor<4>> {
        let features = self.backbone.forward(x).maps;
        let scales = self.heads.len();
        let first = 4 - scales;
        // Top-down: coarsest (SPP) to finest.
        let mut top_down: Vec<Option<Tensor<4>>> = vec![None; scales];
        let mut coarse = self.spp.forward(features[3].clone());
        top_down[scales - 1] = Some(coarse.clone());
        for level in (0..scales - 1).rev() {
            coarse = self.top_down[level].forward(coarse, features[first + level].clone());
            top_down[level] = Some(coarse.clone());
        }
        drop(features);
        let mut outputs = Vec::with_capacity(scales);
        let mut fine = top_down[0].take().unwrap_or_else(|| unreachable!());
        for level in 0..scales {
            outputs.push(self.heads[level].forward(fine.clone()));
            if level + 1 < scales {
                let lateral = top_down[level + 1].take().unwrap_or_else(|| unreachable!());
                fine = self.bottom_up[level].forward(fine, lateral);
            }
        }
        outputs
    }
}

impl YoloNetwork for YoloV4 {
    fn spec(&self) -> &NetworkSpec {
        &self.spec
    }

    fn forward_heads(&self, input: Tensor<4>) -> Result<Vec<Tensor<4>>, InputError> {
        self.spec.net.check_input(input.dims())?;
        Ok(self.forward(input))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(rel: &str) -> String {
        std::fs::read_to_string(format!(
            "{}/../../../shared/{rel}",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
    }

    #[test]
    fn three_scale_cfg_is_yolov4_cfg() {
        let ours = YoloV4Config::yolov4_coco().to_spec().unwrap();
        let theirs = NetworkSpec::from_cfg(&read("cfg/yolov4.cfg")).unwrap();
        assert_eq!(ours.layers.len(), theirs.layers.len());
        for (a, b) in ours.layers.iter().zip(&theirs.layers) {
            assert_eq!(
                (a.index, &a.kind, a.input, a.output),
                (b.index, &b.kind, b.input, b.output),
                "layer {}",
                a.index
            );
        }
    }

    #[test]
    fn four_scale_cfg_has_a_stride_4_head() {
        let spec = YoloV4Config::lifebuoy().to_spec().unwrap();
        let heads: Vec<_> = spec
            .yolo_layers()
            .iter()
            .map(|&i| spec.layers[i].output)
            .collect();
        assert_eq!(heads.len(), 4);
        assert_eq!((heads[0].w, heads[0].c), (104, 33));
        assert_eq!((heads[1].w, heads[2].w, heads[3].w), (52, 26, 13));
    }

    #[test]
    fn shipped_cfg_is_what_the_config_emits() {
        let shipped = std::fs::read_to_string(format!(
            "{}/../../cfg/yolov4-lifebuoy.cfg",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        assert_eq!(shipped, YoloV4Config::lifebuoy().to_cfg().unwrap());
    }

    #[test]
    fn bad_configs_are_rejected() {
        assert!(YoloV4Config::lifebuoy().with_scales(5).validate().is_err());
        assert!(YoloV4Config::lifebuoy().with_width(100).validate().is_err());
        assert!(
            YoloV4Config::lifebuoy().with_scales(3).validate().is_err(),
            "12 anchors for 3 scales"
        );
        assert!(
            YoloV4Config::new(0, LIFEBUOY_ANCHORS.to_vec())
                .validate()
                .is_err()
        );
    }
}

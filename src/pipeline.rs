//! The rescue loop of the paper's Fig. 2: camera frame → detection (YOLO + NMS) →
//! identification, bearing and distance (Eq. 4-10) → temporal correction (Eq. 11-12 or a
//! Kalman filter) → speed level and heading for the controller (§V.C).

use std::path::Path;

use image::DynamicImage;
use lifebuoy_core::darknet::ParseConfig;
use lifebuoy_core::{
    DarknetNetwork, DetectConfig, Detector, Device, ExecutionPolicy, ImageCandidates, Precision,
    YoloNetwork,
};
use lifebuoy_postprocess::{
    BBox, Candidate, NmsConfig, NmsMethod, NmsMethodName, expand_multilabel, nms,
};
use lifebuoy_ranging::{
    FrameMeasurement, FramePersons, RangingConfig, RealSizeTable, SpeedCommand, SpeedConfig,
    SpeedLevel, TargetConfig, TemporalConfig, TrackerConfig,
};
use serde::{Deserialize, Serialize};

use crate::classes::ClassNames;
use crate::error::Result;
use crate::steering::Steering;

/// Which NMS the pipeline runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NmsChoice {
    /// A method by its CLI name; `darknet` follows the cfg's `nms_kind` as darknet does.
    Named(NmsMethodName),
    /// A fully specified method.
    Custom(NmsMethod),
}

impl Default for NmsChoice {
    fn default() -> Self {
        Self::Named(NmsMethodName::Darknet)
    }
}

impl From<NmsMethodName> for NmsChoice {
    fn from(name: NmsMethodName) -> Self {
        Self::Named(name)
    }
}

/// Settings of a [`RescuePipeline`]. `Default` reproduces `darknet detector test -thresh 0.25`
/// for detection and uses the paper's ranging constants.
///
/// It is data: [`PipelineConfig::from_file`] reads TOML or JSON with these keys (a missing
/// key takes its default; an unknown key or an out-of-range value is an error naming it), and
/// `cfg/pipeline.toml` is a complete, commented example (see [`crate::config`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Detection threshold and resize mode.
    pub detect: DetectConfig,
    /// NMS method (default: darknet's, from the cfg).
    pub nms: NmsChoice,
    /// NMS overlap threshold (darknet: 0.45).
    pub nms_threshold: f32,
    /// Suppress across classes instead of per class (darknet: per class).
    pub class_agnostic_nms: bool,
    /// Identification, bearing and distance. The camera's field of view is used as given; its
    /// resolution is taken from each frame. The default real-size table is the paper's Table I
    /// plus `person` (an assumed 180 cm diagonal, not from the paper), so the public COCO and
    /// VOC models can drive the demo.
    pub ranging: RangingConfig,
    /// Temporal correction of the distance (default: the paper's Eq. 11-12 blend).
    pub temporal: TemporalConfig,
    /// Speed levels.
    pub speed: SpeedConfig,
    /// Person tracks across frames (see [`lifebuoy_ranging::track`]).
    pub tracking: TrackerConfig,
    /// Which person to steer to (see [`lifebuoy_ranging::target`]).
    pub target: TargetConfig,
    /// The live loop: when the target counts as lost, what a stall is, the safe command.
    pub live: crate::live::LiveConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            detect: DetectConfig::default(),
            nms: NmsChoice::default(),
            nms_threshold: lifebuoy_postprocess::darknet_defaults::NMS_THRESHOLD,
            class_agnostic_nms: false,
            ranging: RangingConfig {
                real_sizes: RealSizeTable::with_person(),
                ..RangingConfig::default()
            },
            temporal: TemporalConfig::default(),
            speed: SpeedConfig::default(),
            tracking: TrackerConfig::default(),
            target: TargetConfig::default(),
            live: crate::live::LiveConfig::default(),
        }
    }
}

/// One detection after NMS. It serializes as the `detect` example's JSON records:
/// `{"class_id", "class_name", "confidence", "bbox": [xmin, ymin, xmax, ymax]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Class index of the detector.
    pub class_id: usize,
    /// Class name.
    pub class_name: String,
    /// Confidence (`objectness * class probability`, or the decayed score of soft-NMS).
    pub confidence: f32,
    /// The box in pixels of the original image (not clamped to it, as darknet reports boxes).
    pub bbox: BBox,
}

/// One person of a frame: a group of body parts (see [`lifebuoy_ranging::group`]) and the
/// track it belongs to, or a confirmed track not seen in this frame (then `parts` is empty
/// and only `id` and `distance_filtered_m` are set). It serializes as the `persons` entries
/// of the rescue JSON Lines.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PersonReport {
    /// Track ID (from 1, stable over frames); `null` for a group that is not identified,
    /// hence not tracked.
    pub id: Option<u64>,
    /// Eq. 4 over this person's parts.
    pub identified: bool,
    /// Eq. 4's sum over this person's parts.
    pub confidence_sum: f64,
    /// Eq. 6 over this person's parts, degrees, negative = left; `null` unless identified.
    pub bearing_deg: Option<f64>,
    /// Eq. 10 over this person's parts, m; `null` unless identified.
    pub distance_m: Option<f64>,
    /// The track's temporal filter (Eq. 11-12 or Kalman), m.
    pub distance_filtered_m: Option<f64>,
    /// Indices of this person's parts in `detections`.
    pub parts: Vec<usize>,
}

/// What one frame gave. The top-level identification, bearing, distances and command are
/// those of the **target**, the person chosen to steer to (see [`lifebuoy_ranging::target`]):
/// with one person in the water, exactly the paper's per-frame numbers; with no target,
/// `identified` is false, the sum 0 and the command `search`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameReport {
    /// Frame width, px.
    pub width: u32,
    /// Frame height, px.
    pub height: u32,
    /// Detections after NMS, highest confidence first.
    pub detections: Vec<Detection>,
    /// Eq. 4: whether the target's body parts in this frame sum above the threshold.
    pub identified: bool,
    /// Eq. 4: the sum of the target's body parts' confidences in this frame.
    pub confidence_sum: f64,
    /// Eq. 5-6: bearing of the target, degrees, negative = left; `None` unless it was
    /// identified in this frame.
    pub bearing_deg: Option<f64>,
    /// Eq. 7-10: the target's distance measured in this frame, m; `None` unless identified.
    pub distance_m: Option<f64>,
    /// Eq. 11-12 (or Kalman): the target's distance after temporal correction, m.
    pub distance_filtered_m: Option<f64>,
    /// §V.C: the command for the controller.
    pub command: SpeedCommand,
    /// The persons: this frame's groups of body parts, then the confirmed tracks not seen
    /// in it.
    pub persons: Vec<PersonReport>,
    /// The target's track ID.
    pub target: Option<u64>,
    /// The per-frame ranging details (per-box bearing and distance, the votes inside each
    /// person).
    pub measurement: FramePersons,
}

impl FrameReport {
    /// The command's level as a word (`full`, `cruise`, `coast`, `search`).
    pub fn level_name(&self) -> &'static str {
        level_name(self.command.level)
    }
}

/// The name of a speed level.
pub fn level_name(level: SpeedLevel) -> &'static str {
    match level {
        SpeedLevel::Full => "full",
        SpeedLevel::Cruise => "cruise",
        SpeedLevel::Coast => "coast",
        SpeedLevel::Search => "search",
    }
}

/// The whole per-frame loop: a detector, NMS, ranging, a temporal filter and the speed-level
/// controller. [`RescuePipeline::process`] is stateful (filter, hysteresis);
/// [`RescuePipeline::detect`] is not.
#[derive(Debug)]
pub struct RescuePipeline<N: YoloNetwork = DarknetNetwork> {
    detector: Detector<N>,
    names: ClassNames,
    config: PipelineConfig,
    nms_method: NmsMethod,
    steering: Steering,
}

impl RescuePipeline<DarknetNetwork> {
    /// Loads a darknet model (`names`: a `.names` file, or the defaults of
    /// [`default_class_names`](crate::classes::default_class_names)) onto `device`.
    pub fn from_files(
        cfg: impl AsRef<Path>,
        weights: impl AsRef<Path>,
        names: Option<&Path>,
        config: PipelineConfig,
        device: &Device,
    ) -> Result<Self> {
        let detector = Detector::from_files(cfg, weights, &ParseConfig::default(), device)?;
        let classes = detector.num_classes();
        let names = match names {
            Some(path) => ClassNames::from_file_for(path, classes)?,
            None => crate::classes::default_class_names(classes),
        };
        Self::new(detector, names, config)
    }

    /// Sets the arithmetic of the network's convolutions and returns the one in effect (see
    /// [`DarknetNetwork::set_precision`]; [`Precision::Bf16`] is an opt-in that needs AMX or
    /// AVX-512 BF16).
    pub fn set_precision(&mut self, precision: Precision) -> Precision {
        self.detector.network_mut().set_precision(precision)
    }

    /// Sets which threads run the network and whether they spin between layers (see
    /// [`ExecutionPolicy`]): e.g. a pool of two of a board's four cores.
    pub fn set_execution(&mut self, execution: ExecutionPolicy) {
        self.detector.network_mut().set_execution(execution);
    }
}

impl<N: YoloNetwork> RescuePipeline<N> {
    /// Assembles a pipeline; validates every setting once.
    pub fn new(detector: Detector<N>, names: ClassNames, config: PipelineConfig) -> Result<Self> {
        let (kind, beta) = detector.darknet_nms();
        let nms_method = match config.nms {
            NmsChoice::Named(name) => name.resolve(kind.darknet_name(), beta)?,
            NmsChoice::Custom(method) => method,
        };
        config.validate()?;
        NmsConfig {
            method: nms_method,
            iou_threshold: config.nms_threshold,
            ..NmsConfig::default()
        }
        .validate()?;
        let steering = Steering::new(&config)?;
        Ok(Self {
            detector,
            names,
            config,
            nms_method,
            steering,
        })
    }

    /// The detector.
    pub fn detector(&self) -> &Detector<N> {
        &self.detector
    }

    /// The class names.
    pub fn names(&self) -> &ClassNames {
        &self.names
    }

    /// The settings.
    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// The NMS method in use (with `darknet` resolved from the cfg).
    pub fn nms_method(&self) -> NmsMethod {
        self.nms_method
    }

    /// Detection and NMS on a batch of images (one forward pass); no state changes.
    pub fn detect_batch(&self, images: &[&DynamicImage]) -> Result<Vec<Vec<Detection>>> {
        let found = self.detector.detect_batch(images, &self.config.detect)?;
        found.iter().map(|c| self.suppress(c)).collect()
    }

    /// Detection and NMS on one image.
    pub fn detect(&self, image: &DynamicImage) -> Result<Vec<Detection>> {
        let found = self.detector.detect(image, &self.config.detect)?;
        self.suppress(&found)
    }

    /// NMS over one image's decoded candidates, in darknet's way: one candidate per class above
    /// the threshold, per-class suppression, DIoU criteria in relative image coordinates.
    fn suppress(&self, found: &ImageCandidates) -> Result<Vec<Detection>> {
        let (width, height) = (found.mapping.image_width, found.mapping.image_height);
        let (w, h) = (width as f32, height as f32);
        let thresh = self.config.detect.thresh;
        let mut candidates: Vec<Candidate> = Vec::with_capacity(found.candidates.len());
        for c in &found.candidates {
            let bbox = c.bbox.to_pixels(width, height);
            candidates.extend(expand_multilabel(bbox, &c.class_probs, thresh));
        }
        let config = NmsConfig {
            method: self.nms_method,
            iou_threshold: self.config.nms_threshold,
            score_threshold: thresh,
            class_agnostic: self.config.class_agnostic_nms,
            reference_size: Some((w.max(1.0), h.max(1.0))),
            ..NmsConfig::default()
        };
        let kept = nms(&candidates, &config)?;
        Ok(kept
            .into_iter()
            .map(|d| Detection {
                class_id: d.class_id,
                class_name: self.names.name(d.class_id),
                confidence: d.score,
                bbox: d.bbox,
            })
            .collect())
    }

    /// Identification, bearing and distance (Eq. 4-10) for detections in a `width x height`
    /// frame; no state changes besides caching the ranger for this resolution.
    pub fn locate(
        &mut self,
        width: u32,
        height: u32,
        detections: &[Detection],
    ) -> Result<FrameMeasurement> {
        self.steering.locate(width, height, detections)
    }

    /// One frame of the rescue loop: detect, then [`Steering::steer`]: locate, correct the
    /// distance with the lifebuoy's own speed `own_speed_mps` over the `dt_s` seconds since
    /// the last frame, and derive the command.
    pub fn process(
        &mut self,
        frame: &DynamicImage,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<FrameReport> {
        let detections = self.detect(frame)?;
        self.steering.steer(
            frame.width(),
            frame.height(),
            detections,
            own_speed_mps,
            dt_s,
        )
    }

    /// A frame without a measurement: see [`Steering::predict`].
    pub fn predict(
        &mut self,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<(Option<f64>, SpeedCommand)> {
        self.steering.predict(own_speed_mps, dt_s)
    }

    /// Forgets the temporal state (a new mission).
    pub fn reset(&mut self) -> Result<()> {
        self.steering.reset()
    }

    /// The stages after detection.
    pub fn steering_mut(&mut self) -> &mut Steering {
        &mut self.steering
    }
}

//! What to run: [`NmsMethod`], [`NmsConfig`] and the CLI / darknet-cfg names.

use alloc::string::ToString;
use core::fmt;
use core::str::FromStr;

use crate::error::NmsError;

/// How a box's coordinates are merged with the boxes it suppresses in
/// [`NmsMethod::WeightedDiou`].
///
/// With the `serde` feature: `"mean"` or `"confidence-weighted"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "kebab-case")
)]
pub enum Weighting {
    /// Plain mean of the cluster's corners, as the paper describes (§IV.A: "the total average of
    /// the four vertex coordinates of the bounding box whose confidence is greater than the
    /// threshold").
    #[default]
    Mean,
    /// Score-weighted mean, `sum(s_i * x_i) / sum(s_i)` (the weighting of weighted boxes fusion
    /// and softer-NMS voting).
    ConfidenceWeighted,
}

/// The suppression rule. All rules are greedy in score order (ties by input index) and, unless
/// [`NmsConfig::class_agnostic`], per class.
///
/// | method | a kept box `a` removes a later box `b` when | darknet counterpart |
/// |---|---|---|
/// | `Greedy` | `IoU(a, b) > t` | `nms_kind=default` (`do_nms_sort`) |
/// | `Diou { beta }` | `IoU - (d/c)^beta > t` | `nms_kind=diounms` (`box_diounms`) |
/// | `DarknetGreedy` | `IoU - (d/c)^0.6 > t` | `nms_kind=greedynms` (`box_diou`) |
/// | `SoftLinear` | never; `b`'s score `*= 1 - IoU` when `IoU > t` | - |
/// | `SoftGaussian { sigma }` | never; `b`'s score `*= exp(-IoU^2 / sigma)` | - |
/// | `WeightedDiou { .., beta }` | as `Diou { beta }`, and `a`'s box becomes its cluster's mean | - (the paper) |
///
/// `t` is [`NmsConfig::iou_threshold`], `d` the squared centre distance and `c` the squared
/// diagonal of the enclosing box (darknet `src/box.c`, `box_diou` / `box_diounms`). The DIoU
/// rules are evaluated in relative image coordinates when [`NmsConfig::reference_size`] is set,
/// as darknet does.
///
/// # Serde
/// With the `serde` feature, an internally tagged table: `kind` is the CLI name
/// ([`NmsMethodName`]) of the method, except `"darknet-greedynms"` for `DarknetGreedy` (the
/// CLI's `darknet` depends on the cfg), and the other keys are the variant's parameters; a
/// missing parameter takes its default ([`NmsMethod::DEFAULT_BETA`],
/// [`NmsMethod::DEFAULT_SIGMA`], [`Weighting::Mean`]), an unknown one is an error, and the
/// result is [validated](NmsMethod::validate). A bare string is the same as a table with only
/// `kind`. In an [`NmsConfig`]:
/// ```toml
/// method = { kind = "weighted-diou", weighting = "confidence-weighted", beta = 0.6 }
/// # or: method = "weighted-diou"  (beta 0.6, plain mean)
/// # or: method = { kind = "soft-gaussian", sigma = 0.3 }
/// ```
/// It always serializes as a table. `"darknet"` is rejected with
/// [`NmsError::DarknetKindRequired`]'s message: resolve it with [`NmsMethodName::resolve`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(tag = "kind", rename_all = "kebab-case")
)]
pub enum NmsMethod {
    /// Classic greedy NMS on IoU (torchvision `batched_nms`, ensemble-boxes `nms`, darknet
    /// `do_nms_sort`, darknet `src/box.c`).
    Greedy,
    /// Darknet's `DIOU_NMS` kind: suppress when `box_diounms(a, b, beta) = IoU - (d/c)^beta > t`
    /// (darknet `src/box.c`), `beta` being the cfg's `beta_nms` (darknet `src/parser.c`, default
    /// 0.6). `beta = 1` is the DIoU-NMS of Zheng et al. (AAAI 2020). Must be finite and `> 0`.
    Diou {
        /// Exponent of the distance term.
        beta: f32,
    },
    /// Darknet's `GREEDY_NMS` kind (`nms_kind=greedynms`, the kind of every cfg in `shared/`):
    /// suppress when `box_diou(a, b) = IoU - (d/c)^0.6 > t` with the exponent hard-coded in
    /// `box_diou` (darknet `src/box.c`); `beta_nms` is ignored, as in darknet. Despite its name
    /// darknet's "greedynms" is DIoU-based, not IoU-based.
    #[cfg_attr(feature = "serde", serde(rename = "darknet-greedynms"))]
    DarknetGreedy,
    /// Soft-NMS, linear decay (Bodla et al., ICCV 2017): after each pick, every remaining box with
    /// `IoU > t` has its score multiplied by `1 - IoU`; boxes whose score falls to
    /// `<= score_threshold` are dropped; the next pick is the highest current score.
    SoftLinear,
    /// Soft-NMS, Gaussian decay (Bodla et al., ICCV 2017): every remaining box's score is
    /// multiplied by `exp(-IoU^2 / sigma)` (as in the authors' code and ensemble-boxes; the
    /// IoU threshold is not used). `sigma` must be finite and `> 0`.
    SoftGaussian {
        /// Width of the Gaussian penalty; 0.5 in the paper and in ensemble-boxes.
        sigma: f32,
    },
    /// The paper's weighted DIoU-NMS (§IV.A): the keep/suppress decisions are those of
    /// `Diou { beta }` (with `beta = 0.6` they equal `DarknetGreedy`, the kind YOLOv4's cfgs use),
    /// and each kept box's corners become the mean of itself and the boxes it suppresses, all of
    /// which have a score above [`NmsConfig::score_threshold`]. The score is left as it was.
    WeightedDiou {
        /// Plain or score-weighted mean.
        weighting: Weighting,
        /// Exponent of the DIoU distance term, as in `Diou`; must be finite and `> 0`.
        beta: f32,
    },
}

impl NmsMethod {
    /// Darknet's default `beta_nms` (`option_find_float_quiet(options, "beta_nms", 0.6)`, darknet
    /// `src/parser.c`), also the exponent `box_diou` hard-codes.
    pub const DEFAULT_BETA: f32 = 0.6;
    /// The Gaussian soft-NMS width of Bodla et al. and of ensemble-boxes.
    pub const DEFAULT_SIGMA: f32 = 0.5;

    /// The paper's method with its defaults: plain mean, `beta = 0.6` (YOLOv4's DIoU-NMS).
    #[must_use]
    pub const fn weighted_diou() -> Self {
        Self::WeightedDiou {
            weighting: Weighting::Mean,
            beta: Self::DEFAULT_BETA,
        }
    }

    /// The method darknet runs for a cfg, from the last `[yolo]` layer's `nms_kind` and
    /// `beta_nms` (darknet's detector reads `l = net.layers[net.n - 1]` and calls
    /// `if (l.nms_kind == DEFAULT_NMS) do_nms_sort(dets, nboxes, l.classes, nms); else
    /// diounms_sort(dets, nboxes, l.classes, nms, l.nms_kind, l.beta_nms);`, darknet
    /// `src/detector.c` `test_detector`).
    ///
    /// | `nms_kind` | darknet | result |
    /// |---|---|---|
    /// | `default` (also the value when absent) | `DEFAULT_NMS`: `do_nms_sort`, `box_iou > thresh` | [`NmsMethod::Greedy`] |
    /// | `greedynms` | `GREEDY_NMS`: `box_diou > thresh` | [`NmsMethod::DarknetGreedy`] (`beta_nms` unused) |
    /// | `diounms` | `DIOU_NMS`: `box_diounms(a, b, beta_nms) > thresh` | [`NmsMethod::Diou`] `{ beta: beta_nms }` |
    /// | `cornersnms` | see below | [`NmsMethod::Greedy`] |
    ///
    /// `cornersnms`: `parse_yolo` does not know it and falls back to `DEFAULT_NMS`
    /// (`do_nms_sort`); `parse_gaussian_yolo` maps it to `CORNERS_NMS`, whose branch in
    /// `diounms_sort` is `box_iou(a, b) > thresh` with its corner-merging code commented out
    /// (darknet `src/parser.c`, `src/box.c`). Both are plain IoU greedy NMS.
    ///
    /// # Errors
    /// [`NmsError::UnknownDarknetNmsKind`] for any other value (darknet would silently use
    /// `DEFAULT_NMS`; map the error to [`NmsMethod::Greedy`] to mimic that), and
    /// [`NmsError::InvalidParameter`] for a `diounms` `beta_nms` that is not finite and `> 0`.
    /// Names are case-sensitive, as darknet's `strcmp`.
    pub fn from_darknet_nms_kind(kind: &str, beta_nms: f32) -> Result<Self, NmsError> {
        let method = match kind {
            "default" | "cornersnms" => Self::Greedy,
            "greedynms" => Self::DarknetGreedy,
            "diounms" => Self::Diou { beta: beta_nms },
            other => return Err(NmsError::UnknownDarknetNmsKind(other.to_string())),
        };
        method.validate()?;
        Ok(method)
    }

    /// Checks the method's own parameters (see each variant).
    ///
    /// # Errors
    /// [`NmsError::InvalidParameter`] naming the parameter.
    pub fn validate(&self) -> Result<(), NmsError> {
        match *self {
            Self::Greedy | Self::DarknetGreedy | Self::SoftLinear => Ok(()),
            Self::Diou { beta } | Self::WeightedDiou { beta, .. } => positive_finite("beta", beta),
            Self::SoftGaussian { sigma } => positive_finite("sigma", sigma),
        }
    }

    /// The CLI name this method is selected by (`DarknetGreedy` has none of its own: it is what
    /// `darknet` resolves to for `nms_kind=greedynms` cfgs, and is reported as `darknet`).
    #[must_use]
    pub const fn name(&self) -> NmsMethodName {
        match self {
            Self::Greedy => NmsMethodName::Greedy,
            Self::Diou { .. } => NmsMethodName::Diou,
            Self::DarknetGreedy => NmsMethodName::Darknet,
            Self::SoftLinear => NmsMethodName::SoftLinear,
            Self::SoftGaussian { .. } => NmsMethodName::SoftGaussian,
            Self::WeightedDiou { .. } => NmsMethodName::WeightedDiou,
        }
    }
}

impl fmt::Display for NmsMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Greedy => f.write_str("greedy"),
            Self::Diou { beta } => write!(f, "diou(beta={beta})"),
            Self::DarknetGreedy => f.write_str("darknet-greedynms"),
            Self::SoftLinear => f.write_str("soft-linear"),
            Self::SoftGaussian { sigma } => write!(f, "soft-gaussian(sigma={sigma})"),
            Self::WeightedDiou { weighting, beta } => {
                let w = match weighting {
                    Weighting::Mean => "mean",
                    Weighting::ConfidenceWeighted => "confidence",
                };
                write!(f, "weighted-diou({w}, beta={beta})")
            }
        }
    }
}

/// Parses the CLI names with default parameters (see [`NmsMethodName::default_method`]).
///
/// # Errors
/// [`NmsError::UnknownMethod`], or [`NmsError::DarknetKindRequired`] for `darknet`.
impl FromStr for NmsMethod {
    type Err = NmsError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        s.parse::<NmsMethodName>()?.default_method()
    }
}

/// The names a command line offers: `greedy|diou|darknet|soft-linear|soft-gaussian|weighted-diou`.
///
/// With the `serde` feature it (de)serializes as that string ([`as_str`](Self::as_str) and
/// [`FromStr`], case-sensitive): `nms = "weighted-diou"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NmsMethodName {
    /// `greedy`: [`NmsMethod::Greedy`].
    Greedy,
    /// `diou`: [`NmsMethod::Diou`].
    Diou,
    /// `darknet`: whatever the cfg's `nms_kind` selects, see [`NmsMethod::from_darknet_nms_kind`].
    Darknet,
    /// `soft-linear`: [`NmsMethod::SoftLinear`].
    SoftLinear,
    /// `soft-gaussian`: [`NmsMethod::SoftGaussian`].
    SoftGaussian,
    /// `weighted-diou`: [`NmsMethod::WeightedDiou`], the paper's method.
    WeightedDiou,
}

impl NmsMethodName {
    /// Every name, in CLI order.
    pub const ALL: [Self; 6] = [
        Self::Greedy,
        Self::Diou,
        Self::Darknet,
        Self::SoftLinear,
        Self::SoftGaussian,
        Self::WeightedDiou,
    ];

    /// The CLI string.
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Greedy => "greedy",
            Self::Diou => "diou",
            Self::Darknet => "darknet",
            Self::SoftLinear => "soft-linear",
            Self::SoftGaussian => "soft-gaussian",
            Self::WeightedDiou => "weighted-diou",
        }
    }

    /// The method with default parameters: `diou` → `Diou { beta: 0.6 }`, `soft-gaussian` →
    /// `SoftGaussian { sigma: 0.5 }`, `weighted-diou` → [`NmsMethod::weighted_diou`].
    ///
    /// # Errors
    /// [`NmsError::DarknetKindRequired`] for `darknet`: use [`NmsMethodName::resolve`].
    pub fn default_method(self) -> Result<NmsMethod, NmsError> {
        Ok(match self {
            Self::Greedy => NmsMethod::Greedy,
            Self::Diou => NmsMethod::Diou {
                beta: NmsMethod::DEFAULT_BETA,
            },
            Self::Darknet => return Err(NmsError::DarknetKindRequired),
            Self::SoftLinear => NmsMethod::SoftLinear,
            Self::SoftGaussian => NmsMethod::SoftGaussian {
                sigma: NmsMethod::DEFAULT_SIGMA,
            },
            Self::WeightedDiou => NmsMethod::weighted_diou(),
        })
    }

    /// The method for a model whose last `[yolo]` layer has `nms_kind` (`"default"` when the cfg
    /// omits it) and `beta_nms` (0.6 when omitted): `darknet` goes through
    /// [`NmsMethod::from_darknet_nms_kind`], `diou` and `weighted-diou` take the cfg's
    /// `beta_nms`, the rest their defaults.
    ///
    /// # Errors
    /// Those of [`NmsMethod::from_darknet_nms_kind`] and [`NmsMethod::validate`].
    pub fn resolve(self, nms_kind: &str, beta_nms: f32) -> Result<NmsMethod, NmsError> {
        let method = match self {
            Self::Darknet => return NmsMethod::from_darknet_nms_kind(nms_kind, beta_nms),
            Self::Diou => NmsMethod::Diou { beta: beta_nms },
            Self::WeightedDiou => NmsMethod::WeightedDiou {
                weighting: Weighting::Mean,
                beta: beta_nms,
            },
            other => other.default_method()?,
        };
        method.validate()?;
        Ok(method)
    }
}

impl fmt::Display for NmsMethodName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Parses the exact CLI strings (case-sensitive).
///
/// # Errors
/// [`NmsError::UnknownMethod`].
impl FromStr for NmsMethodName {
    type Err = NmsError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|n| n.as_str() == s)
            .ok_or_else(|| NmsError::UnknownMethod(s.to_string()))
    }
}

/// What [`nms`](crate::nms) does with a candidate whose box fails
/// [`BBox::validate`](crate::BBox::validate) or whose score is NaN/infinite. Every candidate is
/// checked, whatever its score.
///
/// With the `serde` feature: `"reject"` or `"skip"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "kebab-case")
)]
pub enum InvalidInput {
    /// Fail the call with [`NmsError::InvalidBox`] / [`NmsError::InvalidScore`] naming the first
    /// offending candidate.
    #[default]
    Reject,
    /// Leave such candidates out, as if their score were below the threshold.
    Skip,
}

/// Parameters of one NMS run. Plain data with public fields; [`NmsConfig::validate`] (called by
/// [`nms`](crate::nms) on entry) checks them.
///
/// # Serde
/// With the `serde` feature, a table of its fields (keys = field names); a missing key takes
/// its [`Default`] value, an unknown key is an error, and the result is
/// [validated](NmsConfig::validate), so an out-of-range value is an error naming its key.
/// `method` is as described at [`NmsMethod`]; `max_detections` and `reference_size` are
/// omitted for `None` (JSON: `null` also works); `reference_size` is `[width, height]`:
/// ```toml
/// method = { kind = "weighted-diou", weighting = "mean", beta = 0.6 }
/// iou_threshold = 0.45
/// score_threshold = 0.25
/// class_agnostic = false
/// max_detections = 100
/// reference_size = [1280.0, 720.0]
/// invalid_input = "reject"
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct NmsConfig {
    /// The suppression rule. Default: [`NmsMethod::Greedy`].
    pub method: NmsMethod,
    /// Suppression threshold `t` (IoU, or the DIoU criterion for the DIoU methods; the linear
    /// soft-NMS's `N_t`; unused by the Gaussian soft-NMS), in `[0, 1]`, compared with strict `>`
    /// as darknet, torchvision and ensemble-boxes do. Default 0.45, darknet's
    /// (`float nms = .45;`, darknet `src/detector.c`).
    pub iou_threshold: f32,
    /// Candidates take part only when `score > score_threshold` (strict, as darknet's
    /// `prob > thresh`, darknet `src/yolo_layer.c`); the soft-NMS methods also drop boxes whose
    /// decayed score falls to `<= score_threshold` (as ensemble-boxes' `scores > thresh`).
    /// Finite and `>= 0`. Default 0.25, darknet's `-thresh` default.
    pub score_threshold: f32,
    /// `false` (default): boxes only suppress boxes of their own class. `true`: one pool.
    pub class_agnostic: bool,
    /// Keep at most this many detections, the highest-scoring ones (after NMS, so soft-NMS
    /// ranks by decayed score). `None` (default): no limit. `Some(0)` returns nothing.
    pub max_detections: Option<usize>,
    /// `(width, height)` of the image the boxes are pixels of. When set, the DIoU methods
    /// (`Diou`, `DarknetGreedy`, `WeightedDiou`) evaluate their criterion on the boxes divided by
    /// it, i.e. in darknet's relative 0-1 coordinates (darknet `src/detector.c` asks
    /// `get_network_boxes(..., relative = 1, ...)` and its NMS runs on those). IoU does not
    /// depend on it, but the distance term does for a non-square image, so set it to reproduce
    /// darknet. `None` (default): the criterion is evaluated on the coordinates as given. Both
    /// values must be finite and `>= 1`.
    pub reference_size: Option<(f32, f32)>,
    /// Reject (default) or skip unusable candidates.
    pub invalid_input: InvalidInput,
}

impl Default for NmsConfig {
    fn default() -> Self {
        Self {
            method: NmsMethod::Greedy,
            iou_threshold: crate::darknet_defaults::NMS_THRESHOLD,
            score_threshold: crate::darknet_defaults::DETECTION_THRESHOLD,
            class_agnostic: false,
            max_detections: None,
            reference_size: None,
            invalid_input: InvalidInput::Reject,
        }
    }
}

impl NmsConfig {
    /// The default configuration with another method.
    #[must_use]
    pub fn with_method(method: NmsMethod) -> Self {
        Self {
            method,
            ..Self::default()
        }
    }

    /// What `darknet detector test` does after decoding, for a cfg whose last `[yolo]` layer has
    /// `nms_kind` / `beta_nms` and boxes in pixels of an `image_size` image: the method of
    /// [`NmsMethod::from_darknet_nms_kind`], per class, threshold 0.45, score threshold 0.25,
    /// relative coordinates (darknet `src/detector.c`).
    ///
    /// # Errors
    /// Those of [`NmsMethod::from_darknet_nms_kind`] and [`NmsConfig::validate`].
    pub fn darknet(
        nms_kind: &str,
        beta_nms: f32,
        image_size: (f32, f32),
    ) -> Result<Self, NmsError> {
        let config = Self {
            method: NmsMethod::from_darknet_nms_kind(nms_kind, beta_nms)?,
            reference_size: Some(image_size),
            ..Self::default()
        };
        config.validate()?;
        Ok(config)
    }

    /// Checks every parameter against its documented range.
    ///
    /// # Errors
    /// [`NmsError::InvalidParameter`] naming the first bad one.
    pub fn validate(&self) -> Result<(), NmsError> {
        let t = self.iou_threshold;
        if !(0.0..=1.0).contains(&t) {
            return Err(NmsError::InvalidParameter {
                name: "iou_threshold",
                value: t,
                expected: "a number in [0, 1]",
            });
        }
        let s = self.score_threshold;
        if !(s.is_finite() && s >= 0.0) {
            return Err(NmsError::InvalidParameter {
                name: "score_threshold",
                value: s,
                expected: "a finite number >= 0",
            });
        }
        self.method.validate()?;
        if let Some((w, h)) = self.reference_size {
            for (name, v) in [("reference_size.0", w), ("reference_size.1", h)] {
                if !(v.is_finite() && v >= 1.0) {
                    return Err(NmsError::InvalidParameter {
                        name,
                        value: v,
                        expected: "a finite image size >= 1",
                    });
                }
            }
        }
        Ok(())
    }
}

/// `Deserialize` of [`NmsMethod`], [`NmsMethodName`] and [`NmsConfig`] (the other types derive
/// theirs), each through its validation.
#[cfg(feature = "serde")]
mod serde_impls {
    use serde::de::{self, Deserialize, Deserializer, IntoDeserializer, MapAccess, Visitor};
    use serde::{Serialize, Serializer};

    use super::{InvalidInput, NmsConfig, NmsMethod, NmsMethodName, Weighting};
    use crate::error::NmsError;

    fn default_beta() -> f32 {
        NmsMethod::DEFAULT_BETA
    }

    fn default_sigma() -> f32 {
        NmsMethod::DEFAULT_SIGMA
    }

    /// The (absent) parameters of a method that has none: an empty struct rather than a unit
    /// variant, so that a stray key is an error instead of being ignored.
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct NoParameters {}

    /// The mirror of [`NmsMethod`] that its `Deserialize` goes through.
    #[derive(serde::Deserialize)]
    #[serde(
        rename = "NmsMethod",
        tag = "kind",
        rename_all = "kebab-case",
        deny_unknown_fields
    )]
    enum MethodFields {
        Greedy(NoParameters),
        Diou {
            #[serde(default = "default_beta")]
            beta: f32,
        },
        #[serde(rename = "darknet-greedynms")]
        DarknetGreedy(NoParameters),
        SoftLinear(NoParameters),
        SoftGaussian {
            #[serde(default = "default_sigma")]
            sigma: f32,
        },
        WeightedDiou {
            #[serde(default)]
            weighting: Weighting,
            #[serde(default = "default_beta")]
            beta: f32,
        },
    }

    impl From<MethodFields> for NmsMethod {
        fn from(fields: MethodFields) -> Self {
            match fields {
                MethodFields::Greedy(NoParameters {}) => Self::Greedy,
                MethodFields::Diou { beta } => Self::Diou { beta },
                MethodFields::DarknetGreedy(NoParameters {}) => Self::DarknetGreedy,
                MethodFields::SoftLinear(NoParameters {}) => Self::SoftLinear,
                MethodFields::SoftGaussian { sigma } => Self::SoftGaussian { sigma },
                MethodFields::WeightedDiou { weighting, beta } => {
                    Self::WeightedDiou { weighting, beta }
                }
            }
        }
    }

    fn validated<E: de::Error>(fields: MethodFields) -> Result<NmsMethod, E> {
        let method = NmsMethod::from(fields);
        method.validate().map_err(E::custom)?;
        Ok(method)
    }

    impl<'de> Deserialize<'de> for NmsMethod {
        fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
            struct MethodVisitor;

            impl<'de> Visitor<'de> for MethodVisitor {
                type Value = NmsMethod;

                fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                    f.write_str("an NMS method: its name, or a table with `kind` and parameters")
                }

                fn visit_str<E: de::Error>(self, kind: &str) -> Result<NmsMethod, E> {
                    if kind == NmsMethodName::Darknet.as_str() {
                        return Err(E::custom(NmsError::DarknetKindRequired));
                    }
                    // Exactly as `{ kind = "..." }`.
                    let table = de::value::MapDeserializer::<_, E>::new(core::iter::once((
                        "kind",
                        kind.into_deserializer(),
                    )));
                    validated(MethodFields::deserialize(table)?)
                }

                fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<NmsMethod, A::Error> {
                    validated(MethodFields::deserialize(
                        de::value::MapAccessDeserializer::new(map),
                    )?)
                }
            }

            deserializer.deserialize_any(MethodVisitor)
        }
    }

    impl Serialize for NmsMethodName {
        fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
            serializer.serialize_str(self.as_str())
        }
    }

    impl<'de> Deserialize<'de> for NmsMethodName {
        fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
            struct NameVisitor;

            impl Visitor<'_> for NameVisitor {
                type Value = NmsMethodName;

                fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                    f.write_str(
                        "one of greedy, diou, darknet, soft-linear, soft-gaussian, weighted-diou",
                    )
                }

                fn visit_str<E: de::Error>(self, name: &str) -> Result<NmsMethodName, E> {
                    name.parse().map_err(E::custom)
                }
            }

            deserializer.deserialize_str(NameVisitor)
        }
    }

    /// The mirror of [`NmsConfig`] that its `Deserialize` goes through.
    #[derive(serde::Deserialize)]
    #[serde(rename = "NmsConfig", default, deny_unknown_fields)]
    struct NmsConfigFields {
        method: NmsMethod,
        iou_threshold: f32,
        score_threshold: f32,
        class_agnostic: bool,
        max_detections: Option<usize>,
        reference_size: Option<(f32, f32)>,
        invalid_input: InvalidInput,
    }

    impl Default for NmsConfigFields {
        fn default() -> Self {
            let NmsConfig {
                method,
                iou_threshold,
                score_threshold,
                class_agnostic,
                max_detections,
                reference_size,
                invalid_input,
            } = NmsConfig::default();
            Self {
                method,
                iou_threshold,
                score_threshold,
                class_agnostic,
                max_detections,
                reference_size,
                invalid_input,
            }
        }
    }

    impl<'de> Deserialize<'de> for NmsConfig {
        fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
            let NmsConfigFields {
                method,
                iou_threshold,
                score_threshold,
                class_agnostic,
                max_detections,
                reference_size,
                invalid_input,
            } = NmsConfigFields::deserialize(deserializer)?;
            let config = Self {
                method,
                iou_threshold,
                score_threshold,
                class_agnostic,
                max_detections,
                reference_size,
                invalid_input,
            };
            config.validate().map_err(de::Error::custom)?;
            Ok(config)
        }
    }
}

fn positive_finite(name: &'static str, v: f32) -> Result<(), NmsError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(NmsError::InvalidParameter {
            name,
            value: v,
            expected: "a finite number > 0",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cli_names_round_trip() {
        for n in NmsMethodName::ALL {
            assert_eq!(n.as_str().parse::<NmsMethodName>(), Ok(n));
            assert_eq!(alloc::format!("{n}"), n.as_str());
        }
        assert!(matches!(
            "Greedy".parse::<NmsMethodName>(),
            Err(NmsError::UnknownMethod(_))
        ));
        assert_eq!("greedy".parse::<NmsMethod>(), Ok(NmsMethod::Greedy));
        assert_eq!(
            "weighted-diou".parse::<NmsMethod>(),
            Ok(NmsMethod::weighted_diou())
        );
        assert_eq!(
            "darknet".parse::<NmsMethod>(),
            Err(NmsError::DarknetKindRequired)
        );
        for n in NmsMethodName::ALL {
            let m = n.resolve("greedynms", 0.6);
            assert_eq!(m.map(|m| m.name()), Ok(n));
        }
    }

    #[test]
    fn darknet_kinds_map_as_darknet_does() {
        let k = NmsMethod::from_darknet_nms_kind;
        assert_eq!(k("default", 0.6), Ok(NmsMethod::Greedy));
        assert_eq!(k("cornersnms", 0.6), Ok(NmsMethod::Greedy));
        assert_eq!(k("greedynms", f32::NAN), Ok(NmsMethod::DarknetGreedy));
        assert_eq!(k("diounms", 0.8), Ok(NmsMethod::Diou { beta: 0.8 }));
        assert!(matches!(
            k("diounms", 0.0),
            Err(NmsError::InvalidParameter { name: "beta", .. })
        ));
        assert!(matches!(
            k("GreedyNMS", 0.6),
            Err(NmsError::UnknownDarknetNmsKind(_))
        ));
        assert_eq!(
            NmsMethodName::Diou.resolve("default", 1.0),
            Ok(NmsMethod::Diou { beta: 1.0 })
        );
        let c = NmsConfig::darknet("greedynms", 0.6, (768.0, 576.0));
        assert_eq!(
            c.map(|c| (c.method, c.iou_threshold, c.reference_size)),
            Ok((NmsMethod::DarknetGreedy, 0.45, Some((768.0, 576.0))))
        );
    }

    #[test]
    fn validation_rejects_out_of_range_parameters() {
        assert_eq!(NmsConfig::default().validate(), Ok(()));
        let iou = |t| NmsConfig {
            iou_threshold: t,
            ..NmsConfig::default()
        };
        let score = |s| NmsConfig {
            score_threshold: s,
            ..NmsConfig::default()
        };
        let bad = [
            iou(-0.1),
            iou(f32::NAN),
            iou(1.5),
            score(-0.01),
            score(f32::INFINITY),
            NmsConfig::with_method(NmsMethod::SoftGaussian { sigma: 0.0 }),
            NmsConfig::with_method(NmsMethod::SoftGaussian { sigma: -1.0 }),
            NmsConfig::with_method(NmsMethod::Diou { beta: f32::NAN }),
            NmsConfig::with_method(NmsMethod::WeightedDiou {
                weighting: Weighting::Mean,
                beta: -0.6,
            }),
            NmsConfig {
                reference_size: Some((0.5, 100.0)),
                ..NmsConfig::default()
            },
            NmsConfig {
                reference_size: Some((100.0, f32::INFINITY)),
                ..NmsConfig::default()
            },
        ];
        for c in bad {
            assert!(
                matches!(c.validate(), Err(NmsError::InvalidParameter { .. })),
                "{c:?}"
            );
        }
        // Edges of the ranges are accepted.
        for t in [0.0, 1.0] {
            let c = NmsConfig {
                iou_threshold: t,
                score_threshold: 0.0,
                ..NmsConfig::default()
            };
            assert_eq!(c.validate(), Ok(()));
        }
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use alloc::string::String;

        fn toml_error<T: serde::de::DeserializeOwned + core::fmt::Debug>(text: &str) -> String {
            match toml::from_str::<T>(text) {
                Ok(value) => panic!("{text:?} was accepted as {value:?}"),
                Err(e) => e.message().to_string(),
            }
        }

        fn json_error<T: serde::de::DeserializeOwned + core::fmt::Debug>(text: &str) -> String {
            match serde_json::from_str::<T>(text) {
                Ok(value) => panic!("{text:?} was accepted as {value:?}"),
                Err(e) => e.to_string(),
            }
        }

        fn assert_round_trips<T>(value: &T)
        where
            T: serde::Serialize + serde::de::DeserializeOwned + PartialEq + core::fmt::Debug,
        {
            let text = toml::to_string(value).unwrap();
            assert_eq!(&toml::from_str::<T>(&text).unwrap(), value, "TOML:\n{text}");
            let json = serde_json::to_string(value).unwrap();
            assert_eq!(
                &serde_json::from_str::<T>(&json).unwrap(),
                value,
                "JSON: {json}"
            );
        }

        /// Every method, with non-default parameters where it has any.
        const METHODS: [NmsMethod; 7] = [
            NmsMethod::Greedy,
            NmsMethod::Diou { beta: 1.0 },
            NmsMethod::DarknetGreedy,
            NmsMethod::SoftLinear,
            NmsMethod::SoftGaussian { sigma: 0.3 },
            NmsMethod::weighted_diou(),
            NmsMethod::WeightedDiou {
                weighting: Weighting::ConfidenceWeighted,
                beta: 0.8,
            },
        ];

        #[test]
        fn configs_round_trip() {
            assert_round_trips(&NmsConfig::default());
            for method in METHODS {
                assert_round_trips(&NmsConfig {
                    method,
                    class_agnostic: true,
                    max_detections: Some(100),
                    reference_size: Some((1280.0, 720.0)),
                    invalid_input: InvalidInput::Skip,
                    ..NmsConfig::default()
                });
            }
            assert_eq!(
                toml::to_string(&NmsConfig::default()).unwrap(),
                "iou_threshold = 0.45\nscore_threshold = 0.25\nclass_agnostic = false\n\
                 invalid_input = \"reject\"\n\n[method]\nkind = \"greedy\"\n"
            );
        }

        #[test]
        fn method_names_match_the_cli() {
            for name in NmsMethodName::ALL {
                let json = serde_json::to_string(&name).unwrap();
                assert_eq!(json, alloc::format!("\"{name}\""));
                assert_eq!(serde_json::from_str::<NmsMethodName>(&json).unwrap(), name);
            }
            let e = json_error::<NmsMethodName>("\"Greedy\"");
            assert!(e.contains("unknown NMS method \"Greedy\""), "{e}");
            // A bare name is the method with its default parameters, as on the command line.
            for name in NmsMethodName::ALL {
                let json = alloc::format!("\"{name}\"");
                match name.default_method() {
                    Ok(m) => assert_eq!(serde_json::from_str::<NmsMethod>(&json).unwrap(), m),
                    Err(e) => {
                        let message = json_error::<NmsMethod>(&json);
                        assert!(message.contains(&e.to_string()), "{message}");
                    }
                }
            }
            let tagged = serde_json::to_string(&NmsMethod::DarknetGreedy).unwrap();
            assert_eq!(tagged, r#"{"kind":"darknet-greedynms"}"#);
            let bare = serde_json::from_str::<NmsMethod>("\"darknet-greedynms\"").unwrap();
            assert_eq!(bare, NmsMethod::DarknetGreedy);
        }

        #[test]
        fn partial_documents_fill_defaults() {
            let c: NmsConfig = toml::from_str("iou_threshold = 0.5\nmethod = \"diou\"").unwrap();
            let expected = NmsConfig {
                iou_threshold: 0.5,
                ..NmsConfig::with_method(NmsMethod::Diou { beta: 0.6 })
            };
            assert_eq!(c, expected);
            let c: NmsConfig =
                toml::from_str("method = { kind = \"weighted-diou\", beta = 1.0 }").unwrap();
            let expected = NmsMethod::WeightedDiou {
                weighting: Weighting::Mean,
                beta: 1.0,
            };
            assert_eq!(c, NmsConfig::with_method(expected));
            let c: NmsConfig = toml::from_str("[method]\nkind = \"soft-gaussian\"").unwrap();
            assert_eq!(c.method, NmsMethod::SoftGaussian { sigma: 0.5 });
            let c: NmsConfig = serde_json::from_str(r#"{"max_detections": null}"#).unwrap();
            assert_eq!(c, NmsConfig::default());
            let c: NmsConfig = toml::from_str("reference_size = [768, 576]").unwrap();
            assert_eq!(c.reference_size, Some((768.0, 576.0)));
        }

        #[test]
        fn unknown_keys_and_kinds_are_named() {
            let e = toml_error::<NmsConfig>("iou_treshold = 0.5");
            assert!(e.contains("unknown field `iou_treshold`"), "{e}");
            let e = toml_error::<NmsConfig>("method = { kind = \"diou\", sigma = 0.5 }");
            assert!(e.contains("unknown field `sigma`"), "{e}");
            let e = toml_error::<NmsConfig>("method = { kind = \"greedy\", beta = 0.6 }");
            assert!(e.contains("unknown field `beta`"), "{e}");
            let e = toml_error::<NmsConfig>("method = { kind = \"nms\" }");
            assert!(e.contains("unknown variant `nms`"), "{e}");
            let e = toml_error::<NmsConfig>("method = \"soft\"");
            assert!(e.contains("unknown variant `soft`"), "{e}");
            let e = toml_error::<NmsConfig>("method = { beta = 0.6 }");
            assert!(e.contains("missing field `kind`"), "{e}");
            let e = toml_error::<NmsConfig>(
                "method = { kind = \"weighted-diou\", weighting = \"median\" }",
            );
            assert!(e.contains("unknown variant `median`"), "{e}");
            let e = toml_error::<NmsConfig>("invalid_input = \"ignore\"");
            assert!(e.contains("unknown variant `ignore`"), "{e}");
        }

        #[test]
        fn out_of_range_values_are_named() {
            let e = toml_error::<NmsConfig>("iou_threshold = 1.5");
            assert_eq!(
                e,
                "iou_threshold = 1.5 is out of range: expected a number in [0, 1]"
            );
            let e = toml_error::<NmsConfig>("score_threshold = -0.25");
            assert!(
                e.starts_with("score_threshold = -0.25 is out of range"),
                "{e}"
            );
            let e = toml_error::<NmsConfig>("method = { kind = \"diou\", beta = -1.0 }");
            assert!(e.starts_with("beta = -1 is out of range"), "{e}");
            let e = toml_error::<NmsMethod>("kind = \"soft-gaussian\"\nsigma = 0.0");
            assert!(e.starts_with("sigma = 0 is out of range"), "{e}");
            let e = toml_error::<NmsConfig>("reference_size = [1280.0, 0.0]");
            assert!(e.starts_with("reference_size.1 = 0 is out of range"), "{e}");
            let e = json_error::<NmsConfig>(r#"{"max_detections": -1}"#);
            assert!(e.contains("-1"), "{e}");
        }
    }
}

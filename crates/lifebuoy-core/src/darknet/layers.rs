//! Typed Darknet layers: cfg sections → [`NetworkSpec`] with shapes, parameter counts and FLOPs.
//!
//! Option names, defaults and shape formulas follow AlexeyAB darknet's `src/parser.c`
//! (`parse_net_options`, `parse_convolutional`, `parse_route`, `parse_shortcut`, `parse_maxpool`,
//! `parse_upsample`, `parse_scale_channels`, `parse_yolo`) and the layers' `make_*_layer`
//! functions. Options that only matter for training are accepted and ignored; options darknet
//! does not know are reported in [`NetworkSpec::unused_options`] (darknet prints "Unused field");
//! options that would change inference in a way this library does not implement are errors.
// Parses input-derived data: no indexing that could panic (see HOSTILE_INPUTS.md).
#![cfg_attr(not(test), deny(clippy::indexing_slicing))]

use std::fmt;

use crate::darknet::cfg::{CfgOption, CfgSection, parse_cfg_bytes};
use crate::error::CfgError;

/// Resource limits checked while a cfg is turned into a [`NetworkSpec`], before anything large
/// is allocated.
///
/// With the defaults, `max_activation_floats` (2^31 floats, 8 GiB: the sum of every layer's
/// output, a bound on what a forward pass can hold) is the one that binds for real networks:
/// yolov4.cfg needs 0.30 GiB at 416 x 416, 1.83 GiB at 1024 and 7.32 GiB at 2048 (accepted),
/// 29.3 GiB at 4096 (rejected); yolov4-lifebuoy.cfg 0.35 GiB at 416 and 8.57 GiB at 2048
/// (rejected). Raise it (or lower it, to the device's memory) as needed; the other defaults
/// admit every published YOLO cfg at up to 4096 x 4096.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Largest accepted network input width or height, in pixels.
    pub max_input_side: usize,
    /// Largest accepted number of input channels.
    pub max_input_channels: usize,
    /// Largest accepted number of layers.
    pub max_layers: usize,
    /// Largest accepted `filters` (or channel count) of one layer.
    pub max_channels: usize,
    /// Largest accepted total number of parameters (floats in the weights file).
    pub max_parameters: u64,
    /// Largest accepted sum of all layer outputs for one image, in floats (a bound on the
    /// activation memory a forward pass may need).
    pub max_activation_floats: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_input_side: 4096,
            max_input_channels: 64,
            max_layers: 4096,
            max_channels: 1 << 16,
            max_parameters: 1 << 31,
            max_activation_floats: 1 << 31,
        }
    }
}

/// Activation functions (darknet `ACTIVATION`, `src/activations.c`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `x`.
    Linear,
    /// `x > 0 ? x : 0.1 x`.
    Leaky,
    /// `max(x, 0)`.
    Relu,
    /// `1 / (1 + e^-x)`.
    Logistic,
    /// `x tanh(softplus(x))`, with darknet's softplus threshold 20.
    Mish,
    /// `x / (1 + e^-x)`.
    Swish,
    /// `tanh(x)`.
    Tanh,
    /// `min(max(x, 0), 6)`.
    Relu6,
    /// `x > 0 ? x : e^x - 1`.
    Elu,
    /// SELU with darknet's constants.
    Selu,
    /// darknet's `hard_mish`: `x > 0 ? x : (x > -2 ? x^2/2 + x : 0)`.
    HardMish,
}

impl Activation {
    /// Parses darknet's activation names (`get_activation`). Unknown names are errors here;
    /// darknet silently falls back to ReLU.
    pub fn from_darknet_name(name: &str) -> Option<Self> {
        Some(match name {
            "linear" => Self::Linear,
            "leaky" => Self::Leaky,
            "relu" => Self::Relu,
            "logistic" => Self::Logistic,
            "mish" => Self::Mish,
            "swish" => Self::Swish,
            "tanh" => Self::Tanh,
            "relu6" => Self::Relu6,
            "elu" => Self::Elu,
            "selu" => Self::Selu,
            "hard_mish" => Self::HardMish,
            _ => return None,
        })
    }

    /// The name darknet uses in cfgs.
    pub fn darknet_name(self) -> &'static str {
        match self {
            Self::Linear => "linear",
            Self::Leaky => "leaky",
            Self::Relu => "relu",
            Self::Logistic => "logistic",
            Self::Mish => "mish",
            Self::Swish => "swish",
            Self::Tanh => "tanh",
            Self::Relu6 => "relu6",
            Self::Elu => "elu",
            Self::Selu => "selu",
            Self::HardMish => "hard_mish",
        }
    }
}

/// A feature map shape for one image: channels x height x width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Shape {
    /// Channels.
    pub c: usize,
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
}

impl Shape {
    /// Number of floats (saturating at `usize::MAX`, so a shape built from a hostile cfg can be
    /// compared with a limit without overflowing).
    pub fn len(&self) -> usize {
        self.c.saturating_mul(self.h).saturating_mul(self.w)
    }

    /// Whether the shape holds no element.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} x {} x {}", self.w, self.h, self.c)
    }
}

/// `[net]`: the network input.
#[derive(Debug, Clone, PartialEq)]
pub struct NetSpec {
    /// Input width.
    pub width: usize,
    /// Input height.
    pub height: usize,
    /// Input channels (3 for RGB).
    pub channels: usize,
    /// `letter_box=1`: keep the aspect ratio and pad with 0.5 grey.
    pub letter_box: bool,
}

impl NetSpec {
    /// Checks that an input tensor is `[batch >= 1, channels, height, width]` of this network.
    pub fn check_input(&self, dims: [usize; 4]) -> Result<(), crate::error::InputError> {
        if dims[0] == 0
            || dims[1] != self.channels
            || dims[2] != self.height
            || dims[3] != self.width
        {
            return Err(crate::error::InputError::Shape {
                found: dims.to_vec(),
                channels: self.channels,
                height: self.height,
                width: self.width,
            });
        }
        Ok(())
    }
}

/// `[convolutional]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvSpec {
    /// Output channels.
    pub filters: usize,
    /// Kernel size (square).
    pub size: usize,
    /// Horizontal stride.
    pub stride_x: usize,
    /// Vertical stride.
    pub stride_y: usize,
    /// Dilation.
    pub dilation: usize,
    /// Zero padding on each side (`pad=1` means `size/2`; times `dilation`, as darknet pads).
    pub padding: usize,
    /// Channel groups (`groups = channels` is depthwise).
    pub groups: usize,
    /// Whether the layer has batch-norm parameters (folded into the conv at load).
    pub batch_normalize: bool,
    /// Activation after the convolution.
    pub activation: Activation,
}

impl ConvSpec {
    /// Floats in the kernel: `filters * (in_channels / groups) * size * size` (saturating).
    pub fn kernel_len(&self, in_channels: usize) -> usize {
        self.filters
            .saturating_mul(in_channels / self.groups.max(1))
            .saturating_mul(self.size)
            .saturating_mul(self.size)
    }

    /// Floats this layer reads from a weights file (saturating).
    pub fn parameter_count(&self, in_channels: usize) -> usize {
        let per_filter = if self.batch_normalize { 4 } else { 1 };
        self.filters
            .saturating_mul(per_filter)
            .saturating_add(self.kernel_len(in_channels))
    }
}

/// `[route]`: concatenation of earlier outputs along channels, optionally one channel group of each.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteSpec {
    /// Absolute indices of the input layers.
    pub layers: Vec<usize>,
    /// Each input's channels are split into this many groups...
    pub groups: usize,
    /// ...and this one is taken.
    pub group_id: usize,
}

/// `[shortcut]`: element-wise sum of the previous output and earlier outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct ShortcutSpec {
    /// Absolute indices of the layers added to the previous layer's output.
    pub from: Vec<usize>,
    /// Activation after the sum.
    pub activation: Activation,
}

/// `[maxpool]`.
#[derive(Debug, Clone, PartialEq)]
pub struct MaxPoolSpec {
    /// Window size.
    pub size: usize,
    /// Horizontal stride.
    pub stride_x: usize,
    /// Vertical stride.
    pub stride_y: usize,
    /// Total padding per axis: `padding / 2` before, the rest after (darknet's `-pad/2` offset).
    pub padding: usize,
}

/// `[upsample]`: nearest-neighbour upsampling times `scale`; with a negative `stride` in the
/// cfg (`reverse`), darknet instead sums each `stride x stride` block (times `scale`).
#[derive(Debug, Clone, PartialEq)]
pub struct UpsampleSpec {
    /// Integer factor (positive).
    pub stride: usize,
    /// Multiplier applied to the output.
    pub scale: f32,
    /// Downsample by block sums instead (cfg `stride` < 0).
    pub reverse: bool,
}

/// `[scale_channels]`: multiplies an earlier output per channel by the previous (C x 1 x 1)
/// output, or per position by a previous (1 x H x W) output when `scale_wh=1`. `[sam]`: the
/// element-wise product of two same-shaped outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaleChannelsSpec {
    /// Absolute index of the feature map being scaled.
    pub from: usize,
    /// Activation after the product.
    pub activation: Activation,
}

/// How darknet suppresses duplicates for a `[yolo]` layer (`nms_kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DarknetNmsKind {
    /// `nms_kind` absent: `do_nms_sort`, plain IoU.
    Default,
    /// `greedynms`: `diounms_sort` with `GREEDY_NMS`, which suppresses by IoU - (d/c)^0.6.
    Greedy,
    /// `diounms`: `diounms_sort` with `DIOU_NMS` and `beta_nms`.
    Diou,
    /// `cornersnms`.
    Corners,
}

impl DarknetNmsKind {
    /// The cfg spelling.
    pub fn darknet_name(self) -> &'static str {
        match self {
            Self::Default => "default",
            Self::Greedy => "greedynms",
            Self::Diou => "diounms",
            Self::Corners => "cornersnms",
        }
    }
}

/// `[yolo]`: decodes the previous layer's output into boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct YoloSpec {
    /// Number of classes.
    pub classes: usize,
    /// Anchors used by this layer (selected from the cfg's `anchors` by `mask`), in network
    /// input pixels, as (width, height).
    pub anchors: Vec<(f32, f32)>,
    /// The `mask` indices into all anchors.
    pub mask: Vec<usize>,
    /// Grid-sensitivity factor `scale_x_y`.
    pub scale_x_y: f32,
    /// `new_coords=1` (scaled-YOLOv4 box parametrisation, no sigmoid in the layer).
    pub new_coords: bool,
    /// NMS kind darknet uses when this is the network's last layer.
    pub nms_kind: DarknetNmsKind,
    /// `beta_nms` for `diounms`.
    pub beta_nms: f32,
}

/// The kind of a layer and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum LayerKind {
    /// `[convolutional]`.
    Conv(ConvSpec),
    /// `[route]`.
    Route(RouteSpec),
    /// `[shortcut]`.
    Shortcut(ShortcutSpec),
    /// `[maxpool]`.
    MaxPool(MaxPoolSpec),
    /// `[avgpool]`: global average pooling to C x 1 x 1.
    AvgPool,
    /// `[upsample]`.
    Upsample(UpsampleSpec),
    /// `[scale_channels]` (per channel or, with `scale_wh=1`, per position) and `[sam]`
    /// (element-wise): the product broadcasts the previous output over the `from` output.
    ScaleChannels(ScaleChannelsSpec),
    /// `[activation]`: an activation on its own.
    Activation(Activation),
    /// `[dropout]`, `[empty]`, `[silence]`: the identity at inference.
    Dropout,
    /// `[yolo]`.
    Yolo(YoloSpec),
}

impl LayerKind {
    /// Short name as in darknet's layer table.
    pub fn short_name(&self) -> &'static str {
        match self {
            Self::Conv(_) => "conv",
            Self::Route(_) => "route",
            Self::Shortcut(_) => "shortcut",
            Self::MaxPool(_) => "max",
            Self::AvgPool => "avg",
            Self::Upsample(_) => "upsample",
            Self::ScaleChannels(_) => "scale_channels",
            Self::Activation(_) => "activation",
            Self::Dropout => "dropout",
            Self::Yolo(_) => "yolo",
        }
    }
}

/// One layer with its inferred shapes.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Darknet layer index.
    pub index: usize,
    /// Cfg line of the section header.
    pub line: usize,
    /// Kind and parameters.
    pub kind: LayerKind,
    /// Input shape (of the previous layer; for a route, the shape of its first input).
    pub input: Shape,
    /// Output shape.
    pub output: Shape,
}

impl Layer {
    /// Floats this layer reads from a weights file (0 for layers without weights).
    pub fn parameter_count(&self) -> usize {
        match &self.kind {
            LayerKind::Conv(c) => c.parameter_count(self.input.c),
            _ => 0,
        }
    }

    /// Billions of floating-point operations, as darknet counts them (`l.bflops`): a conv does
    /// `2 * kernel_len * out_h * out_w`, a maxpool `size^2 * c * out_h * out_w`; others 0.
    pub fn bflops(&self) -> f64 {
        let out_hw = (self.output.h * self.output.w) as f64;
        match &self.kind {
            LayerKind::Conv(c) => 2.0 * c.kernel_len(self.input.c) as f64 * out_hw / 1e9,
            LayerKind::MaxPool(m) => (m.size * m.size * self.output.c) as f64 * out_hw / 1e9,
            _ => 0.0,
        }
    }
}

/// An option darknet does not know for its section; darknet ignores it with "Unused field".
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnusedOption {
    /// Section name.
    pub section: String,
    /// The option.
    pub option: CfgOption,
}

/// A parsed, shape-checked Darknet network description.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkSpec {
    /// The `[net]` section.
    pub net: NetSpec,
    /// The layers in darknet order.
    pub layers: Vec<Layer>,
    /// Options darknet would not use (see [`UnusedOption`]).
    pub unused_options: Vec<UnusedOption>,
}

/// Options for [`NetworkSpec::from_cfg_with`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParseOptions {
    /// Replace `[net] width, height` (darknet's `-width/-height`, or `resize_network`).
    pub input_size: Option<(usize, usize)>,
    /// Resource limits.
    pub limits: Limits,
}

impl NetworkSpec {
    /// Parses cfg text with default options.
    pub fn from_cfg(text: &str) -> Result<Self, CfgError> {
        Self::from_cfg_with(text.as_bytes(), &ParseOptions::default())
    }

    /// Parses cfg bytes (rejecting binary garbage) with the given options.
    pub fn from_cfg_with(bytes: &[u8], options: &ParseOptions) -> Result<Self, CfgError> {
        let sections = parse_cfg_bytes(bytes)?;
        Self::from_sections(&sections, options)
    }

    /// Builds the spec from parsed sections.
    pub fn from_sections(
        sections: &[CfgSection],
        options: &ParseOptions,
    ) -> Result<Self, CfgError> {
        let limits = &options.limits;
        let (first, rest) = sections.split_first().ok_or(CfgError::Empty)?;
        if first.name != "net" && first.name != "network" {
            return Err(CfgError::MissingNet {
                line: first.line,
                found: first.name.clone(),
            });
        }
        let mut unused = Vec::new();
        let net = parse_net(first, options, &mut unused)?;
        if rest.len() > limits.max_layers {
            return Err(limit("layers", rest.len() as u64, limits.max_layers as u64));
        }
        let mut layers: Vec<Layer> = Vec::with_capacity(rest.len());
        let mut parameters: u64 = 0;
        let mut activations: u64 = 0;
        let mut input = Shape {
            c: net.channels,
            h: net.height,
            w: net.width,
        };
        for (index, section) in rest.iter().enumerate() {
            let mut opts = Options::new(section);
            let layer = parse_layer(index, section, &mut opts, input, &layers, limits)?;
            unused.extend(opts.finish());
            if layer.output.c > limits.max_channels {
                return Err(limit(
                    "layer channels",
                    layer.output.c as u64,
                    limits.max_channels as u64,
                ));
            }
            parameters = parameters.saturating_add(layer.parameter_count() as u64);
            if parameters > limits.max_parameters {
                return Err(limit("parameters", parameters, limits.max_parameters));
            }
            activations = activations.saturating_add(layer.output.len() as u64);
            if activations > limits.max_activation_floats {
                return Err(limit(
                    "activation floats",
                    activations,
                    limits.max_activation_floats,
                ));
            }
            input = layer.output;
            layers.push(layer);
        }
        if layers.is_empty() {
            return Err(CfgError::Syntax {
                line: first.line,
                message: "the cfg has no layers after [net]".into(),
            });
        }
        Ok(Self {
            net,
            layers,
            unused_options: unused,
        })
    }

    /// Indices of the `[yolo]` layers.
    pub fn yolo_layers(&self) -> Vec<usize> {
        self.layers
            .iter()
            .filter(|l| matches!(l.kind, LayerKind::Yolo(_)))
            .map(|l| l.index)
            .collect()
    }

    /// Total floats in the weights file after the header.
    pub fn parameter_count(&self) -> u64 {
        self.layers.iter().fold(0u64, |sum, l| {
            sum.saturating_add(l.parameter_count() as u64)
        })
    }

    /// Total BFLOPs, as darknet's "Total BFLOPS".
    pub fn bflops(&self) -> f64 {
        self.layers.iter().map(Layer::bflops).sum()
    }

    /// The NMS kind darknet's detector uses: that of the last layer if it is a `[yolo]`.
    pub fn darknet_nms(&self) -> (DarknetNmsKind, f32) {
        match self.layers.last().map(|l| &l.kind) {
            Some(LayerKind::Yolo(y)) => (y.nms_kind, y.beta_nms),
            _ => (DarknetNmsKind::Default, 0.6),
        }
    }

    /// A layer table like darknet prints when it loads a network.
    pub fn summary(&self) -> String {
        let mut out =
            String::from("   layer   filters  size/strd(dil)      input                output\n");
        for l in &self.layers {
            let body = match &l.kind {
                LayerKind::Conv(c) => {
                    let filters = if c.groups > 1 {
                        format!("{:4}/{:4}", c.filters, c.groups)
                    } else {
                        format!("{:4}     ", c.filters)
                    };
                    format!(
                        "conv   {filters}  {:2} x{:2}/{:2}   {:>16} -> {:>16} {:.3} BF",
                        c.size,
                        c.size,
                        c.stride_x,
                        l.input.to_string(),
                        l.output.to_string(),
                        l.bflops()
                    )
                }
                LayerKind::MaxPool(m) => format!(
                    "max              {:2}x{:2}/{:2}   {:>16} -> {:>16} {:.3} BF",
                    m.size,
                    m.size,
                    m.stride_x,
                    l.input.to_string(),
                    l.output.to_string(),
                    l.bflops()
                ),
                LayerKind::Route(r) => {
                    let ids: Vec<String> = r.layers.iter().map(|i| i.to_string()).collect();
                    format!(
                        "route  {:<28} -> {:>16}",
                        ids.join(" "),
                        l.output.to_string()
                    )
                }
                LayerKind::Shortcut(s) => {
                    let ids: Vec<String> = s.from.iter().map(|i| i.to_string()).collect();
                    format!(
                        "shortcut from {:<21} -> {:>16}",
                        ids.join(","),
                        l.output.to_string()
                    )
                }
                LayerKind::Upsample(u) => format!(
                    "upsample          {:2}x       {:>16} -> {:>16}",
                    u.stride,
                    l.input.to_string(),
                    l.output.to_string()
                ),
                LayerKind::AvgPool => format!(
                    "avg                           {:>16} -> {:>16}",
                    l.input.to_string(),
                    l.output.to_string()
                ),
                LayerKind::ScaleChannels(s) => format!(
                    "scale_channels from {:<15} -> {:>16}",
                    s.from,
                    l.output.to_string()
                ),
                LayerKind::Activation(a) => format!(
                    "activation {:<24} -> {:>16}",
                    a.darknet_name(),
                    l.output.to_string()
                ),
                LayerKind::Dropout => format!(
                    "dropout                       {:>16} -> {:>16}",
                    l.input.to_string(),
                    l.output.to_string()
                ),
                LayerKind::Yolo(y) => format!(
                    "yolo   classes {} anchors {}   {:>16}",
                    y.classes,
                    y.anchors.len(),
                    l.output.to_string()
                ),
            };
            out.push_str(&format!("{:4} {body}\n", l.index));
        }
        out.push_str(&format!("Total BFLOPS {:.3}\n", self.bflops()));
        out
    }
}

fn limit(what: &str, value: u64, limit: u64) -> CfgError {
    CfgError::Limit {
        what: what.into(),
        value,
        limit,
    }
}

/// Option access that records which keys were read.
struct Options<'a> {
    section: &'a CfgSection,
    used: Vec<bool>,
}

impl<'a> Options<'a> {
    fn new(section: &'a CfgSection) -> Self {
        Self {
            section,
            used: vec![false; section.options.len()],
        }
    }

    fn take(&mut self, key: &str) -> Option<&'a CfgOption> {
        let mut found = None;
        for (o, used) in self.section.options.iter().zip(self.used.iter_mut()) {
            if o.key == key {
                *used = true;
                if found.is_none() {
                    found = Some(o);
                }
            }
        }
        found
    }

    fn bad(&self, o: &CfgOption, message: impl Into<String>) -> CfgError {
        CfgError::BadValue {
            line: o.line,
            section: self.section.name.clone(),
            key: o.key.clone(),
            value: o.value.clone(),
            message: message.into(),
        }
    }

    fn int(&mut self, key: &str, default: i64) -> Result<i64, CfgError> {
        match self.take(key) {
            None => Ok(default),
            Some(o) => parse_int(&o.value).ok_or_else(|| self.bad(o, "expected an integer")),
        }
    }

    /// An integer in `[min, max]`.
    fn int_in(&mut self, key: &str, default: i64, min: i64, max: i64) -> Result<i64, CfgError> {
        let v = self.int(key, default)?;
        if v < min || v > max {
            let o = self.take(key);
            return Err(match o {
                Some(o) => self.bad(o, format!("must be between {min} and {max}")),
                None => CfgError::BadValue {
                    line: self.section.line,
                    section: self.section.name.clone(),
                    key: key.into(),
                    value: v.to_string(),
                    message: format!("default must be between {min} and {max}"),
                },
            });
        }
        Ok(v)
    }

    fn usize_in(
        &mut self,
        key: &str,
        default: usize,
        min: usize,
        max: usize,
    ) -> Result<usize, CfgError> {
        Ok(self.int_in(key, default as i64, min as i64, max as i64)? as usize)
    }

    fn float(&mut self, key: &str, default: f32) -> Result<f32, CfgError> {
        match self.take(key) {
            None => Ok(default),
            Some(o) => match o.value.parse::<f32>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(self.bad(o, "expected a finite number")),
            },
        }
    }

    fn string(&mut self, key: &str) -> Option<&'a CfgOption> {
        self.take(key)
    }

    fn int_list(&mut self, key: &str) -> Result<Option<(Vec<i64>, &'a CfgOption)>, CfgError> {
        let Some(o) = self.take(key) else {
            return Ok(None);
        };
        let mut out = Vec::new();
        for part in o.value.split(',').filter(|p| !p.is_empty()) {
            out.push(
                parse_int(part)
                    .ok_or_else(|| self.bad(o, format!("`{part}` is not an integer")))?,
            );
        }
        if out.is_empty() {
            return Err(self.bad(o, "empty list"));
        }
        Ok(Some((out, o)))
    }

    fn float_list(&mut self, key: &str) -> Result<Option<(Vec<f32>, &'a CfgOption)>, CfgError> {
        let Some(o) = self.take(key) else {
            return Ok(None);
        };
        let mut out = Vec::new();
        for part in o.value.split(',').filter(|p| !p.is_empty()) {
            match part.parse::<f32>() {
                Ok(v) if v.is_finite() => out.push(v),
                _ => return Err(self.bad(o, format!("`{part}` is not a finite number"))),
            }
        }
        Ok(Some((out, o)))
    }

    fn activation(&mut self, default: Activation) -> Result<Activation, CfgError> {
        match self.take("activation") {
            None => Ok(default),
            Some(o) => Activation::from_darknet_name(&o.value).ok_or_else(|| {
                self.unsupported(o, "unknown activation (darknet would silently use relu)")
            }),
        }
    }

    fn unsupported(&self, o: &CfgOption, reason: &str) -> CfgError {
        CfgError::Unsupported {
            line: o.line,
            section: self.section.name.clone(),
            key: o.key.clone(),
            value: o.value.clone(),
            reason: reason.into(),
        }
    }

    /// Errors if `key` is present with a value other than one of `neutral`.
    fn reject_unless(&mut self, key: &str, neutral: &[&str], reason: &str) -> Result<(), CfgError> {
        if let Some(o) = self.take(key)
            && !neutral.contains(&o.value.as_str())
        {
            return Err(self.unsupported(o, reason));
        }
        Ok(())
    }

    /// Marks training-only keys as used.
    fn ignore(&mut self, keys: &[&str]) {
        for k in keys {
            self.take(k);
        }
    }

    fn finish(self) -> Vec<UnusedOption> {
        self.section
            .options
            .iter()
            .zip(&self.used)
            .filter(|(_, used)| !**used)
            .map(|(o, _)| UnusedOption {
                section: self.section.name.clone(),
                option: o.clone(),
            })
            .collect()
    }
}

/// darknet reads integers with `atoi`; accept plain integers and integral decimals ("1.0").
fn parse_int(s: &str) -> Option<i64> {
    if let Ok(v) = s.parse::<i64>() {
        return Some(v);
    }
    match s.parse::<f64>() {
        Ok(f) if f.is_finite() && f.fract() == 0.0 && f.abs() < 9e15 => Some(f as i64),
        _ => None,
    }
}

const NET_TRAINING_KEYS: &[&str] = &[
    "batch",
    "subdivisions",
    "momentum",
    "decay",
    "angle",
    "saturation",
    "exposure",
    "hue",
    "learning_rate",
    "burn_in",
    "max_batches",
    "policy",
    "steps",
    "scales",
    "step",
    "gamma",
    "power",
    "mosaic",
    "mosaic_bound",
    "cutmix",
    "mixup",
    "blur",
    "gaussian_noise",
    "flip",
    "aspect",
    "jitter",
    "max_chart_loss",
    "track",
    "time_steps",
    "augment_speed",
    "sequential_subdivisions",
    "try_fix_nan",
    "loss_scale",
    "dynamic_minibatch",
    "optimized_memory",
    "workspace_size_limit_MB",
    "adam",
    "B1",
    "B2",
    "eps",
    "min_crop",
    "max_crop",
    "center",
    "label_smooth_eps",
    "resize_step",
    "attention",
    "adversarial_lr",
    "contrastive",
    "unsupervised",
    "seq_scales",
    "num_boxes",
    "train_images_num",
    "inputs",
    "max",
    "min",
    "letter_box_train",
    "burn_in_power",
    "random",
    "cosine_restart",
    "skip_steps",
    "equidistant_point",
    "rgb",
    "steps_ratio",
    "max_dist",
];

fn parse_net(
    section: &CfgSection,
    options: &ParseOptions,
    unused: &mut Vec<UnusedOption>,
) -> Result<NetSpec, CfgError> {
    let limits = &options.limits;
    let mut o = Options::new(section);
    let side = limits.max_input_side as i64;
    let mut width = o.int_in("width", 0, 0, i64::MAX)?;
    let mut height = o.int_in("height", 0, 0, i64::MAX)?;
    let channels = o.int_in("channels", 0, 0, i64::MAX)?;
    let letter_box = o.int_in("letter_box", 0, 0, 1)? == 1;
    o.ignore(NET_TRAINING_KEYS);
    if let Some((w, h)) = options.input_size {
        width = w as i64;
        height = h as i64;
    }
    if width <= 0 || height <= 0 || channels <= 0 {
        return Err(CfgError::Syntax {
            line: section.line,
            message: format!(
                "[net] needs positive width, height and channels (got {width}x{height}x{channels})"
            ),
        });
    }
    if width > side || height > side {
        return Err(limit(
            "network input side",
            width.max(height) as u64,
            side as u64,
        ));
    }
    if channels > limits.max_input_channels as i64 {
        return Err(limit(
            "input channels",
            channels as u64,
            limits.max_input_channels as u64,
        ));
    }
    unused.extend(o.finish());
    Ok(NetSpec {
        width: width as usize,
        height: height as usize,
        channels: channels as usize,
        letter_box,
    })
}

fn layer_error(index: usize, section: &CfgSection, message: impl Into<String>) -> CfgError {
    CfgError::Layer {
        index,
        section: section.name.clone(),
        line: section.line,
        message: message.into(),
    }
}

/// Resolves a darknet layer reference of layer `index` (`layers` are the layers before it):
/// negative values count back from `index`. Returns the layer's index and output shape.
fn resolve_ref(
    index: usize,
    value: i64,
    section: &CfgSection,
    key: &str,
    layers: &[Layer],
) -> Result<(usize, Shape), CfgError> {
    let abs = if value < 0 {
        index as i64 + value
    } else {
        value
    };
    let earlier = usize::try_from(abs)
        .ok()
        .filter(|&a| a < index)
        .and_then(|a| Some((a, layers.get(a)?.output)));
    earlier.ok_or_else(|| {
        layer_error(
            index,
            section,
            format!("{key}={value} refers to layer {abs}, but only layers 0..{index} precede it"),
        )
    })
}

fn parse_layer(
    index: usize,
    section: &CfgSection,
    o: &mut Options<'_>,
    input: Shape,
    layers: &[Layer],
    limits: &Limits,
) -> Result<Layer, CfgError> {
    let max_ch = limits.max_channels;
    let (kind, layer_input, output) = match section.name.as_str() {
        "convolutional" | "conv" => {
            let filters = o.usize_in("filters", 1, 1, max_ch)?;
            let size = o.usize_in("size", 1, 1, 1 << 10)?;
            let stride = o.usize_in("stride", 1, 1, 1 << 10)?;
            let stride_x = o.usize_in("stride_x", stride, 1, 1 << 10)?;
            let stride_y = o.usize_in("stride_y", stride, 1, 1 << 10)?;
            let mut dilation = o.usize_in("dilation", 1, 1, 1 << 10)?;
            if size == 1 {
                dilation = 1;
            }
            let pad = o.int("pad", 0)?;
            let mut padding = o.usize_in("padding", 0, 0, 1 << 10)?;
            if pad != 0 {
                padding = size / 2;
            }
            let groups = o.usize_in("groups", 1, 1, max_ch)?;
            let mut batch_normalize = o.int_in("batch_normalize", 0, 0, 1)? == 1;
            // cbn (cross-iteration BN) only changes training; its weights are BN weights.
            if o.int_in("cbn", 0, 0, 1)? == 1 {
                batch_normalize = true;
            }
            let activation = o.activation(Activation::Logistic)?;
            o.reject_unless("xnor", &["0"], "XNOR convolutions")?;
            o.reject_unless(
                "antialiasing",
                &["0"],
                "anti-aliased (blur-pool) convolutions",
            )?;
            o.reject_unless("share_index", &[], "weights shared with another layer")?;
            o.reject_unless("flipped", &["0"], "transposed kernels")?;
            // No effect on AlexeyAB's CPU forward pass (training-time or GPU-only options).
            o.ignore(&[
                "binary",
                "bin_output",
                "sway",
                "rotate",
                "stretch",
                "stretch_sway",
                "dot",
                "angle",
                "grad_centr",
                "reverse",
                "coordconv",
                "stream",
                "wait_stream",
                "assisted_excitation",
                "stopbackward",
                "train_only_bn",
                "learning_rate",
                "deform",
            ]);
            if !input.c.is_multiple_of(groups) {
                return Err(layer_error(
                    index,
                    section,
                    format!(
                        "groups={groups} does not divide the {} input channels",
                        input.c
                    ),
                ));
            }
            if filters % groups != 0 {
                return Err(layer_error(
                    index,
                    section,
                    format!("groups={groups} does not divide filters={filters}"),
                ));
            }
            // darknet sizes the output as (in + 2 pad - size) / stride + 1 but pads the dilated
            // kernel by pad * dilation; the two agree only when the dilated kernel is "same".
            let out_w = conv_out(input.w, padding, size, stride_x);
            let out_h = conv_out(input.h, padding, size, stride_y);
            let (Some(w), Some(h)) = (out_w, out_h) else {
                return Err(layer_error(
                    index,
                    section,
                    format!("a {size}x{size} kernel does not fit the {input} input"),
                ));
            };
            let span = dilation * (size - 1) + 1;
            if dilation > 1
                && (conv_out(input.w, padding * dilation, span, stride_x) != Some(w)
                    || conv_out(input.h, padding * dilation, span, stride_y) != Some(h))
            {
                return Err(layer_error(
                    index,
                    section,
                    format!(
                        "dilation={dilation} with padding={padding} is inconsistent in darknet itself (its output size ignores dilation)"
                    ),
                ));
            }
            let spec = ConvSpec {
                filters,
                size,
                stride_x,
                stride_y,
                dilation,
                padding: padding * dilation,
                groups,
                batch_normalize,
                activation,
            };
            (LayerKind::Conv(spec), input, Shape { c: filters, h, w })
        }
        "route" => {
            let Some((refs, _)) = o.int_list("layers")? else {
                return Err(CfgError::MissingOption {
                    line: section.line,
                    section: section.name.clone(),
                    key: "layers".into(),
                });
            };
            let groups = o.usize_in("groups", 1, 1, max_ch)?;
            let group_id = o.usize_in("group_id", 0, 0, groups - 1)?;
            let mut resolved = Vec::with_capacity(refs.len());
            for r in refs {
                resolved.push(resolve_ref(index, r, section, "layers", layers)?);
            }
            // `int_list` never returns an empty list.
            let Some(&(first_index, first)) = resolved.first() else {
                return Err(CfgError::MissingOption {
                    line: section.line,
                    section: section.name.clone(),
                    key: "layers".into(),
                });
            };
            let mut c = 0;
            for &(r, s) in &resolved {
                if s.w != first.w || s.h != first.h {
                    return Err(layer_error(
                        index,
                        section,
                        format!(
                            "route inputs differ in size: layer {first_index} is {first} but layer {r} is {s}"
                        ),
                    ));
                }
                if s.c % groups != 0 {
                    return Err(layer_error(
                        index,
                        section,
                        format!(
                            "groups={groups} does not divide the {} channels of layer {r}",
                            s.c
                        ),
                    ));
                }
                c += s.c / groups;
            }
            (
                LayerKind::Route(RouteSpec {
                    layers: resolved.iter().map(|&(r, _)| r).collect(),
                    groups,
                    group_id,
                }),
                first,
                Shape { c, ..first },
            )
        }
        "shortcut" => {
            let Some((refs, _)) = o.int_list("from")? else {
                return Err(CfgError::MissingOption {
                    line: section.line,
                    section: section.name.clone(),
                    key: "from".into(),
                });
            };
            let activation = o.activation(Activation::Linear)?;
            o.reject_unless("weights_type", &["none"], "weighted shortcuts")?;
            o.ignore(&["weights_normalization"]);
            if index == 0 {
                return Err(layer_error(
                    index,
                    section,
                    "a shortcut cannot be the first layer",
                ));
            }
            let mut from = Vec::with_capacity(refs.len());
            for r in refs {
                let (abs, s) = resolve_ref(index, r, section, "from", layers)?;
                if s != input {
                    return Err(layer_error(
                        index,
                        section,
                        format!(
                            "shortcut adds layer {abs} ({s}) to the previous layer's output ({input}): shapes differ"
                        ),
                    ));
                }
                from.push(abs);
            }
            (
                LayerKind::Shortcut(ShortcutSpec { from, activation }),
                input,
                input,
            )
        }
        "maxpool" | "max" => {
            let stride = o.usize_in("stride", 1, 1, 1 << 10)?;
            let stride_x = o.usize_in("stride_x", stride, 1, 1 << 10)?;
            let stride_y = o.usize_in("stride_y", stride, 1, 1 << 10)?;
            let size = o.usize_in("size", stride, 1, 1 << 10)?;
            let padding = o.usize_in("padding", size - 1, 0, 1 << 10)?;
            o.reject_unless("maxpool_depth", &["0"], "maxpool across channels")?;
            o.reject_unless("antialiasing", &["0"], "anti-aliased max-pooling")?;
            o.ignore(&["out_channels"]);
            let w = pool_out(input.w, padding, size, stride_x);
            let h = pool_out(input.h, padding, size, stride_y);
            let (Some(w), Some(h)) = (w, h) else {
                return Err(layer_error(
                    index,
                    section,
                    format!("a {size}x{size} window does not fit the {input} input"),
                ));
            };
            (
                LayerKind::MaxPool(MaxPoolSpec {
                    size,
                    stride_x,
                    stride_y,
                    padding,
                }),
                input,
                Shape { c: input.c, h, w },
            )
        }
        "avgpool" | "avg" => (
            LayerKind::AvgPool,
            input,
            Shape {
                c: input.c,
                h: 1,
                w: 1,
            },
        ),
        "upsample" => {
            let stride = o.int_in("stride", 2, -(1 << 10), 1 << 10)?;
            let scale = o.float("scale", 1.0)?;
            if stride == 0 {
                let opt = section.find("stride").cloned().unwrap_or(CfgOption {
                    key: "stride".into(),
                    value: "0".into(),
                    line: section.line,
                });
                return Err(o.bad(&opt, "must not be 0"));
            }
            let s = stride.unsigned_abs() as usize;
            let reverse = stride < 0;
            let (h, w) = if reverse {
                (input.h / s, input.w / s)
            } else {
                (input.h * s, input.w * s)
            };
            (
                LayerKind::Upsample(UpsampleSpec {
                    stride: s,
                    scale,
                    reverse,
                }),
                input,
                Shape { c: input.c, h, w },
            )
        }
        "scale_channels" | "sam" => {
            let Some((refs, _)) = o.int_list("from")? else {
                return Err(CfgError::MissingOption {
                    line: section.line,
                    section: section.name.clone(),
                    key: "from".into(),
                });
            };
            // darknet reads the first entry (`int_list` never returns an empty list).
            let Some(&first) = refs.first() else {
                return Err(CfgError::MissingOption {
                    line: section.line,
                    section: section.name.clone(),
                    key: "from".into(),
                });
            };
            let (from, target) = resolve_ref(index, first, section, "from", layers)?;
            let per_position = o.int_in("scale_wh", 0, 0, 1)? == 1;
            let activation = o.activation(Activation::Linear)?;
            let fits = if section.name == "sam" {
                input == target
            } else if per_position {
                input.c == 1 && input.h == target.h && input.w == target.w
            } else {
                input.h == 1 && input.w == 1 && input.c == target.c
            };
            if !fits {
                return Err(layer_error(
                    index,
                    section,
                    format!("the previous output ({input}) cannot scale layer {from} ({target})"),
                ));
            }
            (
                LayerKind::ScaleChannels(ScaleChannelsSpec { from, activation }),
                input,
                target,
            )
        }
        "activation" => {
            let activation = o.activation(Activation::Linear)?;
            (LayerKind::Activation(activation), input, input)
        }
        "empty" | "silence" => (LayerKind::Dropout, input, input),
        "dropout" => {
            o.ignore(&[
                "probability",
                "dropblock",
                "dropblock_size_rel",
                "dropblock_size_abs",
            ]);
            (LayerKind::Dropout, input, input)
        }
        "yolo" => {
            let classes = o.usize_in("classes", 20, 1, max_ch)?;
            let num = o.usize_in("num", 1, 1, 1 << 12)?;
            let anchors_all = match o.float_list("anchors")? {
                Some((a, opt)) => {
                    if a.len() != 2 * num {
                        return Err(o.bad(
                            opt,
                            format!("needs 2 x num = {} values, found {}", 2 * num, a.len()),
                        ));
                    }
                    a
                }
                None => vec![0.5; 2 * num],
            };
            let mask: Vec<usize> = match o.int_list("mask")? {
                Some((m, opt)) => {
                    let mut out = Vec::with_capacity(m.len());
                    for v in m {
                        if v < 0 || v as usize >= num {
                            return Err(o.bad(opt, format!("mask index {v} is outside 0..{num}")));
                        }
                        out.push(v as usize);
                    }
                    out
                }
                None => (0..num).collect(),
            };
            let scale_x_y = o.float("scale_x_y", 1.0)?;
            let new_coords = o.int_in("new_coords", 0, 0, 1)? == 1;
            let nms_kind = match o.string("nms_kind") {
                None => DarknetNmsKind::Default,
                Some(opt) => match opt.value.as_str() {
                    "greedynms" => DarknetNmsKind::Greedy,
                    "diounms" => DarknetNmsKind::Diou,
                    "cornersnms" => DarknetNmsKind::Corners,
                    "default" => DarknetNmsKind::Default,
                    // darknet's parser treats any other value as DEFAULT_NMS.
                    _ => DarknetNmsKind::Default,
                },
            };
            let beta_nms = o.float("beta_nms", 0.6)?;
            o.ignore(&[
                "jitter",
                "ignore_thresh",
                "truth_thresh",
                "random",
                "iou_normalizer",
                "obj_normalizer",
                "cls_normalizer",
                "delta_normalizer",
                "iou_loss",
                "iou_thresh_kind",
                "max_delta",
                "label_smooth_eps",
                "focal_loss",
                "counters_per_class",
                "iou_thresh",
                "resize",
                "objectness_smooth",
                "map",
                "embedding_layer",
                "track_history_size",
                "sim_thresh",
                "dets_for_track",
                "dets_for_show",
                "track_ciou_norm",
                "show_details",
                "rescore",
                "max",
            ]);
            let expected = mask.len() * (classes + 5);
            if input.c != expected {
                return Err(layer_error(
                    index,
                    section,
                    format!(
                        "the previous layer has {} channels, a yolo layer with {} anchors and {classes} classes needs {} x ({classes} + 5) = {expected}",
                        input.c,
                        mask.len(),
                        mask.len()
                    ),
                ));
            }
            // `mask` entries are below `num` and there are 2 x num anchor values.
            let anchors = mask
                .iter()
                .filter_map(|&m| match anchors_all.get(2 * m..2 * m + 2) {
                    Some(&[w, h]) => Some((w, h)),
                    _ => None,
                })
                .collect();
            (
                LayerKind::Yolo(YoloSpec {
                    classes,
                    anchors,
                    mask,
                    scale_x_y,
                    new_coords,
                    nms_kind,
                    beta_nms,
                }),
                input,
                input,
            )
        }
        _ => {
            return Err(CfgError::UnknownSection {
                line: section.line,
                name: section.name.clone(),
            });
        }
    };
    if output.is_empty() {
        return Err(layer_error(
            index,
            section,
            format!("the output {output} is empty"),
        ));
    }
    Ok(Layer {
        index,
        line: section.line,
        kind,
        input: layer_input,
        output,
    })
}

/// `(in + 2 pad - span) / stride + 1`, or `None` if the kernel does not fit.
fn conv_out(input: usize, pad: usize, span: usize, stride: usize) -> Option<usize> {
    (input + 2 * pad).checked_sub(span).map(|v| v / stride + 1)
}

/// darknet maxpool: `(in + padding - size) / stride + 1`.
fn pool_out(input: usize, padding: usize, size: usize, stride: usize) -> Option<usize> {
    (input + padding).checked_sub(size).map(|v| v / stride + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    const NET: &str = "[net]\nwidth=32\nheight=16\nchannels=3\n";

    fn parse(body: &str) -> Result<NetworkSpec, CfgError> {
        NetworkSpec::from_cfg(&format!("{NET}{body}"))
    }

    fn conv(filters: usize, size: usize, stride: usize) -> String {
        format!(
            "[convolutional]\nbatch_normalize=1\nfilters={filters}\nsize={size}\nstride={stride}\npad=1\nactivation=leaky\n"
        )
    }

    #[test]
    fn shapes_of_every_layer_kind() {
        let body = [
            conv(8, 3, 2),                                                     // 0: 16x8x8
            "[maxpool]\nsize=2\nstride=2\n".into(),                            // 1: 8x4x8
            "[upsample]\nstride=2\n".into(),                                   // 2: 16x8x8
            "[route]\nlayers=-1,0\n".into(),                                   // 3: 16x8x16
            "[route]\nlayers=3\ngroups=2\ngroup_id=1\n".into(),                // 4: 16x8x8
            "[shortcut]\nfrom=-4\nactivation=linear\n".into(), // 5: 16x8x8 (adds 2)? -> 1
            "[avgpool]\n".into(),                              // 6: 1x1x8
            "[scale_channels]\nfrom=-2\n".into(),              // 7: 16x8x8
            "[dropout]\nprobability=.1\n".into(),              // 8
            "[upsample]\nstride=-2\n".into(),                  // 9: 8x4x8
            "[convolutional]\nfilters=21\nsize=1\nactivation=linear\n".into(), // 10: 8x4x21
            "[yolo]\nmask=0,1,2\nanchors=1,2,3,4,5,6,7,8\nnum=4\nclasses=2\nnms_kind=greedynms\n"
                .into(),
        ]
        .concat();
        let spec = parse(&body.replace("from=-4", "from=-3")).unwrap();
        let shapes: Vec<(usize, usize, usize)> = spec
            .layers
            .iter()
            .map(|l| (l.output.w, l.output.h, l.output.c))
            .collect();
        assert_eq!(
            shapes,
            vec![
                (16, 8, 8),
                (8, 4, 8),
                (16, 8, 8),
                (16, 8, 16),
                (16, 8, 8),
                (16, 8, 8),
                (1, 1, 8),
                (16, 8, 8),
                (16, 8, 8),
                (8, 4, 8),
                (8, 4, 21),
                (8, 4, 21)
            ]
        );
        let LayerKind::Yolo(y) = &spec.layers[11].kind else {
            panic!()
        };
        assert_eq!(y.anchors, vec![(1.0, 2.0), (3.0, 4.0), (5.0, 6.0)]);
        assert_eq!(spec.darknet_nms().0, DarknetNmsKind::Greedy);
        // conv 0: 8 * (4 + 3*9) params; conv 10: 21 + 21*8.
        assert_eq!(
            spec.parameter_count(),
            (8 * 4 + 8 * 27 + 21 + 21 * 8) as u64
        );
        assert!(spec.summary().contains("Total BFLOPS"));
    }

    #[test]
    fn darknet_defaults() {
        let spec = parse("[convolutional]\nfilters=4\n").unwrap();
        let LayerKind::Conv(c) = &spec.layers[0].kind else {
            panic!()
        };
        assert_eq!(
            (c.size, c.stride_x, c.padding, c.groups, c.activation),
            (1, 1, 0, 1, Activation::Logistic)
        );
        let spec = parse("[maxpool]\nstride=2\n").unwrap();
        let LayerKind::MaxPool(m) = &spec.layers[0].kind else {
            panic!()
        };
        assert_eq!((m.size, m.padding), (2, 1));
    }

    #[test]
    fn bad_cfgs_give_typed_errors_naming_line_and_layer() {
        let err = parse(&format!("{}[route]\nlayers=-200\n", conv(4, 3, 1))).unwrap_err();
        assert!(
            matches!(
                err,
                CfgError::Layer {
                    index: 1,
                    line: 12,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("layer 1"), "{err}");
        let err = parse("[route]\nlayers=0\n").unwrap_err();
        assert!(
            matches!(err, CfgError::Layer { index: 0, .. }),
            "self reference: {err}"
        );
        let err = parse(&format!(
            "{}[convolutional]\nfilters=6\ngroups=4\nsize=1\n",
            conv(6, 3, 1)
        ))
        .unwrap_err();
        assert!(err.to_string().contains("does not divide"), "{err}");
        let err = parse(&format!(
            "{}{}[shortcut]\nfrom=-2\n",
            conv(4, 3, 1),
            conv(4, 3, 2)
        ))
        .unwrap_err();
        assert!(err.to_string().contains("shapes differ"), "{err}");
        let err = parse("[convolutional]\nfilters=0\n").unwrap_err();
        assert!(matches!(err, CfgError::BadValue { line: 6, .. }), "{err}");
        let err = parse("[convolutional]\nfilters=-3\n").unwrap_err();
        assert!(matches!(err, CfgError::BadValue { .. }), "{err}");
        let err = parse("[convolutional]\nsize=abc\n").unwrap_err();
        assert!(
            err.to_string().contains("line 6") && err.to_string().contains("size=abc"),
            "{err}"
        );
        let err = parse("[convolutional]\nfilters=4\nsize=65\n").unwrap_err();
        assert!(err.to_string().contains("does not fit"), "{err}");
        let err = parse("[convolutional]\nactivation=leakyy\n").unwrap_err();
        assert!(matches!(err, CfgError::Unsupported { .. }), "{err}");
        let err = parse("[convolutional]\nxnor=1\n").unwrap_err();
        assert!(
            matches!(err, CfgError::Unsupported { line: 6, .. }),
            "{err}"
        );
        let err = parse("[lstm]\n").unwrap_err();
        assert_eq!(
            err,
            CfgError::UnknownSection {
                line: 5,
                name: "lstm".into()
            }
        );
        let err = parse(
            "[convolutional]\nfilters=20\nsize=1\n[yolo]\nmask=0\nanchors=1,2\nnum=1\nclasses=80\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("needs 1 x (80 + 5) = 85"), "{err}");
        let err = NetworkSpec::from_cfg("[convolutional]\nfilters=2\n").unwrap_err();
        assert!(matches!(err, CfgError::MissingNet { .. }));
        let err =
            NetworkSpec::from_cfg("[net]\nwidth=0\nheight=4\nchannels=3\n[dropout]\n").unwrap_err();
        assert!(err.to_string().contains("positive width"), "{err}");
    }

    #[test]
    fn limits_reject_huge_networks_before_allocation() {
        let err =
            NetworkSpec::from_cfg("[net]\nwidth=1000000\nheight=1000000\nchannels=3\n[dropout]\n")
                .unwrap_err();
        assert!(matches!(err, CfgError::Limit { .. }), "{err}");
        let err = parse("[convolutional]\nfilters=1000000000\n").unwrap_err();
        assert!(matches!(err, CfgError::BadValue { .. }), "{err}");
        let options = ParseOptions {
            limits: Limits {
                max_parameters: 100,
                ..Limits::default()
            },
            ..Default::default()
        };
        let err =
            NetworkSpec::from_cfg_with(format!("{NET}{}", conv(64, 3, 1)).as_bytes(), &options)
                .unwrap_err();
        assert!(matches!(err, CfgError::Limit { .. }), "{err}");
    }

    #[test]
    fn input_size_override_and_unused_options() {
        let options = ParseOptions {
            input_size: Some((64, 48)),
            ..Default::default()
        };
        let spec = NetworkSpec::from_cfg_with(
            format!("{NET}typo_key=1\n{}", conv(4, 3, 2)).as_bytes(),
            &options,
        )
        .unwrap();
        assert_eq!((spec.net.width, spec.net.height), (64, 48));
        assert_eq!(spec.layers[0].output, Shape { c: 4, h: 24, w: 32 });
        assert_eq!(spec.unused_options.len(), 1);
        assert_eq!(spec.unused_options[0].option.key, "typo_key");
    }
}

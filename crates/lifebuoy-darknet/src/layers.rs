//! Typed Darknet layers: [`NetworkSpec`] with shapes, parameter counts, FLOPs and darknet's
//! layer table. The cfg sections are turned into layers by one parser per section kind (`src/parse.rs`).
// Works on input-derived data: no indexing that could panic (see HOSTILE_INPUTS.md).
#![cfg_attr(not(test), deny(clippy::indexing_slicing))]

use std::fmt;

use crate::cfg::{CfgOption, CfgSection, parse_cfg_bytes};
use crate::error::{CfgError, InputShapeError};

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
    pub fn check_input(&self, dims: [usize; 4]) -> Result<(), InputShapeError> {
        if dims[0] == 0
            || dims[1] != self.channels
            || dims[2] != self.height
            || dims[3] != self.width
        {
            return Err(InputShapeError {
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
pub struct ParseConfig {
    /// Replace `[net] width, height` (darknet's `-width/-height`, or `resize_network`).
    pub input_size: Option<(usize, usize)>,
    /// Resource limits.
    pub limits: Limits,
}

impl NetworkSpec {
    /// Parses cfg text with default options.
    pub fn from_cfg(text: &str) -> Result<Self, CfgError> {
        Self::from_cfg_with(text.as_bytes(), &ParseConfig::default())
    }

    /// Parses cfg bytes (rejecting binary garbage) with the given options.
    pub fn from_cfg_with(bytes: &[u8], options: &ParseConfig) -> Result<Self, CfgError> {
        let sections = parse_cfg_bytes(bytes)?;
        Self::from_sections(&sections, options)
    }

    /// Builds the spec from parsed sections.
    pub fn from_sections(sections: &[CfgSection], options: &ParseConfig) -> Result<Self, CfgError> {
        crate::parse::network(sections, options)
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
        let options = ParseConfig {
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
        let options = ParseConfig {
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

//! Cfg sections → typed layers: the `[net]` options and one parser per layer section kind.
//!
//! Option names, defaults and shape formulas follow AlexeyAB darknet's `src/parser.c`
//! (`parse_net_options`, `parse_convolutional`, `parse_route`, `parse_shortcut`, `parse_maxpool`,
//! `parse_upsample`, `parse_scale_channels`, `parse_yolo`) and the layers' `make_*_layer`
//! functions. Options that only matter for training are accepted and ignored; options darknet
//! does not know are reported in [`NetworkSpec::unused_options`] (darknet prints "Unused field");
//! options that would change inference in a way this library does not implement are errors.
// Parses input-derived data: no indexing that could panic (see HOSTILE_INPUTS.md).
#![cfg_attr(not(test), deny(clippy::indexing_slicing))]

use crate::cfg::{CfgOption, CfgSection};
use crate::error::CfgError;
use crate::layers::{
    Activation, ConvSpec, DarknetNmsKind, Layer, LayerKind, Limits, MaxPoolSpec, NetSpec,
    NetworkSpec, ParseConfig, RouteSpec, ScaleChannelsSpec, Shape, ShortcutSpec, UnusedOption,
    UpsampleSpec, YoloSpec,
};

/// [`NetworkSpec::from_sections`]: `[net]`, then each layer section in order, with the limits
/// checked as the layers accumulate (before anything large is allocated).
pub(crate) fn network(
    sections: &[CfgSection],
    options: &ParseConfig,
) -> Result<NetworkSpec, CfgError> {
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
        let cx = Context {
            index,
            section,
            input,
            layers: &layers,
            limits,
        };
        let layer = parse_layer(&cx, &mut opts)?;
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
    Ok(NetworkSpec {
        net,
        layers,
        unused_options: unused,
    })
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
    options: &ParseConfig,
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

/// What the parser of one layer section sees: its index, the section, the previous layer's
/// output, the layers before it and the limits.
#[derive(Clone, Copy)]
struct Context<'a> {
    index: usize,
    section: &'a CfgSection,
    input: Shape,
    layers: &'a [Layer],
    limits: &'a Limits,
}

/// A parsed layer section: its kind, the input it reads and its output shape.
type Parsed = (LayerKind, Shape, Shape);

/// One layer section → [`Layer`]: dispatches to the parser of its section kind, then checks
/// the output is not empty.
fn parse_layer(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Layer, CfgError> {
    let parse: fn(&Context<'_>, &mut Options<'_>) -> Result<Parsed, CfgError> =
        match cx.section.name.as_str() {
            "convolutional" | "conv" => parse_conv,
            "route" => parse_route,
            "shortcut" => parse_shortcut,
            "maxpool" | "max" => parse_maxpool,
            "avgpool" | "avg" => parse_avgpool,
            "upsample" => parse_upsample,
            "scale_channels" | "sam" => parse_scale_channels,
            "activation" => parse_activation,
            "empty" | "silence" => parse_empty,
            "dropout" => parse_dropout,
            "yolo" => parse_yolo,
            _ => {
                return Err(CfgError::UnknownSection {
                    line: cx.section.line,
                    name: cx.section.name.clone(),
                });
            }
        };
    let (kind, input, output) = parse(cx, o)?;
    if output.is_empty() {
        return Err(layer_error(
            cx.index,
            cx.section,
            format!("the output {output} is empty"),
        ));
    }
    Ok(Layer {
        index: cx.index,
        line: cx.section.line,
        kind,
        input,
        output,
    })
}

/// The error for a required option `key` that `section` lacks.
fn missing(section: &CfgSection, key: &str) -> CfgError {
    CfgError::MissingOption {
        line: section.line,
        section: section.name.clone(),
        key: key.into(),
    }
}

/// `[convolutional]` (also [conv]).
fn parse_conv(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context {
        index,
        section,
        input,
        limits,
        ..
    } = *cx;
    let max_ch = limits.max_channels;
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
    Ok((LayerKind::Conv(spec), input, Shape { c: filters, h, w }))
}

/// `[route]`.
fn parse_route(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context {
        index,
        section,
        layers,
        limits,
        ..
    } = *cx;
    let max_ch = limits.max_channels;
    let Some((refs, _)) = o.int_list("layers")? else {
        return Err(missing(section, "layers"));
    };
    let groups = o.usize_in("groups", 1, 1, max_ch)?;
    let group_id = o.usize_in("group_id", 0, 0, groups - 1)?;
    let mut resolved = Vec::with_capacity(refs.len());
    for r in refs {
        resolved.push(resolve_ref(index, r, section, "layers", layers)?);
    }
    // `int_list` never returns an empty list.
    let Some(&(first_index, first)) = resolved.first() else {
        return Err(missing(section, "layers"));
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
    Ok((
        LayerKind::Route(RouteSpec {
            layers: resolved.iter().map(|&(r, _)| r).collect(),
            groups,
            group_id,
        }),
        first,
        Shape { c, ..first },
    ))
}

/// `[shortcut]`.
fn parse_shortcut(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context {
        index,
        section,
        input,
        layers,
        ..
    } = *cx;
    let Some((refs, _)) = o.int_list("from")? else {
        return Err(missing(section, "from"));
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
    Ok((
        LayerKind::Shortcut(ShortcutSpec { from, activation }),
        input,
        input,
    ))
}

/// `[maxpool]` (also [max]).
fn parse_maxpool(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context {
        index,
        section,
        input,
        ..
    } = *cx;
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
    Ok((
        LayerKind::MaxPool(MaxPoolSpec {
            size,
            stride_x,
            stride_y,
            padding,
        }),
        input,
        Shape { c: input.c, h, w },
    ))
}

/// `[avgpool]` (also [avg]).
fn parse_avgpool(cx: &Context<'_>, _o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context { input, .. } = *cx;
    Ok((
        LayerKind::AvgPool,
        input,
        Shape {
            c: input.c,
            h: 1,
            w: 1,
        },
    ))
}

/// `[upsample]`.
fn parse_upsample(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context { section, input, .. } = *cx;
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
    Ok((
        LayerKind::Upsample(UpsampleSpec {
            stride: s,
            scale,
            reverse,
        }),
        input,
        Shape { c: input.c, h, w },
    ))
}

/// `[scale_channels]` (also [sam]).
fn parse_scale_channels(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context {
        index,
        section,
        input,
        layers,
        ..
    } = *cx;
    let Some((refs, _)) = o.int_list("from")? else {
        return Err(missing(section, "from"));
    };
    // darknet reads the first entry (`int_list` never returns an empty list).
    let Some(&first) = refs.first() else {
        return Err(missing(section, "from"));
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
    Ok((
        LayerKind::ScaleChannels(ScaleChannelsSpec { from, activation }),
        input,
        target,
    ))
}

/// `[activation]`.
fn parse_activation(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context { input, .. } = *cx;
    let activation = o.activation(Activation::Linear)?;
    Ok((LayerKind::Activation(activation), input, input))
}

/// `[empty]` (also [silence]).
fn parse_empty(cx: &Context<'_>, _o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context { input, .. } = *cx;
    Ok((LayerKind::Dropout, input, input))
}

/// `[dropout]`.
fn parse_dropout(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context { input, .. } = *cx;
    o.ignore(&[
        "probability",
        "dropblock",
        "dropblock_size_rel",
        "dropblock_size_abs",
    ]);
    Ok((LayerKind::Dropout, input, input))
}

/// `[yolo]`.
fn parse_yolo(cx: &Context<'_>, o: &mut Options<'_>) -> Result<Parsed, CfgError> {
    let Context {
        index,
        section,
        input,
        limits,
        ..
    } = *cx;
    let max_ch = limits.max_channels;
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
    Ok((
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
    ))
}

/// `(in + 2 pad - span) / stride + 1`, or `None` if the kernel does not fit.
fn conv_out(input: usize, pad: usize, span: usize, stride: usize) -> Option<usize> {
    (input + 2 * pad).checked_sub(span).map(|v| v / stride + 1)
}

/// darknet maxpool: `(in + padding - size) / stride + 1`.
fn pool_out(input: usize, padding: usize, size: usize, stride: usize) -> Option<usize> {
    (input + padding).checked_sub(size).map(|v| v / stride + 1)
}

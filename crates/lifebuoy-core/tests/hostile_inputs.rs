//! Hostile inputs: the committed corpus of fuzzer findings and seeds (`tests/hostile/<target>/`,
//! replayed through the same harness the fuzz targets run) and hand-written cases, each with
//! the exact error it must give. `HOSTILE_INPUTS.md` at the repository root tabulates them.
//!
//! Run with `--nocapture` to print every case's error message.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

#[path = "hostile/harness.rs"]
mod harness;

use lifebuoy_test_support::replay;

#[path = "hostile/png.rs"]
mod png;

use std::path::Path;
use std::time::{Duration, Instant};

use lifebuoy_core::darknet::weights::expected_len;
use lifebuoy_core::darknet::{LayerKind, Limits, NetworkSpec, ParseConfig};
use lifebuoy_core::npy::{NpyError, read_npy, write_npy};
use lifebuoy_core::preprocess::{
    ImageLimits, PlanarImage, decode_image, decode_image_file, fit_to_network,
};
use lifebuoy_core::{CfgError, DarknetNetwork, Error, InputError, WeightsError, cpu_device};
use support::shared;

/// Prints a case and its error (harvested into HOSTILE_INPUTS.md).
fn show(case: &str, error: &dyn std::fmt::Display) {
    println!("CASE {case}: {error}");
}

// ---------------------------------------------------------------------------------------------
// Corpus replay
// ---------------------------------------------------------------------------------------------

#[test]
fn replay_cfg_forward_corpus() {
    replay!("cfg_forward", harness::cfg_forward);
}

#[test]
fn replay_cfg_weights_corpus() {
    replay!("cfg_weights", harness::cfg_weights);
}

#[test]
fn replay_image_corpus() {
    replay!("image", harness::image);
}

#[test]
fn replay_npy_corpus() {
    replay!("npy", harness::npy);
}

// ---------------------------------------------------------------------------------------------
// Cfg files
// ---------------------------------------------------------------------------------------------

/// A 4-line `[net]`: the first layer's header is line 5.
const NET: &str = "[net]\nwidth=8\nheight=8\nchannels=3\n";

fn cfg_err(case: &str, text: &str) -> CfgError {
    let err = NetworkSpec::from_cfg(text).unwrap_err();
    show(case, &err);
    err
}

fn bad_value(line: usize, section: &str, key: &str, value: &str, message: &str) -> CfgError {
    CfgError::BadValue {
        line,
        section: section.into(),
        key: key.into(),
        value: value.into(),
        message: message.into(),
    }
}

fn limit(what: &str, value: u64, limit: u64) -> CfgError {
    CfgError::Limit {
        what: what.into(),
        value,
        limit,
    }
}

fn layer_err(index: usize, section: &str, line: usize, message: &str) -> CfgError {
    CfgError::Layer {
        index,
        section: section.into(),
        line,
        message: message.into(),
    }
}

#[test]
fn cfg_with_a_billion_filters() {
    assert_eq!(
        cfg_err(
            "cfg filters=10^9",
            &format!("{NET}[convolutional]\nfilters=1000000000\n")
        ),
        bad_value(
            6,
            "convolutional",
            "filters",
            "1000000000",
            "must be between 1 and 65536"
        )
    );
}

#[test]
fn cfg_with_a_million_by_million_input() {
    assert_eq!(
        cfg_err(
            "cfg net 10^6 x 10^6",
            "[net]\nwidth=1000000\nheight=1000000\nchannels=3\n[dropout]\n"
        ),
        limit("network input side", 1_000_000, 4096)
    );
    assert_eq!(
        cfg_err(
            "cfg net width=2^63",
            "[net]\nwidth=9223372036854775807\nheight=8\nchannels=3\n[dropout]\n"
        ),
        limit("network input side", i64::MAX as u64, 4096)
    );
    assert_eq!(
        cfg_err(
            "cfg net channels=10^6",
            "[net]\nwidth=8\nheight=8\nchannels=1000000\n[dropout]\n"
        ),
        limit("input channels", 1_000_000, 64)
    );
    assert_eq!(
        cfg_err(
            "cfg net width=-8",
            "[net]\nwidth=-8\nheight=8\nchannels=3\n[dropout]\n"
        ),
        bad_value(
            2,
            "net",
            "width",
            "-8",
            "must be between 0 and 9223372036854775807"
        )
    );
    assert_eq!(
        cfg_err(
            "cfg net width=1e300",
            "[net]\nwidth=1e300\nheight=8\nchannels=3\n[dropout]\n"
        ),
        bad_value(2, "net", "width", "1e300", "expected an integer")
    );
}

#[test]
fn cfg_with_more_layers_than_the_limit() {
    let text = format!("{NET}{}", "[dropout]\n".repeat(4097));
    assert_eq!(
        cfg_err("cfg 4097 layers", &text),
        limit("layers", 4097, 4096)
    );
    // 4096 layers are accepted.
    let text = format!("{NET}{}", "[dropout]\n".repeat(4096));
    assert_eq!(NetworkSpec::from_cfg(&text).unwrap().layers.len(), 4096);
}

#[test]
fn cfg_whose_activations_exceed_memory_is_rejected_at_parse_time() {
    // 4096 x 4096 x 256 floats = 16 GiB for one layer's output.
    let text = "[net]\nwidth=4096\nheight=4096\nchannels=3\n[convolutional]\nfilters=256\n";
    assert_eq!(
        cfg_err("cfg activations 2^32 floats", text),
        limit("activation floats", 1 << 32, 1 << 31)
    );
    // Repeated 1024x upsampling of a 1x1 input: rejected at the first layer beyond the limit.
    let text = format!(
        "[net]\nwidth=1\nheight=1\nchannels=3\n{}",
        "[upsample]\nstride=1024\n".repeat(3)
    );
    assert_eq!(
        cfg_err("cfg upsample x1024 three times", &text),
        limit("activation floats", 3 * (1 << 20) + 3 * (1 << 40), 1 << 31)
    );
}

#[test]
fn cfg_whose_parameters_exceed_the_limit() {
    // 4096 -> 65536 channels with a 3x3 kernel: 2.4e9 floats (9.7 GB of weights).
    let text = "[net]\nwidth=1\nheight=1\nchannels=3\n\
        [convolutional]\nfilters=4096\nsize=1\n\
        [convolutional]\nfilters=65536\nsize=3\npad=1\n";
    let first = 4096 + 4096 * 3;
    let second = 65536 + 65536 * 4096 * 9;
    assert_eq!(
        cfg_err("cfg parameters 2.4e9", text),
        limit("parameters", first + second, 1 << 31)
    );
}

#[test]
fn cfg_route_with_a_hundred_thousand_inputs() {
    let refs = vec!["-1"; 100_000].join(",");
    let text = format!(
        "[net]\nwidth=8\nheight=8\nchannels=1\n[route]\nlayers=-1\n[route]\nlayers={refs}\n"
    );
    // Layer 0 cannot route to "layer -1" (the input): darknet indexes layers only.
    assert_eq!(
        cfg_err("cfg route to the input", &text),
        layer_err(
            0,
            "route",
            5,
            "layers=-1 refers to layer -1, but only layers 0..0 precede it"
        )
    );
    let text = format!("[net]\nwidth=8\nheight=8\nchannels=1\n[dropout]\n[route]\nlayers={refs}\n");
    assert_eq!(
        cfg_err("cfg route with 10^5 inputs", &text),
        limit("layer channels", 100_000, 65536)
    );
}

#[test]
fn cfg_self_and_forward_references() {
    let conv = "[convolutional]\nfilters=4\nsize=1\n";
    assert_eq!(
        cfg_err(
            "cfg route layers=0 at layer 0",
            &format!("{NET}[route]\nlayers=0\n")
        ),
        layer_err(
            0,
            "route",
            5,
            "layers=0 refers to layer 0, but only layers 0..0 precede it"
        )
    );
    assert_eq!(
        cfg_err(
            "cfg route to itself",
            &format!("{NET}{conv}{conv}[route]\nlayers=2\n")
        ),
        layer_err(
            2,
            "route",
            11,
            "layers=2 refers to layer 2, but only layers 0..2 precede it"
        )
    );
    assert_eq!(
        cfg_err(
            "cfg route forward",
            &format!("{NET}{conv}[route]\nlayers=-1,5\n{conv}{conv}{conv}{conv}")
        ),
        layer_err(
            1,
            "route",
            8,
            "layers=5 refers to layer 5, but only layers 0..1 precede it"
        )
    );
    assert_eq!(
        cfg_err(
            "cfg shortcut from itself",
            &format!("{NET}{conv}[shortcut]\nfrom=1\n")
        ),
        layer_err(
            1,
            "shortcut",
            8,
            "from=1 refers to layer 1, but only layers 0..1 precede it"
        )
    );
    assert_eq!(
        cfg_err(
            "cfg scale_channels from i64::MIN",
            &format!("{NET}{conv}[scale_channels]\nfrom=-9223372036854775808\n")
        ),
        layer_err(
            1,
            "scale_channels",
            8,
            "from=-9223372036854775808 refers to layer -9223372036854775807, but only layers 0..1 precede it"
        )
    );
}

#[test]
fn cfg_deep_route_chain_parses_and_runs_without_recursion() {
    // 4095 routes, each to the previous layer: resolved iteratively, never recursively, at
    // parse time and in the forward pass.
    let text = format!(
        "[net]\nwidth=4\nheight=4\nchannels=3\n[convolutional]\nfilters=18\nsize=1\n{}\
         [yolo]\nmask=0,1,2\nanchors=1,1,2,2,3,3\nnum=3\nclasses=1\n",
        "[route]\nlayers=-1\n".repeat(4094)
    );
    let spec = NetworkSpec::from_cfg(&text).unwrap();
    assert_eq!(spec.layers.len(), 4096);
    let net = DarknetNetwork::init_random(spec, &cpu_device());
    let input = lifebuoy_core::Tensor::<4>::zeros([1, 3, 4, 4], &cpu_device());
    let heads = net.forward(input).unwrap();
    assert_eq!(heads[0].dims(), [1, 18, 4, 4]);
    // A route listing every earlier layer.
    let all: Vec<String> = (0..4094).map(|i| i.to_string()).collect();
    let text = format!(
        "[net]\nwidth=4\nheight=4\nchannels=1\n{}[route]\nlayers={}\n",
        "[dropout]\n".repeat(4094),
        all.join(",")
    );
    let spec = NetworkSpec::from_cfg(&text).unwrap();
    assert_eq!(spec.layers[4094].output.c, 4094);
}

#[test]
fn cfg_binary_and_empty() {
    assert_eq!(
        cfg_err_bytes("cfg NUL byte", b"[net]\nwidth=8\n\0\n"),
        CfgError::Binary { line: 3 }
    );
    assert_eq!(
        cfg_err_bytes("cfg invalid UTF-8", b"[net]\nwidth=8\n\xc3\x28\n"),
        CfgError::Binary { line: 3 }
    );
    assert_eq!(cfg_err_bytes("cfg empty", b""), CfgError::Empty);
    assert_eq!(
        cfg_err_bytes("cfg net only", b"[net]\nwidth=8\nheight=8\nchannels=3\n"),
        CfgError::Syntax {
            line: 1,
            message: "the cfg has no layers after [net]".into()
        }
    );
}

fn cfg_err_bytes(case: &str, bytes: &[u8]) -> CfgError {
    let err = NetworkSpec::from_cfg_with(bytes, &ParseConfig::default()).unwrap_err();
    show(case, &err);
    err
}

#[test]
fn cfg_yolo_with_absurd_anchor_counts() {
    let head = "[convolutional]\nfilters=18\nsize=1\n";
    assert_eq!(
        cfg_err(
            "cfg yolo num=10^9",
            &format!("{NET}{head}[yolo]\nnum=1000000000\n")
        ),
        bad_value(9, "yolo", "num", "1000000000", "must be between 1 and 4096")
    );
    assert_eq!(
        cfg_err(
            "cfg yolo mask beyond num",
            &format!("{NET}{head}[yolo]\nnum=3\nmask=0,1,3\nclasses=1\n")
        ),
        bad_value(10, "yolo", "mask", "0,1,3", "mask index 3 is outside 0..3")
    );
    assert_eq!(
        cfg_err(
            "cfg yolo anchors short",
            &format!("{NET}{head}[yolo]\nnum=3\nanchors=1,2,3\nclasses=1\n")
        ),
        bad_value(
            10,
            "yolo",
            "anchors",
            "1,2,3",
            "needs 2 x num = 6 values, found 3"
        )
    );
    assert_eq!(
        cfg_err(
            "cfg yolo anchors NaN",
            &format!("{NET}{head}[yolo]\nnum=1\nanchors=nan,2\nclasses=1\n")
        ),
        bad_value(
            10,
            "yolo",
            "anchors",
            "nan,2",
            "`nan` is not a finite number"
        )
    );
}

/// Parsing is linear in the cfg size: every step is one pass over the text, the lines, or a
/// section's options (option lookups go through a per-section index, not a scan per key).
/// The bound is generous (the quadratic algorithms this guards against would take hours on
/// these inputs), so this is not a timing test.
#[test]
fn long_cfgs_parse_in_linear_time() {
    let started = Instant::now();
    // 200k distinct unknown options in one section: all reported as unused.
    let options: String = (0..200_000).map(|i| format!("key{i}={i}\n")).collect();
    let text = format!("{NET}[convolutional]\nfilters=4\n{options}");
    let spec = NetworkSpec::from_cfg(&text).unwrap();
    assert_eq!(spec.unused_options.len(), 200_000);
    println!(
        "CASE cfg 200k unknown options in one section: parsed in {:?}",
        started.elapsed()
    );
    // 200k repeats of one key: the first wins.
    let text = format!("{NET}[convolutional]\n{}", "filters=4\n".repeat(200_000));
    let spec = NetworkSpec::from_cfg(&text).unwrap();
    let LayerKind::Conv(c) = &spec.layers[0].kind else {
        panic!()
    };
    assert_eq!(c.filters, 4);
    let sections = lifebuoy_core::darknet::parse_cfg(&text).unwrap();
    assert_eq!(sections[1].duplicate_keys().len(), 199_999);
    // One 16 MB line.
    let text = format!("{NET}[dropout]\nprobability={}\n", "9".repeat(16 << 20));
    NetworkSpec::from_cfg(&text).unwrap();
    // 4096 layers with 50 options each.
    let layer = format!("[dropout]\n{}", "probability=0.5\n".repeat(50));
    let text = format!("{NET}{}", layer.repeat(4096));
    NetworkSpec::from_cfg(&text).unwrap();
    let took = started.elapsed();
    assert!(took < Duration::from_secs(60), "took {took:?}");
}

// ---------------------------------------------------------------------------------------------
// Weights files (yolo-fastest-1.1 from ../shared, read at test time)
// ---------------------------------------------------------------------------------------------

struct Model {
    spec: NetworkSpec,
    bytes: Vec<u8>,
}

fn yolo_fastest() -> Model {
    let cfg = std::fs::read(shared("models/yolo-fastest-1.1/yolo-fastest-1.1.cfg")).unwrap();
    let spec = NetworkSpec::from_cfg_with(&cfg, &ParseConfig::default()).unwrap();
    let bytes = std::fs::read(shared("models/yolo-fastest-1.1/yolo-fastest-1.1.weights")).unwrap();
    assert_eq!(bytes.len() as u64, expected_len(&spec, 20));
    Model { spec, bytes }
}

fn load(spec: &NetworkSpec, bytes: &[u8]) -> Result<(), WeightsError> {
    DarknetNetwork::load(spec.clone(), bytes, bytes.len() as u64, &cpu_device()).map(|_| ())
}

/// (layer index, cfg line, byte offset, bytes) of every conv layer's data.
fn conv_blocks(spec: &NetworkSpec) -> Vec<(usize, usize, u64, u64)> {
    let mut offset = 20u64;
    let mut out = Vec::new();
    for l in &spec.layers {
        let n = 4 * l.parameter_count() as u64;
        if n > 0 {
            out.push((l.index, l.line, offset, n));
            offset += n;
        }
    }
    out
}

#[test]
fn weights_truncated_at_every_layer_boundary() {
    let m = yolo_fastest();
    let expected = m.bytes.len() as u64;
    let blocks = conv_blocks(&m.spec);
    assert!(blocks.len() > 50);
    for &(layer, line, offset, needed) in &blocks {
        // Cut exactly where the layer starts, and 4 bytes into it.
        for into in [0u64, 4] {
            let cut = offset + into;
            let err = load(&m.spec, &m.bytes[..cut as usize]).unwrap_err();
            assert_eq!(
                err,
                WeightsError::Truncated {
                    layer,
                    kind: "conv".into(),
                    line,
                    offset,
                    needed,
                    available: into,
                    file_len: cut,
                    expected_len: expected,
                },
                "cut at {cut}"
            );
        }
    }
    let (layer, line, offset, needed) = blocks[0];
    show(
        "weights cut at the start of layer 0",
        &load(&m.spec, &m.bytes[..offset as usize]).unwrap_err(),
    );
    assert_eq!((layer, line, offset, needed), (0, 22, 20, 992));
}

#[test]
fn weights_one_byte_short_or_long() {
    let m = yolo_fastest();
    let len = m.bytes.len() as u64;
    let &(layer, line, offset, needed) = conv_blocks(&m.spec).last().unwrap();
    let err = load(&m.spec, &m.bytes[..m.bytes.len() - 1]).unwrap_err();
    show("weights one byte short", &err);
    assert_eq!(
        err,
        WeightsError::Truncated {
            layer,
            kind: "conv".into(),
            line,
            offset,
            needed,
            available: needed - 1,
            file_len: len - 1,
            expected_len: len,
        }
    );
    let mut long = m.bytes.clone();
    long.push(0);
    let err = load(&m.spec, &long).unwrap_err();
    show("weights one byte long", &err);
    assert_eq!(
        err,
        WeightsError::TrailingBytes {
            excess: 1,
            excess_floats: 0,
            file_len: len + 1,
            expected_len: len,
        }
    );
    // The empty file and a bare header.
    let err = load(&m.spec, &[]).unwrap_err();
    show("weights empty file", &err);
    assert_eq!(err, WeightsError::ShortHeader { len: 0, needed: 16 });
    let err = load(&m.spec, &m.bytes[..18]).unwrap_err();
    show("weights 18 bytes", &err);
    assert_eq!(
        err,
        WeightsError::ShortHeader {
            len: 18,
            needed: 20
        }
    );
}

fn patch_f32(bytes: &mut [u8], at: u64, value: f32) {
    bytes[at as usize..at as usize + 4].copy_from_slice(&value.to_le_bytes());
}

#[test]
fn weights_with_nan_inf_or_negative_variance_are_rejected() {
    let m = yolo_fastest();
    let blocks = conv_blocks(&m.spec);
    // A NaN in the kernel of the 10th conv layer (its 6th weight).
    let (layer, line, offset, _) = blocks[10];
    let LayerKind::Conv(conv) = &m.spec.layers[layer].kind else {
        panic!()
    };
    assert!(conv.batch_normalize);
    let kernel_start = offset + 4 * 4 * conv.filters as u64;
    let mut bytes = m.bytes.clone();
    patch_f32(&mut bytes, kernel_start + 4 * 5, f32::NAN);
    let err = load(&m.spec, &bytes).unwrap_err();
    show("weights NaN in a kernel", &err);
    match err {
        WeightsError::NonFinite {
            layer: l,
            line: n,
            what: "weights",
            position: 5,
            value,
        } if l == layer && n == line && value.is_nan() => {}
        other => panic!("{other:?}"),
    }
    // +inf as the first bias of layer 0, -inf as a batch-norm scale of the 10th.
    let mut bytes = m.bytes.clone();
    patch_f32(&mut bytes, 20, f32::INFINITY);
    let err = load(&m.spec, &bytes).unwrap_err();
    show("weights +inf bias", &err);
    assert_eq!(
        err,
        WeightsError::NonFinite {
            layer: 0,
            line: 22,
            what: "biases",
            position: 0,
            value: f32::INFINITY
        }
    );
    let mut bytes = m.bytes.clone();
    patch_f32(
        &mut bytes,
        offset + 4 * conv.filters as u64 + 4,
        f32::NEG_INFINITY,
    );
    assert_eq!(
        load(&m.spec, &bytes).unwrap_err(),
        WeightsError::NonFinite {
            layer,
            line,
            what: "scales",
            position: 1,
            value: f32::NEG_INFINITY
        }
    );
    // A negative rolling variance (darknet would take its square root).
    let mut bytes = m.bytes.clone();
    patch_f32(&mut bytes, offset + 3 * 4 * conv.filters as u64, -1.0);
    let err = load(&m.spec, &bytes).unwrap_err();
    show("weights negative variance", &err);
    assert_eq!(
        err,
        WeightsError::NegativeVariance {
            layer,
            line,
            position: 0,
            value: -1.0
        }
    );
}

#[test]
fn weights_headers_with_absurd_fields() {
    let m = yolo_fastest();
    let with_header = |i: usize, v: i32| {
        let mut b = m.bytes.clone();
        b[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
        b
    };
    for (case, field, v) in [
        ("weights major = 2^31 - 1", 0, i32::MAX),
        ("weights major = 1000", 0, 1000),
        ("weights minor = -1", 1, -1),
        ("weights revision = -5", 2, -5),
    ] {
        let err = load(&m.spec, &with_header(field, v)).unwrap_err();
        show(case, &err);
        assert!(matches!(err, WeightsError::BadHeader { .. }), "{err:?}");
    }
    assert_eq!(
        load(&m.spec, &with_header(0, 1000)).unwrap_err(),
        WeightsError::BadHeader {
            major: 1000,
            minor: 2,
            revision: 5
        }
    );
    // Version 0.1 stores `seen` in 4 bytes: the same file is then 4 bytes too long.
    let err = load(&m.spec, &with_header(1, 1)).unwrap_err();
    show("weights version 0.1 header on a 0.2 file", &err);
    assert!(matches!(err, WeightsError::TrailingBytes { excess: 4, .. }));
    // A huge `seen` is only a training statistic: the file loads.
    let mut b = m.bytes.clone();
    b[12..20].copy_from_slice(&u64::MAX.to_le_bytes());
    let (_, header) =
        DarknetNetwork::load(m.spec.clone(), &b[..], b.len() as u64, &cpu_device()).unwrap();
    assert_eq!(header.seen, u64::MAX);
}

#[test]
fn weights_stream_shorter_than_its_claimed_length() {
    // The caller claims the full length; the stream ends after 1000 bytes. The error says
    // where the stream really ended (not the claimed length).
    let m = yolo_fastest();
    let len = m.bytes.len() as u64;
    let err =
        DarknetNetwork::load(m.spec.clone(), &m.bytes[..1000], len, &cpu_device()).unwrap_err();
    show("weights stream ends before its claimed length", &err);
    assert_eq!(
        err,
        WeightsError::Truncated {
            layer: 0,
            kind: "conv".into(),
            line: 22,
            offset: 20,
            needed: 992,
            available: 980,
            file_len: 1000,
            expected_len: len,
        }
    );
    // Ending inside a later layer: the offset and bytes of that layer.
    let blocks = conv_blocks(&m.spec);
    let (layer, line, offset, needed) = blocks[5];
    let cut = (offset + 8) as usize;
    let err =
        DarknetNetwork::load(m.spec.clone(), &m.bytes[..cut], len, &cpu_device()).unwrap_err();
    assert_eq!(
        err,
        WeightsError::Truncated {
            layer,
            kind: "conv".into(),
            line,
            offset,
            needed,
            available: 8,
            file_len: cut as u64,
            expected_len: len,
        }
    );
}

#[test]
fn weights_of_the_wrong_model() {
    let m = yolo_fastest();
    let other = std::fs::read(shared(
        "models/yolo-fastest-1.1-body/yolo-fastest-1.1_body.weights",
    ))
    .unwrap();
    let err = load(&m.spec, &other).unwrap_err();
    show("weights of another model", &err);
    assert!(matches!(
        err,
        WeightsError::Truncated { .. } | WeightsError::TrailingBytes { .. }
    ));
}

// ---------------------------------------------------------------------------------------------
// Images
// ---------------------------------------------------------------------------------------------

fn decode(case: &str, bytes: &[u8]) -> Result<image::DynamicImage, InputError> {
    let result = decode_image(bytes, &ImageLimits::default());
    if let Err(e) = &result {
        show(case, e);
    }
    result
}

/// Decodes, converts and fits to 416 x 416 (stretch and letterbox); returns the planes.
fn through_preprocessing(image: &image::DynamicImage) -> PlanarImage {
    let planar = PlanarImage::from_image(image).unwrap();
    harness::check_planes(&planar);
    for letterbox in [false, true] {
        let (fitted, _) = fit_to_network(&planar, 416, 416, letterbox);
        harness::check_planes(&fitted);
    }
    planar
}

#[test]
fn zero_sized_images() {
    // PNG forbids a zero dimension; the decoder refuses the header.
    let zero = png::png(&png::ihdr(0, 4, 8, 2), &[], &[]);
    let err = decode("image PNG 0x4", &zero).unwrap_err();
    assert!(matches!(err, InputError::Decode(_)), "{err:?}");
    // An in-memory 0x0 image.
    let err = PlanarImage::from_image(&image::DynamicImage::new_rgb8(0, 0)).unwrap_err();
    show("image 0x0 DynamicImage", &err);
    assert_eq!(
        err,
        InputError::EmptyImage {
            width: 0,
            height: 0
        }
    );
    // A JPEG whose frame header says 0 x 0: built by patching a real encoding's SOF0.
    let jpeg = png::jpeg_claiming(0, 0);
    let err = decode("image JPEG 0x0", &jpeg).unwrap_err();
    assert!(
        matches!(err, InputError::EmptyImage { .. } | InputError::Decode(_)),
        "{err:?}"
    );
}

#[test]
fn grey_rgba_16_bit_and_palette_images_become_rgb() {
    let (w, h) = (5usize, 3usize);
    let plte = png::chunk(b"PLTE", &[255, 0, 0, 0, 255, 0, 0, 0, 255]);
    struct Case {
        name: &'static str,
        header: Vec<u8>,
        extra: Vec<Vec<u8>>,
        row_bytes: usize,
        byte: fn(usize, usize) -> u8,
        first_rgb: [f32; 3],
    }
    #[rustfmt::skip]
    let cases = [
        Case { name: "grey 8", header: png::ihdr(5, 3, 8, 0), extra: vec![], row_bytes: w, byte: |_, _| 51, first_rgb: [0.2; 3] },
        Case { name: "grey 1-bit", header: png::ihdr(5, 3, 1, 0), extra: vec![], row_bytes: 1, byte: |_, _| 0xff, first_rgb: [1.0; 3] },
        Case { name: "grey 16", header: png::ihdr(5, 3, 16, 0), extra: vec![], row_bytes: 2 * w, byte: |_, _| 0x33, first_rgb: [0.2; 3] },
        Case { name: "grey+alpha 8", header: png::ihdr(5, 3, 8, 4), extra: vec![], row_bytes: 2 * w, byte: |_, b| if b % 2 == 0 { 51 } else { 0 }, first_rgb: [0.2; 3] },
        Case { name: "RGB 16", header: png::ihdr(5, 3, 16, 2), extra: vec![], row_bytes: 6 * w, byte: |_, b| if b < 2 { 0xff } else { 0 }, first_rgb: [1.0, 0.0, 0.0] },
        Case { name: "RGBA 8", header: png::ihdr(5, 3, 8, 6), extra: vec![], row_bytes: 4 * w, byte: |_, b| [255, 0, 51, 7][b % 4], first_rgb: [1.0, 0.0, 0.2] },
        Case { name: "RGBA 16", header: png::ihdr(5, 3, 16, 6), extra: vec![], row_bytes: 8 * w, byte: |_, b| if b < 2 { 0xff } else { 0 }, first_rgb: [1.0, 0.0, 0.0] },
        Case { name: "palette 8", header: png::ihdr(5, 3, 8, 3), extra: vec![plte.clone()], row_bytes: w, byte: |_, _| 2, first_rgb: [0.0, 0.0, 1.0] },
        Case { name: "palette 2-bit", header: png::ihdr(5, 3, 2, 3), extra: vec![plte.clone()], row_bytes: 2, byte: |_, _| 0b0101_0101, first_rgb: [0.0, 1.0, 0.0] },
    ];
    for case in cases {
        let bytes = png::png(
            &case.header,
            &case.extra,
            &png::rows(h, case.row_bytes, case.byte),
        );
        let name = case.name;
        let image = decode(name, &bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((image.width(), image.height()), (5, 3), "{name}");
        let planar = through_preprocessing(&image);
        let plane = w * h;
        let first = [planar.data[0], planar.data[plane], planar.data[2 * plane]];
        for (got, want) in first.iter().zip(case.first_rgb) {
            assert!(
                (got - want).abs() < 1e-6,
                "{name}: {first:?} != {:?}",
                case.first_rgb
            );
        }
    }
    // A palette PNG without its PLTE chunk.
    let bytes = png::png(&png::ihdr(5, 3, 8, 3), &[], &png::rows(h, w, |_, _| 0));
    let err = decode("image palette PNG without PLTE", &bytes).unwrap_err();
    assert!(matches!(err, InputError::Decode(_)), "{err:?}");
}

#[test]
fn images_beyond_the_limits_are_refused_from_the_header() {
    // 100000 x 100000 in the header, 3 bytes of data.
    let bytes = png::png(&png::ihdr(100_000, 100_000, 8, 2), &[], &[0, 0, 0]);
    let err = decode("image PNG 100000x100000", &bytes).unwrap_err();
    assert_eq!(
        err,
        InputError::ImageTooLarge {
            width: 100_000,
            height: 100_000,
            max_width: 16384,
            max_height: 16384
        }
    );
    // Within the side limit, beyond the memory limit: 16000 x 16000 RGBA 16-bit = 2 GB.
    let bytes = png::png(&png::ihdr(16_000, 16_000, 16, 6), &[], &[0, 0, 0]);
    let err = decode("image PNG 16000x16000 RGBA16", &bytes).unwrap_err();
    assert_eq!(
        err,
        InputError::DecodeLimit {
            max_alloc: 512 << 20,
            message: "the 16000x16000 pixels take 2048000000 bytes".into()
        }
    );
    // A JPEG frame header claiming 65535 x 65535.
    let jpeg = png::jpeg_claiming(65535, 65535);
    let err = decode("image JPEG 65535x65535", &jpeg).unwrap_err();
    assert_eq!(
        err,
        InputError::ImageTooLarge {
            width: 65535,
            height: 65535,
            max_width: 16384,
            max_height: 16384
        }
    );
    // Tighter limits.
    let small = png::png(&png::ihdr(64, 64, 8, 0), &[], &png::rows(64, 64, |_, _| 0));
    let tight = ImageLimits {
        max_width: 32,
        ..ImageLimits::default()
    };
    assert!(matches!(
        decode_image(&small, &tight),
        Err(InputError::ImageTooLarge { width: 64, .. })
    ));
    let tight = ImageLimits {
        max_alloc: 1000,
        ..ImageLimits::default()
    };
    assert!(matches!(
        decode_image(&small, &tight),
        Err(InputError::DecodeLimit {
            max_alloc: 1000,
            ..
        })
    ));
}

#[test]
fn corrupt_truncated_and_foreign_images() {
    let good = png::png(
        &png::ihdr(5, 3, 8, 2),
        &[],
        &png::rows(3, 15, |r, b| (r + b) as u8),
    );
    decode_image(&good, &ImageLimits::default()).unwrap();
    let idat = good.windows(4).position(|w| w == b"IDAT").unwrap();
    let err = decode("image PNG cut inside IDAT", &good[..idat + 10]).unwrap_err();
    assert!(matches!(err, InputError::Decode(_)), "{err:?}");
    let mut bad_crc = good.clone();
    bad_crc[idat + 6] ^= 0xff;
    let err = decode("image PNG with a corrupt IDAT", &bad_crc).unwrap_err();
    assert!(matches!(err, InputError::Decode(_)), "{err:?}");
    assert_eq!(
        decode("image not an image", b"GIF89a....").unwrap_err(),
        InputError::UnknownFormat
    );
    assert_eq!(
        decode("image empty file", b"").unwrap_err(),
        InputError::UnknownFormat
    );
    let jpeg = std::fs::read(shared("images/dog.jpg")).unwrap();
    // A JPEG cut in half may decode as far as it goes, or fail: an image or an error, never a
    // panic.
    if let Ok(image) = decode("image JPEG cut in half", &jpeg[..jpeg.len() / 2]) {
        through_preprocessing(&image);
    }
    // A missing file names the path.
    let missing = Path::new("/nonexistent/frame.png");
    let err = decode_image_file(missing, &ImageLimits::default()).unwrap_err();
    show("image missing file", &err);
    assert!(matches!(&err, Error::Io { path, .. } if path == missing));
    assert!(err.to_string().starts_with("/nonexistent/frame.png: "));
}

#[test]
fn extreme_aspect_ratios_fit_without_nan() {
    // 1000 x 1 letterboxed into 416 x 416 resizes to 416 x 1: one output row, which darknet's
    // resize_image turns into NaN (0 * inf); here it is the source row.
    let wide = PlanarImage {
        width: 1000,
        height: 1,
        channels: 3,
        data: (0..3000).map(|i| (i % 255) as f32 / 255.0).collect(),
    };
    let (boxed, _) = fit_to_network(&wide, 416, 416, true);
    harness::check_planes(&boxed);
    let tall = PlanarImage {
        width: 1,
        height: 1000,
        channels: 3,
        data: (0..3000).map(|i| (i % 255) as f32 / 255.0).collect(),
    };
    for (w, h) in [(416, 416), (1, 1), (1, 7), (7, 1)] {
        for letterbox in [false, true] {
            harness::check_planes(&fit_to_network(&tall, w, h, letterbox).0);
            harness::check_planes(&fit_to_network(&wide, w, h, letterbox).0);
        }
    }
    // Resizing a 5 x 1 image to 3 x 1 (0 / 0 scale in darknet's formula).
    let row = PlanarImage {
        width: 5,
        height: 1,
        channels: 1,
        data: vec![0.0, 0.25, 0.5, 0.75, 1.0],
    };
    assert_eq!(row.resize(3, 1).data, vec![0.0, 0.5, 1.0]);
}

// ---------------------------------------------------------------------------------------------
// .npy files
// ---------------------------------------------------------------------------------------------

fn npy_err(case: &str, bytes: &[u8]) -> NpyError {
    let err = read_npy(bytes).unwrap_err();
    show(case, &err);
    err
}

fn npy_with_header(version: u8, header: &str, body: &[u8]) -> Vec<u8> {
    let mut out = b"\x93NUMPY".to_vec();
    out.push(version);
    out.push(0);
    if version == 1 {
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(body);
    out
}

#[test]
fn npy_hostile_headers() {
    let format = |m: &str| NpyError::Format(m.into());
    assert_eq!(
        npy_err(
            "npy shape claims 10^18 floats",
            &npy_with_header(
                1,
                "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 1000000000), }",
                &[0; 8]
            )
        ),
        format("shape [1000000000, 1000000000] needs 4000000000000000000 bytes of data, found 8")
    );
    assert_eq!(
        npy_err(
            "npy shape overflows usize",
            &npy_with_header(
                1,
                "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296), }",
                &[]
            )
        ),
        format("shape overflows")
    );
    let mut huge_header = npy_with_header(2, "{}", &[]);
    huge_header[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    assert_eq!(
        npy_err("npy header length 2^32 - 1", &huge_header),
        format("truncated header")
    );
    assert_eq!(
        npy_err(
            "npy big-endian",
            &npy_with_header(
                1,
                "{'descr': '>f4', 'fortran_order': False, 'shape': (1,), }",
                &[0; 4]
            )
        ),
        format("dtype '>f4' (only little-endian float32)")
    );
    assert_eq!(
        npy_err("npy version 7", &npy_with_header(7, "{}", &[])),
        format("version 7")
    );
    assert_eq!(
        npy_err("npy not npy", b"PK\x03\x04 zip file"),
        format("missing the \\x93NUMPY magic")
    );
    assert_eq!(
        npy_err("npy header not UTF-8", b"\x93NUMPY\x01\x00\x02\x00\xff\xfe"),
        format("header is not text")
    );
    // The writer's output reads back, also empty and 0-d arrays.
    for shape in [vec![], vec![0], vec![2, 0, 3], vec![3]] {
        let n: usize = shape.iter().product();
        let a = read_npy(&write_npy(&shape, &vec![1.5; n])).unwrap();
        assert_eq!((a.shape, a.data.len()), (shape, n));
    }
}

// ---------------------------------------------------------------------------------------------
// Configurable caps
// ---------------------------------------------------------------------------------------------

#[test]
fn caps_are_configurable() {
    let text =
        "[net]\nwidth=416\nheight=416\nchannels=3\n[convolutional]\nfilters=16\nsize=3\npad=1\n";
    let options = ParseConfig {
        limits: Limits {
            max_input_side: 320,
            ..Limits::default()
        },
        ..ParseConfig::default()
    };
    assert_eq!(
        NetworkSpec::from_cfg_with(text.as_bytes(), &options).unwrap_err(),
        limit("network input side", 416, 320)
    );
    // The input-size override is capped too.
    let options = ParseConfig {
        input_size: Some((8192, 8192)),
        ..ParseConfig::default()
    };
    assert_eq!(
        NetworkSpec::from_cfg_with(text.as_bytes(), &options).unwrap_err(),
        limit("network input side", 8192, 4096)
    );
    let options = ParseConfig {
        limits: Limits {
            max_activation_floats: 1000,
            ..Limits::default()
        },
        ..ParseConfig::default()
    };
    assert_eq!(
        NetworkSpec::from_cfg_with(text.as_bytes(), &options).unwrap_err(),
        limit("activation floats", 16 * 416 * 416, 1000)
    );
}

/// A reader that counts the bytes it hands out.
struct Counted<'a> {
    bytes: &'a [u8],
    read: usize,
}

impl std::io::Read for Counted<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = (&self.bytes[self.read..]).read(buf)?;
        self.read += n;
        Ok(n)
    }
}

#[test]
fn weights_are_never_read_beyond_their_length() {
    let m = yolo_fastest();
    let len = m.bytes.len();
    // The stream goes on past the file: the loader stops at the length it was given.
    let mut stream = m.bytes.clone();
    stream.extend_from_slice(&[0x7f; 4096]);
    let mut reader = Counted {
        bytes: &stream,
        read: 0,
    };
    DarknetNetwork::load(m.spec.clone(), &mut reader, len as u64, &cpu_device()).unwrap();
    assert_eq!(reader.read, len);
    // A length that disagrees with the cfg is rejected after the 20-byte header.
    for claimed in [len as u64 + 4096, len as u64 - 1, 10_000_000_000] {
        let mut reader = Counted {
            bytes: &stream,
            read: 0,
        };
        let err =
            DarknetNetwork::load(m.spec.clone(), &mut reader, claimed, &cpu_device()).unwrap_err();
        assert!(
            matches!(
                err,
                WeightsError::TrailingBytes { .. } | WeightsError::Truncated { .. }
            ),
            "{err:?}"
        );
        assert_eq!(reader.read, 20, "claimed {claimed}");
    }
}

//! What each fuzz target that needs Burn does with one input, shared by the fuzz targets
//! (`fuzz/fuzz_targets/`, which include this file) and the replay tests
//! (`tests/hostile_inputs.rs`), so a committed input is checked in CI exactly as the fuzzer
//! ran it. The Burn-free targets (`cfg`, `weights`) are lifebuoy-darknet's.
//!
//! Every function takes arbitrary bytes and either returns normally (the library answered with
//! a value or a typed error) or panics: a panic is a bug, in the library or in an invariant
//! asserted here (an output shape that disagrees with the spec, a NaN pixel, ...).

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

// The Burn-free targets (`cfg`, `weights`) and the checks they share live with the formats.
#[path = "../../../lifebuoy-darknet/tests/hostile/harness.rs"]
mod darknet;
#[allow(unused_imports)] // each including test uses some of them
pub use darknet::{WEIGHTS_CFG, WEIGHTS_LEN, check_spec, fuzz_parse_options};

use lifebuoy_core::darknet::{LayerKind, NetworkSpec, ParseConfig};
use lifebuoy_core::npy::read_npy;
use lifebuoy_core::preprocess::{ImageLimits, PlanarImage, decode_image, fit_to_network};
use lifebuoy_core::{DarknetNetwork, Tensor, TensorData};

/// Networks small enough to run a forward pass on in a fuzz iteration.
const FORWARD_MAX_PARAMETERS: u64 = 20_000;
const FORWARD_MAX_ACTIVATIONS: u64 = 100_000;
const FORWARD_MAX_BFLOPS: f64 = 0.002;

/// Runs `net` on a zero input when it is small, and checks the heads against the spec.
fn forward_if_small(net: &DarknetNetwork) {
    let spec = net.spec();
    let activations: u64 = spec.layers.iter().map(|l| l.output.len() as u64).sum();
    if spec.parameter_count() > FORWARD_MAX_PARAMETERS
        || activations > FORWARD_MAX_ACTIVATIONS
        || spec.bflops() > FORWARD_MAX_BFLOPS
    {
        return;
    }
    let n = &spec.net;
    let device = lifebuoy_core::cpu_device();
    let input = Tensor::<4>::from_data(
        TensorData::new(
            vec![0.25f32; n.channels * n.height * n.width],
            [1, n.channels, n.height, n.width],
        ),
        &device,
    );
    let heads = net.forward(input).expect("the input has the cfg's shape");
    let yolo: Vec<_> = spec
        .layers
        .iter()
        .filter(|l| matches!(l.kind, LayerKind::Yolo(_)))
        .collect();
    assert_eq!(heads.len(), yolo.len());
    for (head, layer) in heads.iter().zip(yolo) {
        let s = layer.input;
        assert_eq!(
            head.dims(),
            [1, s.c, s.h, s.w],
            "head of layer {}",
            layer.index
        );
    }
}

/// Target `cfg_forward`: a cfg that parses (under [`fuzz_parse_options`]) is built with random
/// weights and, when small, run: the forward pass must accept every network the parser
/// accepts and produce the heads' shapes the spec infers.
pub fn cfg_forward(data: &[u8]) {
    let options = fuzz_parse_options();
    let Ok(spec) = NetworkSpec::from_cfg_with(data, &options) else {
        return;
    };
    check_spec(&spec, &options.limits);
    let activations: u64 = spec.layers.iter().map(|l| l.output.len() as u64).sum();
    if spec.parameter_count() > FORWARD_MAX_PARAMETERS || activations > FORWARD_MAX_ACTIVATIONS {
        return;
    }
    let net = DarknetNetwork::init_random(spec, &lifebuoy_core::cpu_device());
    forward_if_small(&net);
}

/// Target `cfg_weights`: `[flags: u8][cfg length: u16 LE][cfg][weights]`, the cfg parsed
/// with the default limits. Flag bit 0 claims the length the cfg implies instead of the real
/// one (a stream that ends early: the loader must fail with a typed error, allocating no more
/// than the bytes it really receives, which the fuzzer's `-rss_limit_mb` checks). A network
/// that loads is run when small.
pub fn cfg_weights(data: &[u8]) {
    let Some((&flags, rest)) = data.split_first() else {
        return;
    };
    let Some((len, rest)) = rest.split_first_chunk::<2>() else {
        return;
    };
    let cfg_len = usize::from(u16::from_le_bytes(*len)).min(rest.len());
    let (cfg, weights) = rest.split_at(cfg_len);
    // Default limits: a cfg may imply gigabytes of weights; the loader must still allocate
    // no more than the bytes it is given.
    let Ok(spec) = NetworkSpec::from_cfg_with(cfg, &ParseConfig::default()) else {
        return;
    };
    let claimed = if flags & 1 == 1 {
        lifebuoy_core::darknet::weights::expected_len(&spec, 20)
    } else {
        weights.len() as u64
    };
    let device = lifebuoy_core::cpu_device();
    match DarknetNetwork::load(spec, weights, claimed, &device) {
        Ok((net, _)) => forward_if_small(&net),
        Err(e) => {
            let _ = e.to_string();
        }
    }
}

/// The image limits of the `image` target: small enough that a decoded image and its planes
/// stay far below the fuzzer's memory limit.
pub const FUZZ_IMAGE_LIMITS: ImageLimits = ImageLimits {
    max_width: 4096,
    max_height: 4096,
    max_alloc: 64 << 20,
};

/// Target `image`: `[net width byte][net height byte][flags][image bytes]`: decode under
/// [`FUZZ_IMAGE_LIMITS`], convert to planes and fit to a 1-64 x 1-64 network (letterbox if
/// flag bit 0): every value must be finite and in [0, 1].
pub fn image(data: &[u8]) {
    let Some((head, bytes)) = data.split_first_chunk::<3>() else {
        return;
    };
    let net_w = 1 + usize::from(head[0] & 63);
    let net_h = 1 + usize::from(head[1] & 63);
    let letterbox = head[2] & 1 == 1;
    let Ok(image) = decode_image(bytes, &FUZZ_IMAGE_LIMITS) else {
        return;
    };
    let planar = PlanarImage::from_image(&image).expect("decode_image returns non-empty images");
    assert_eq!(
        (planar.width, planar.height),
        (image.width() as usize, image.height() as usize)
    );
    check_planes(&planar);
    let (fitted, mapping) = fit_to_network(&planar, net_w, net_h, letterbox);
    assert_eq!(
        (fitted.width, fitted.height, fitted.channels),
        (net_w, net_h, 3)
    );
    check_planes(&fitted);
    assert_eq!(mapping.image_width, planar.width);
}

/// Every value of a planar image is in [0, 1] (so finite) and the buffer has its size.
pub fn check_planes(p: &PlanarImage) {
    assert_eq!(p.data.len(), p.channels * p.width * p.height);
    if let Some((i, v)) = p
        .data
        .iter()
        .enumerate()
        .find(|(_, v)| !(0.0..=1.0).contains(*v))
    {
        panic!(
            "value {v} at flat index {i} of a {}x{}x{} image",
            p.width, p.height, p.channels
        );
    }
}

/// Target `npy`: the `.npy` reader.
pub fn npy(data: &[u8]) {
    if let Ok(a) = read_npy(data) {
        let count = a
            .shape
            .iter()
            .try_fold(1usize, |acc, &d| acc.checked_mul(d));
        assert_eq!(count, Some(a.data.len()));
        assert!(a.data.len() * 4 <= data.len());
    }
}

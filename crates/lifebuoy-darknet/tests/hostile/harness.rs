//! What the Burn-free fuzz targets (`cfg`, `weights`) do with one input, shared by the fuzz
//! targets (`fuzz/fuzz_targets/`), the replay tests of this crate (`tests/hostile_inputs.rs`)
//! and lifebuoy-core's harness (which includes this file for its own targets), so a committed
//! input is checked in CI exactly as the fuzzer ran it.
//!
//! Every function takes arbitrary bytes and either returns normally (the library answered with
//! a value or a typed error) or panics: a panic is a bug, in the library or in an invariant
//! asserted here.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use lifebuoy_darknet::{Limits, NetworkSpec, ParseConfig, read_conv_weights};

/// The fixed cfg of the `weights` target: every weight-carrying variant (BN and plain conv, a
/// depthwise conv) in 266 floats, so that inputs of the exact length (1084 bytes) are common.
pub const WEIGHTS_CFG: &str = "\
[net]
width=16
height=16
channels=3

[convolutional]
batch_normalize=1
filters=4
size=3
stride=1
pad=1
activation=leaky

[convolutional]
batch_normalize=1
filters=4
size=3
groups=4
pad=1
activation=linear

[shortcut]
from=-2

[maxpool]
size=2
stride=2

[convolutional]
filters=18
size=1
activation=linear

[yolo]
mask=0,1,2
anchors=2,3, 4,5, 6,7
classes=1
num=3
";

/// Bytes of a weights file for [`WEIGHTS_CFG`]: a 20-byte header and 266 floats.
pub const WEIGHTS_LEN: usize = 20 + 4 * 266;

/// Limits for the fuzz targets that build networks: as the defaults, but at most 2^20
/// parameters and activation floats, so a valid cfg never needs more than a few MiB.
pub fn fuzz_parse_options() -> ParseConfig {
    ParseConfig {
        input_size: None,
        limits: Limits {
            max_parameters: 1 << 20,
            max_activation_floats: 1 << 22,
            ..Limits::default()
        },
    }
}

pub fn check_spec(spec: &NetworkSpec, limits: &Limits) {
    assert!(!spec.layers.is_empty());
    assert!(spec.layers.len() <= limits.max_layers);
    assert!(spec.parameter_count() <= limits.max_parameters);
    let activations: u64 = spec.layers.iter().map(|l| l.output.len() as u64).sum();
    assert!(activations <= limits.max_activation_floats);
    for (i, layer) in spec.layers.iter().enumerate() {
        assert_eq!(layer.index, i);
        assert!(!layer.output.is_empty());
        assert!(layer.output.c <= limits.max_channels);
    }
    assert!(spec.bflops().is_finite());
    let _ = spec.summary();
}

/// Target `cfg`: the cfg parser with default options.
pub fn cfg(data: &[u8]) {
    let options = ParseConfig::default();
    match NetworkSpec::from_cfg_with(data, &options) {
        Ok(spec) => check_spec(&spec, &options.limits),
        Err(e) => {
            let _ = e.to_string();
        }
    }
}

/// Target `weights`: the weights reader on [`WEIGHTS_CFG`]: a stream is accepted only at the
/// exact length the cfg implies (with a 16- or 20-byte header), every value finite, and each
/// conv layer's arrays of the sizes its spec gives.
pub fn weights(data: &[u8]) {
    let spec = NetworkSpec::from_cfg(WEIGHTS_CFG).expect("the fixed cfg parses");
    let mut convs = 0;
    let read = read_conv_weights(&spec, data, data.len() as u64, |conv, in_c, w| {
        assert_eq!(w.biases.len(), conv.filters);
        assert_eq!(w.kernel.len(), conv.kernel_len(in_c));
        let folded = w.fold();
        assert!(
            folded
                .kernel
                .iter()
                .chain(&folded.bias)
                .all(|v| v.is_finite())
        );
        convs += 1;
        Ok(())
    });
    match read {
        Ok(_header) => {
            assert!(data.len() == WEIGHTS_LEN || data.len() == WEIGHTS_LEN - 4);
            assert_eq!(convs, 3);
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
}

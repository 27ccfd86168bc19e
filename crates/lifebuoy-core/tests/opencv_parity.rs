//! Raw head outputs against OpenCV's Darknet importer (`cv2.dnn.readNetFromDarknet`), on
//! yolov4.cfg, yolov4-tiny.cfg and the shipped 4-head cfg with deterministic random weights at
//! 128x96, and yolov4-tiny.cfg at 320x256 (maps large enough for the Winograd 3x3 path on most
//! of its stride-1 3x3 layers: 1.2e-5 there, as by im2col). The fixtures come from `tools/gen_opencv_fixtures.py`; both sides generate the same
//! 250 MB weights from a seed (`lifebuoy_core::darknet::random`), checked by SHA-256.
//!
//! Tolerance: |ours - opencv| <= 1e-4 * max(1, max|head|) + 1e-4. The weights are calibrated so
//! activations stay of order one (rms 0.5-3.5 through yolov4); the two sides differ only in f32
//! summation order (GEMM blocking) and in the batch-norm epsilon (OpenCV 1e-6, darknet 1e-5, on
//! variances >= 100, where it changes a folded factor by < 5e-8). Measured (2026-12-15, flex
//! backend): max |diff| 7.0e-5 on heads up to 13.8 (relative 5e-6) after 160+ layers, 1.2e-5 for
//! yolov4-tiny. The bound leaves a 12x margin while any wrong operation moves heads by O(0.1).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use std::path::PathBuf;

use lifebuoy_core::darknet::random::{random_weights_file, uniform_f32};
use lifebuoy_core::darknet::{NetworkSpec, ParseConfig};
use lifebuoy_core::npy::read_npy;
use lifebuoy_core::{DarknetNetwork, Tensor, TensorData};
use sha2::{Digest, Sha256};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/opencv")
}

fn cfg_path(rel: &str) -> PathBuf {
    match rel.strip_prefix("../shared/") {
        Some(inside) => support::shared(inside),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(rel),
    }
}

fn check(name: &str) {
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(fixtures().join(format!("{name}.json"))).unwrap())
            .unwrap();
    let (w, h) = (
        meta["width"].as_u64().unwrap() as usize,
        meta["height"].as_u64().unwrap() as usize,
    );
    let options = ParseConfig {
        input_size: Some((w, h)),
        ..Default::default()
    };
    let spec = NetworkSpec::from_cfg_with(
        &std::fs::read(cfg_path(meta["cfg"].as_str().unwrap())).unwrap(),
        &options,
    )
    .unwrap();
    let weights = random_weights_file(&spec, meta["weights_seed"].as_u64().unwrap());
    assert_eq!(
        weights.len() as u64,
        meta["weights_bytes"].as_u64().unwrap(),
        "{name}: weights size"
    );
    let digest: String = Sha256::digest(&weights)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(
        digest,
        meta["weights_sha256"].as_str().unwrap(),
        "{name}: the Rust and Python weight streams differ"
    );
    let device = lifebuoy_core::cpu_device();
    let (net, _) = DarknetNetwork::load(spec, &weights[..], weights.len() as u64, &device).unwrap();
    drop(weights);
    let input = uniform_f32(meta["input_seed"].as_u64().unwrap(), 3 * w * h);
    let heads = net
        .forward(Tensor::from_data(
            TensorData::new(input, [1, 3, h, w]),
            &device,
        ))
        .unwrap();
    let expected = meta["heads"].as_array().unwrap();
    assert_eq!(heads.len(), expected.len());
    for (head, e) in heads.into_iter().zip(expected) {
        let reference =
            read_npy(&std::fs::read(fixtures().join(e["file"].as_str().unwrap())).unwrap())
                .unwrap();
        assert_eq!(head.dims().to_vec(), reference.shape, "{name}: head shape");
        let ours = head.into_data().try_into_vec::<f32>().unwrap();
        let scale = support::max_abs_or_one(&reference.data);
        let worst = support::max_abs_diff(&ours, &reference.data);
        let tolerance = 1e-4 * scale + 1e-4;
        eprintln!(
            "{name} head {}: max |diff| {worst:.2e} (max |head| {scale:.2}, tolerance {tolerance:.2e})",
            e["yolo_layer"]
        );
        assert!(
            worst <= tolerance,
            "{name} head {}: max |diff| {worst} > {tolerance}",
            e["yolo_layer"]
        );
    }
}

#[test]
fn yolov4_matches_opencv() {
    check("yolov4");
}

#[test]
fn yolov4_tiny_matches_opencv() {
    check("yolov4-tiny");
}

#[test]
fn yolov4_tiny_320x256_matches_opencv() {
    // Maps large enough for the Winograd 3x3 kernel on most stride-1 3x3 layers.
    check("yolov4-tiny-320x256");
}

#[test]
fn yolov4_lifebuoy_4_head_matches_opencv() {
    check("yolov4-lifebuoy");
}

//! The typed YOLOv4 modules against the cfg-driven graph: the same weights file must give
//! identical heads (same blocks in the same order, same operations), for the 3-scale network
//! against the unmodified `yolov4.cfg` and for the 4-scale network against its emitted cfg.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use lifebuoy_core::darknet::random::{random_weights_file, uniform_f32};
use lifebuoy_core::darknet::{NetworkSpec, ParseConfig};
use lifebuoy_core::yolov4::YoloV4Config;
use lifebuoy_core::{DarknetNetwork, Tensor, TensorData, YoloNetwork};

fn heads_equal(config: YoloV4Config, cfg_text: &str, seed: u64) {
    let device = lifebuoy_core::cpu_device();
    let (w, h) = (config.width, config.height);
    let options = ParseConfig {
        input_size: Some((w, h)),
        ..Default::default()
    };
    let spec = NetworkSpec::from_cfg_with(cfg_text.as_bytes(), &options).unwrap();
    let weights = random_weights_file(&spec, seed);
    let len = weights.len() as u64;
    let (graph, _) = DarknetNetwork::load(spec, &weights[..], len, &device).unwrap();
    let typed = config.load_weights(&weights[..], len, &device).unwrap();
    drop(weights);
    let shapes = |s: &NetworkSpec| {
        s.layers
            .iter()
            .map(|l| (l.kind.clone(), l.input, l.output))
            .collect::<Vec<_>>()
    };
    assert_eq!(shapes(typed.spec()), shapes(graph.spec()));
    let input = || {
        Tensor::from_data(
            TensorData::new(uniform_f32(seed + 100, 2 * 3 * w * h), [2, 3, h, w]),
            &device,
        )
    };
    let a = graph.forward(input()).unwrap();
    let b = typed.forward_heads(input()).unwrap();
    assert_eq!(a.len(), b.len());
    for (x, y) in a.into_iter().zip(b) {
        assert_eq!(x.dims(), y.dims());
        let (x, y) = (
            x.into_data().try_into_vec::<f32>().unwrap(),
            y.into_data().try_into_vec::<f32>().unwrap(),
        );
        let worst = support::max_abs_diff(&x, &y);
        assert_eq!(worst, 0.0, "typed and graph heads differ by {worst}");
    }
}

#[test]
fn three_scale_typed_network_equals_yolov4_cfg() {
    let cfg = std::fs::read_to_string(support::shared("cfg/yolov4.cfg")).unwrap();
    heads_equal(
        YoloV4Config::yolov4_coco().with_width(128).with_height(96),
        &cfg,
        11,
    );
}

#[test]
fn four_scale_typed_network_equals_its_emitted_cfg() {
    let config = YoloV4Config::lifebuoy().with_width(96).with_height(64);
    let cfg = config.to_cfg().unwrap();
    heads_equal(config, &cfg, 12);
}

#[test]
fn weights_for_another_network_are_rejected() {
    // yolov4.cfg weights are too short for the 4-scale network: a typed error, no panic.
    let device = lifebuoy_core::cpu_device();
    let spec = NetworkSpec::from_cfg(
        &std::fs::read_to_string(support::shared("cfg/yolov4-tiny.cfg")).unwrap(),
    )
    .unwrap();
    let weights = random_weights_file(&spec, 1);
    let err = YoloV4Config::lifebuoy()
        .load_weights(&weights[..], weights.len() as u64, &device)
        .unwrap_err();
    assert!(
        err.to_string().contains("weights end inside layer"),
        "{err}"
    );
}

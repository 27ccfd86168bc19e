//! The wgpu backend against the CPU backend (flex). Runs in CI on the software Vulkan driver
//! (lavapipe, `mesa-vulkan-drivers`), which is 30-60x slower than flex, so inputs are small.
//!
//! Tolerance: 1e-4 * max(1, max|head|) + 1e-4, as for OpenCV: the backends differ in
//! summation order and in exp/tanh implementations (measured below, printed by the test).
#![cfg(feature = "wgpu")]
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use lifebuoy_core::darknet::random::{random_weights_file, uniform_f32};
use lifebuoy_core::darknet::{NetworkSpec, ParseConfig};
use lifebuoy_core::{DarknetNetwork, Device, Tensor, TensorData};

fn compare(cfg: &str, size: (usize, usize), seed: u64) {
    let options = ParseConfig {
        input_size: Some(size),
        ..Default::default()
    };
    let spec = NetworkSpec::from_cfg_with(&std::fs::read(cfg).unwrap(), &options).unwrap();
    let weights = random_weights_file(&spec, seed);
    let (w, h) = size;
    let input = uniform_f32(seed + 1, 3 * w * h);
    let run = |device: Device| -> Vec<Vec<f32>> {
        let (net, _) =
            DarknetNetwork::load(spec.clone(), &weights[..], weights.len() as u64, &device)
                .unwrap();
        let x = Tensor::from_data(TensorData::new(input.clone(), [1, 3, h, w]), &device);
        net.forward(x)
            .unwrap()
            .into_iter()
            .map(|t| t.into_data().try_into_vec::<f32>().unwrap())
            .collect()
    };
    let cpu = run(lifebuoy_core::cpu_device());
    let gpu = run(Device::wgpu(Default::default()));
    assert_eq!(cpu.len(), gpu.len(), "{cfg}: heads on flex and wgpu");
    for (a, b) in cpu.iter().zip(&gpu) {
        let scale = support::max_abs_or_one(a);
        let worst = support::max_abs_diff(a, b);
        eprintln!("{cfg}: wgpu vs flex max |diff| {worst:.2e} (max |head| {scale:.2})");
        assert!(worst <= 1e-4 * scale + 1e-4, "{cfg}: {worst}");
    }
}

#[test]
fn yolov4_tiny_on_wgpu_matches_cpu() {
    compare(
        support::shared("cfg/yolov4-tiny.cfg").to_str().unwrap(),
        (96, 64),
        21,
    );
}

#[test]
fn yolo_fastest_on_wgpu_matches_cpu() {
    let (_, cfg, _, _) = support::shared_models().remove(0);
    compare(cfg.to_str().unwrap(), (96, 64), 22);
}

//! Forward-pass time of darknet models on the CPU backend (flex by default).
//!
//! `cargo bench --bench forward` — models in `../shared/models` with their real weights, and
//! yolov4 / yolov4-tiny / the improved 4-head YOLOv4 with deterministic random weights (timing
//! does not depend on the values). `LIFEBUOY_BENCH_LARGE=0` skips the 416/608 YOLOv4 variants.
//! On CPUs with AMX or AVX-512 BF16 the 4-head YOLOv4 is also timed with the opt-in bf16
//! convolutions.
//! yolo-fastest-1.1 and yolov4-tiny are also timed without the between-layer spinning of the
//! rayon workers (`ExecutionPolicy::spin_between_layers = false`) and on rayon's global pool
//! instead of the crate's pinned one (`pin_threads = false`), the measurements behind those
//! defaults (criterion runs the passes back to back; the pinning matters most with a frame's
//! idle time between passes, see the README).
//!
//! `LIFEBUOY_BENCH_DEVICE=wgpu cargo bench --bench forward --features wgpu` runs the same on
//! the default wgpu device (a GPU, or Mesa's lavapipe on a machine without one).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use criterion::{Criterion, criterion_group, criterion_main};
use lifebuoy::core::darknet::random::{random_weights_file, uniform_f32};
use lifebuoy::core::darknet::{NetworkSpec, ParseConfig};
use lifebuoy::core::yolov4::YoloV4Config;
use lifebuoy::core::{DarknetNetwork, Device, ExecutionPolicy, Precision, Tensor, TensorData};

/// The device under test: the CPU backend, or wgpu with `LIFEBUOY_BENCH_DEVICE=wgpu`.
fn bench_device() -> Device {
    match std::env::var("LIFEBUOY_BENCH_DEVICE").as_deref() {
        #[cfg(feature = "wgpu")]
        Ok("wgpu") => Device::wgpu(Default::default()),
        Ok(other) if other != "cpu" => {
            panic!("LIFEBUOY_BENCH_DEVICE={other}: use cpu, or wgpu with --features wgpu")
        }
        _ => lifebuoy::core::cpu_device(),
    }
}

fn random_network(cfg_text: &str, size: usize) -> DarknetNetwork {
    let options = ParseConfig {
        input_size: Some((size, size)),
        ..Default::default()
    };
    let spec = NetworkSpec::from_cfg_with(cfg_text.as_bytes(), &options).expect("cfg");
    let weights = random_weights_file(&spec, 1);
    DarknetNetwork::load(spec, &weights[..], weights.len() as u64, &bench_device())
        .expect("weights")
        .0
}

fn bench_network(c: &mut Criterion, name: &str, net: &DarknetNetwork) {
    let device = bench_device();
    let n = &net.spec().net;
    let (w, h) = (n.width, n.height);
    let input = uniform_f32(2, 3 * w * h);
    let bflops = net.spec().bflops();
    let mut group = c.benchmark_group("forward");
    group.sample_size(10);
    group.bench_function(format!("{name} {w}x{h} ({bflops:.1} BFLOPs)"), |b| {
        b.iter(|| {
            let x = Tensor::from_data(TensorData::new(input.clone(), [1, 3, h, w]), &device);
            let heads = net.forward(x).expect("forward");
            // Read the results back, as a detector must.
            heads
                .into_iter()
                .map(|t| t.into_data().num_elements())
                .sum::<usize>()
        })
    });
    group.finish();
}

fn forward(c: &mut Criterion) {
    let device = bench_device();
    let without_spinning = |net: &mut DarknetNetwork| {
        net.set_execution(ExecutionPolicy {
            spin_between_layers: false,
            ..ExecutionPolicy::default()
        })
    };
    let without_pinning = |net: &mut DarknetNetwork| {
        net.set_execution(ExecutionPolicy {
            pin_threads: false,
            ..ExecutionPolicy::default()
        })
    };
    for (name, cfg, weights, _) in support::shared_models() {
        let mut net = DarknetNetwork::from_files(&cfg, &weights, &ParseConfig::default(), &device)
            .expect("model");
        bench_network(c, name, &net);
        if name == "yolo-fastest-1.1" {
            without_spinning(&mut net);
            bench_network(c, &format!("{name} without spinning"), &net);
            without_pinning(&mut net);
            bench_network(c, &format!("{name} on the global pool"), &net);
        }
    }
    let tiny = std::fs::read_to_string(support::shared("cfg/yolov4-tiny.cfg")).expect("cfg");
    let mut tiny = random_network(&tiny, 416);
    bench_network(c, "yolov4-tiny", &tiny);
    without_spinning(&mut tiny);
    bench_network(c, "yolov4-tiny without spinning", &tiny);
    without_pinning(&mut tiny);
    bench_network(c, "yolov4-tiny on the global pool", &tiny);
    if std::env::var("LIFEBUOY_BENCH_LARGE").as_deref() != Ok("0") {
        let v4 = std::fs::read_to_string(support::shared("cfg/yolov4.cfg")).expect("cfg");
        let lifebuoy = YoloV4Config::lifebuoy().to_cfg().expect("cfg");
        for size in [416, 608] {
            bench_network(c, "yolov4", &random_network(&v4, size));
            let mut improved = random_network(&lifebuoy, size);
            bench_network(c, "yolov4-lifebuoy (4 heads)", &improved);
            // The opt-in reduced precision, where the CPU has AMX or AVX-512 BF16.
            if improved.set_precision(Precision::Bf16) == Precision::Bf16 {
                bench_network(c, "yolov4-lifebuoy (4 heads) bf16", &improved);
            }
        }
    }
}

criterion_group!(benches, forward);
criterion_main!(benches);

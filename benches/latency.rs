//! End-to-end latency of the rescue loop per frame on the CPU: a JPEG file decoded, detected,
//! ranged, filtered and turned into a command record (`FolderSource` + `RescueLoop::step`,
//! what `rescue FRAMES_DIR` does per frame), for yolo-fastest-1.1 at 320 (real weights) and the
//! paper's 4-head YOLOv4 at 416 (random weights: the time does not depend on the values).
//!
//! `cargo bench --bench latency` (`LIFEBUOY_BENCH_LARGE=0` skips the 4-head YOLOv4).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use criterion::{Criterion, criterion_group, criterion_main};
use lifebuoy::classes::default_class_names;
use lifebuoy::core::darknet::random::random_weights_file;
use lifebuoy::core::darknet::{NetworkSpec, ParseConfig};
use lifebuoy::core::yolov4::YoloV4Config;
use lifebuoy::core::{DarknetNetwork, Detector};
use lifebuoy::{
    FolderSource, FrameSource, ImageLimits, PipelineConfig, RescueLoop, RescuePipeline, cpu_device,
};

/// A folder holding one JPEG frame (the shared `person.jpg`, 640x424).
fn one_frame_folder() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("lifebuoy-bench-latency-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(support::shared("images/person.jpg"), dir.join("frame.jpg")).unwrap();
    dir
}

fn bench_loop(c: &mut Criterion, name: &str, pipeline: RescuePipeline) {
    let dir = one_frame_folder();
    let mut rescue = RescueLoop::new(pipeline);
    let mut group = c.benchmark_group("latency");
    group.sample_size(10);
    let mut t = 0.0;
    group.bench_function(format!("{name}: jpeg file -> command record"), |b| {
        b.iter(|| {
            let mut source = FolderSource::open(&dir, 10.0, ImageLimits::default()).unwrap();
            let mut frame = source.next_frame().unwrap().unwrap();
            // Successive timestamps, so the filter sees a moving clock.
            t += 0.1;
            frame.t_s = t;
            let record = rescue.step(Ok(frame), 1.0);
            assert!(record.error.is_none());
            record
        })
    });
    group.finish();
    let _ = std::fs::remove_dir_all(dir);
}

fn latency(c: &mut Criterion) {
    let (_, cfg, weights, names) = support::shared_models().remove(0);
    let fastest = RescuePipeline::from_files(
        &cfg,
        &weights,
        Some(&names),
        PipelineConfig::default(),
        &cpu_device(),
    )
    .unwrap();
    bench_loop(c, "yolo-fastest-1.1 320", fastest);
    if std::env::var("LIFEBUOY_BENCH_LARGE").as_deref() != Ok("0") {
        let cfg = YoloV4Config::lifebuoy().to_cfg().unwrap();
        let options = ParseConfig {
            input_size: Some((416, 416)),
            ..Default::default()
        };
        let spec = NetworkSpec::from_cfg_with(cfg.as_bytes(), &options).unwrap();
        let weights = random_weights_file(&spec, 1);
        let device = cpu_device();
        let (net, _) =
            DarknetNetwork::load(spec, &weights[..], weights.len() as u64, &device).unwrap();
        let detector = Detector::new(net, device);
        let names = default_class_names(detector.num_classes());
        let pipeline = RescuePipeline::new(detector, names, PipelineConfig::default()).unwrap();
        bench_loop(c, "yolov4-lifebuoy (4 heads) 416", pipeline);
    }
}

criterion_group!(benches, latency);
criterion_main!(benches);

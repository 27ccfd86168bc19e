//! Per-stage and whole-frame timings of the rescue pipeline on the CPU (flex backend):
//! preprocessing (darknet's resize), the forward pass, NMS, ranging, and `process` on a frame.
//!
//! `cargo bench --bench pipeline`
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use criterion::{Criterion, criterion_group, criterion_main};
use lifebuoy::core::preprocess::{PlanarImage, fit_to_network};
use lifebuoy::ranging::{BBox, FrameRanger, PartObservation, RangingConfig};
use lifebuoy::{PipelineConfig, RealSizeTable, RescuePipeline, cpu_device};

fn pipeline_benches(c: &mut Criterion) {
    let (_, cfg, weights, names) = support::shared_models().remove(0);
    let mut pipeline = RescuePipeline::from_files(
        &cfg,
        &weights,
        Some(&names),
        PipelineConfig::default(),
        &cpu_device(),
    )
    .expect("model");
    let frame = image::open(support::shared("images/person.jpg")).expect("image");
    let mut group = c.benchmark_group("pipeline");
    group.sample_size(30);
    let planar = PlanarImage::from_image(&frame).expect("image");
    group.bench_function(
        "preprocess 640x424 -> 320x320 (to planar + darknet resize)",
        |b| {
            b.iter(|| {
                fit_to_network(
                    &PlanarImage::from_image(&frame).expect("image"),
                    320,
                    320,
                    false,
                )
            })
        },
    );
    group.bench_function("darknet resize only 640x424 -> 608x608", |b| {
        b.iter(|| planar.resize(608, 608))
    });
    group.bench_function(
        "detect yolo-fastest-1.1 (preprocess, forward, decode, NMS)",
        |b| b.iter(|| pipeline.detect(&frame).expect("detect")),
    );
    group.bench_function(
        "process yolo-fastest-1.1 (detect + ranging + filter + command)",
        |b| b.iter(|| pipeline.process(&frame, 2.0, 0.1).expect("process")),
    );
    // Ranging alone: 20 body-part detections in a 1920x1080 frame.
    let ranger = FrameRanger::try_new(RangingConfig {
        real_sizes: RealSizeTable::with_person(),
        ..RangingConfig::default()
    })
    .expect("ranger");
    let parts = ["face", "hand", "arm", "back", "face_side"];
    let observations: Vec<PartObservation<'_>> = (0..20)
        .map(|i| {
            let x = 800.0 + 10.0 * i as f64;
            PartObservation {
                class_name: parts[i % parts.len()],
                bbox: BBox::new(x, 500.0, x + 60.0, 580.0),
                confidence: 0.5 + 0.02 * i as f64,
            }
        })
        .collect();
    group.bench_function("ranging 20 detections (Eq. 4-10 + vote)", |b| {
        b.iter(|| ranger.locate(&observations).expect("locate"))
    });
    group.finish();
}

criterion_group!(benches, pipeline_benches);
criterion_main!(benches);

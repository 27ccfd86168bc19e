//! One frame with 20 detections through identification (Eq. 4), bearing (Eq. 5-6),
//! distance (Eq. 8-10) with the vote, and the temporal filter. Goal: under 10 µs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use lifebuoy_ranging::kalman::KalmanConfig;
use lifebuoy_ranging::speed::{SpeedConfig, SpeedController};
use lifebuoy_ranging::temporal::{BlendConfig, RangeFilter, TemporalConfig, TemporalFilter};
use lifebuoy_ranging::{BBox, FrameRanger, PartObservation, RangingConfig};

/// 20 detections: 17 parts of one person around 8 m and 20° left with scatter, two false
/// parts elsewhere and one class that is not a body part.
fn frame() -> Vec<PartObservation<'static>> {
    const CLASSES: [&str; 6] = ["face", "face_side", "arm", "hand", "back", "lifejacket"];
    let mut obs: Vec<PartObservation<'static>> = (0..17)
        .map(|i| {
            let class = CLASSES[i % CLASSES.len()];
            let jitter = (i as f64 * 0.7).sin();
            let (cx, d) = (
                640.0 + 30.0 * jitter,
                60.0 + 15.0 * jitter + 10.0 * (i % 3) as f64,
            );
            let bbox = BBox::new(cx - 0.3 * d, 500.0, cx + 0.3 * d, 500.0 + 0.8 * d);
            PartObservation::new(class, bbox, 0.3 + 0.04 * i as f64)
        })
        .collect();
    obs.push(PartObservation::new(
        "arm",
        BBox::new(1500.0, 600.0, 1900.0, 800.0),
        0.6,
    ));
    obs.push(PartObservation::new(
        "hand",
        BBox::new(100.0, 100.0, 110.0, 112.0),
        0.4,
    ));
    obs.push(PartObservation::new(
        "boat",
        BBox::new(0.0, 0.0, 800.0, 300.0),
        0.9,
    ));
    obs
}

fn bench(c: &mut Criterion) {
    let ranger = FrameRanger::try_new(RangingConfig::default()).unwrap();
    let obs = frame();
    assert_eq!(obs.len(), 20);
    let m = ranger.locate(&obs).unwrap();
    assert!(m.identified && m.distance_m.is_some());

    c.bench_function("locate_20_detections", |b| {
        b.iter(|| ranger.locate(black_box(&obs)).unwrap())
    });

    let configs = [
        (
            "frame_20_detections_blend",
            TemporalConfig::Blend(BlendConfig::default()),
        ),
        (
            "frame_20_detections_kalman",
            TemporalConfig::Kalman(KalmanConfig::default()),
        ),
    ];
    for (name, config) in configs {
        let mut filter = TemporalFilter::try_new(config).unwrap();
        let mut speed = SpeedController::try_new(SpeedConfig::default()).unwrap();
        c.bench_function(name, |b| {
            b.iter(|| {
                let m = ranger.locate(black_box(&obs)).unwrap();
                let d = filter.update(m.distance_m, 2.0, 0.04).unwrap();
                speed.update(d, m.bearing_deg).unwrap()
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);

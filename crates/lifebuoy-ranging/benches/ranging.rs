//! One frame with 20 detections through identification (Eq. 4), bearing (Eq. 5-6),
//! distance (Eq. 8-10) with the vote, and the temporal filter. Goal: under 10 µs.
//!
//! Several people: 20 parts of five persons grouped (single linkage), ranged per person,
//! associated with five tracks (Hungarian) and a target chosen. Goal: under 20 µs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use lifebuoy_ranging::kalman::KalmanConfig;
use lifebuoy_ranging::speed::{SpeedConfig, SpeedController};
use lifebuoy_ranging::temporal::{BlendConfig, RangeFilter, TemporalConfig, TemporalFilter};
use lifebuoy_ranging::{
    BBox, FrameRanger, PartObservation, PersonTracker, RangingConfig, TargetConfig, TargetSelector,
    TrackerConfig,
};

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

/// Five persons of four parts each (face, two arms, a hand) at 5-27 m, spread over the view
/// (neighbours differ in range by more than the grouping's tolerance).
fn five_persons() -> Vec<PartObservation<'static>> {
    let mut obs = Vec::new();
    for p in 0..5 {
        let centre_x = 200.0 + 380.0 * p as f64;
        let distance_m = [5.0, 9.0, 14.0, 20.0, 27.0][p];
        let px_per_cm = 66.38 / (distance_m + 2.71);
        for (class, size_cm, u_cm, conf) in [
            ("face", 30.0, 0.0, 0.85),
            ("arm", 50.0, -40.0, 0.7),
            ("arm", 50.0, 40.0, 0.65),
            ("hand", 20.0, 50.0, 0.55),
        ] {
            let d = size_cm * px_per_cm;
            let cx = centre_x + u_cm * px_per_cm;
            let bbox = BBox::new(cx - 0.3 * d, 500.0, cx + 0.3 * d, 500.0 + 0.8 * d);
            obs.push(PartObservation::new(class, bbox, conf));
        }
    }
    obs
}

fn bench_persons(c: &mut Criterion) {
    let ranger = FrameRanger::try_new(RangingConfig::default()).unwrap();
    let obs = five_persons();
    assert_eq!(obs.len(), 20);
    let persons = ranger.locate_persons(&obs).unwrap();
    assert_eq!(persons.persons.len(), 5);
    let mut tracker =
        PersonTracker::try_new(TrackerConfig::default(), TemporalConfig::default()).unwrap();
    let mut target = TargetSelector::try_new(TargetConfig::default()).unwrap();
    tracker.update(&persons.persons, 0.0, 0.1).unwrap();
    assert_eq!(tracker.tracks().len(), 5);

    c.bench_function("locate_persons_20_parts", |b| {
        b.iter(|| ranger.locate_persons(black_box(&obs)).unwrap())
    });
    // Steady state: five tracks matched with the five persons of every frame.
    c.bench_function("persons_20_parts_5_tracks", |b| {
        b.iter(|| {
            let persons = ranger.locate_persons(black_box(&obs)).unwrap();
            tracker.update(&persons.persons, 0.0, 0.1).unwrap();
            target.choose(tracker.tracks())
        })
    });
    assert_eq!(tracker.tracks().len(), 5, "the tracks must stay matched");
}

criterion_group!(benches, bench, bench_persons);
criterion_main!(benches);

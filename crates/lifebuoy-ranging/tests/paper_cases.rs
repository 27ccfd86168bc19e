//! The paper's worked cases (Fig. 9, Fig. 10), resolution handling, and a whole approach
//! through ranger, filter and speed controller.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use lifebuoy_ranging::kalman::KalmanConfig;
use lifebuoy_ranging::speed::{SpeedConfig, SpeedController, SpeedLevel};
use lifebuoy_ranging::temporal::{RangeFilter, TemporalConfig, TemporalFilter};
use lifebuoy_ranging::{
    BBox, BearingModel, Calibration, Camera, FrameRanger, PartObservation, RangingConfig,
    RangingError, RealSizeTable,
};

fn ranger(config: RangingConfig) -> FrameRanger {
    FrameRanger::try_new(config).unwrap()
}

/// The box diagonal (px, 1920 x 1080) at which Eq. 13 gives `distance_m` for real size `w_cm`.
fn diagonal_for(w_cm: f64, distance_m: f64) -> f64 {
    66.38 * w_cm / (distance_m + 2.71)
}

/// A box centred at column `centre_x_px` whose diagonal is `diagonal_px`, with aspect `w:h`.
fn box_at(centre_x_px: f64, diagonal_px: f64, w: f64, h: f64) -> BBox<f64> {
    let k = diagonal_px / w.hypot(h);
    BBox::new(
        centre_x_px - k * w / 2.0,
        400.0,
        centre_x_px + k * w / 2.0,
        400.0 + k * h,
    )
}

/// Column of a bearing under Eq. 5 with the paper's camera.
fn column_for(bearing_deg: f64) -> f64 {
    960.0 + bearing_deg / 120.0 * 1920.0
}

/// A Table I part at `bearing_deg` and `distance_m` (under Eq. 5 and Eq. 13), box aspect w:h.
fn part(
    class: &'static str,
    bearing_deg: f64,
    distance_m: f64,
    aspect: (f64, f64),
    p: f64,
) -> PartObservation<'static> {
    let w_cm = RealSizeTable::default().get(class).unwrap();
    let bbox = box_at(
        column_for(bearing_deg),
        diagonal_for(w_cm, distance_m),
        aspect.0,
        aspect.1,
    );
    PartObservation::new(class, bbox, p)
}

#[test]
fn fig_9_hand_and_arm_give_7_52_m_at_39_6_deg_left_and_cruise() {
    // Fig. 9: a hand and an arm, 7.52 m, 39.6° to the left; the command is the 3-10 m level.
    let obs = [
        part("hand", -39.6, 7.52, (3.0, 4.0), 0.62),
        part("arm", -39.6, 7.52, (4.0, 1.0), 0.71),
    ];
    let m = ranger(RangingConfig::default()).locate(&obs).unwrap();
    assert!(m.identified && (m.confidence_sum - 1.33).abs() < 1e-12);
    assert!(
        (m.bearing_deg.unwrap() + 39.6).abs() < 1e-9,
        "{:?}",
        m.bearing_deg
    );
    assert!(
        (m.distance_m.unwrap() - 7.52).abs() < 1e-9,
        "{:?}",
        m.distance_m
    );
    assert!(
        m.observations
            .iter()
            .all(|o| o.bearing_kept && o.distance_kept)
    );
    let mut speed = SpeedController::try_new(SpeedConfig::default()).unwrap();
    let command = speed.update(m.distance_m, m.bearing_deg).unwrap();
    assert_eq!(command.level, SpeedLevel::Cruise);
    assert_eq!(command.speed_mps, 2.0);
    assert_eq!(command.heading_deg, m.bearing_deg);
}

#[test]
fn fig_10_lifebuoy_taken_for_an_arm_is_voted_out() {
    // The tester, 9 m away and 15° right, shows a face, a hand and an arm with some scatter;
    // a yellow lifebuoy 3 m away and 30° left is detected as an arm.
    let obs = [
        part("face", 15.0, 9.0, (1.0, 1.0), 0.85),
        part("hand", 16.5, 8.4, (1.0, 1.0), 0.55),
        part("arm", 13.8, 9.7, (1.0, 1.0), 0.6),
        part("arm", -30.0, 3.0, (2.0, 1.0), 0.7),
    ];
    let m = ranger(RangingConfig::default()).locate(&obs).unwrap();
    let kept: Vec<(bool, bool)> = m
        .observations
        .iter()
        .map(|o| (o.bearing_kept, o.distance_kept))
        .collect();
    assert_eq!(
        kept,
        [(true, true), (true, true), (true, true), (false, false)]
    );
    let p_sum = 0.85 + 0.55 + 0.6;
    let bearing = (15.0 * 0.85 + 16.5 * 0.55 + 13.8 * 0.6) / p_sum;
    let distance = (9.0 * 0.85 + 8.4 * 0.55 + 9.7 * 0.6) / p_sum;
    assert!((m.bearing_deg.unwrap() - bearing).abs() < 1e-9);
    assert!((m.distance_m.unwrap() - distance).abs() < 1e-9);
    // Without the vote the false arm drags the range to 7.3 m and the heading to +4°.
    let config = RangingConfig {
        vote: lifebuoy_ranging::VoteConfig::disabled(),
        ..RangingConfig::default()
    };
    let naive = ranger(config).locate(&obs).unwrap();
    assert!(naive.distance_m.unwrap() < 7.5 && naive.bearing_deg.unwrap() < 5.0);
}

#[test]
fn fig_10_two_detections_cannot_be_voted() {
    // With one true part and the false arm there is no majority: both are kept (documented).
    let obs = [
        part("face", 15.0, 9.0, (1.0, 1.0), 0.8),
        part("arm", -30.0, 3.0, (1.0, 1.0), 0.7),
    ];
    let m = ranger(RangingConfig::default()).locate(&obs).unwrap();
    assert!(
        m.observations
            .iter()
            .all(|o| o.bearing_kept && o.distance_kept)
    );
}

#[test]
fn same_scene_at_three_resolutions_ranges_the_same() {
    // 1920 x 1080 (reference), 1280 x 720 (same aspect), 1440 x 1080 (4:3, horizontal scale).
    let reference = box_at(500.0, 200.0, 3.0, 4.0);
    let at = |width_px: u32, height_px: u32| {
        let s = f64::from(width_px) / 1920.0;
        let b = BBox::new(
            reference.xmin * s,
            reference.ymin * s,
            reference.xmax * s,
            reference.ymax * s,
        );
        let config = RangingConfig {
            camera: Camera {
                width_px,
                height_px,
                ..Camera::default()
            },
            ..RangingConfig::default()
        };
        ranger(config)
            .locate(&[PartObservation::new("face", b, 0.9)])
            .unwrap()
    };
    let base = at(1920, 1080);
    assert!((base.distance_m.unwrap() - 7.247).abs() < 1e-9);
    for (w, h) in [(1280, 720), (1440, 1080), (640, 360)] {
        let m = at(w, h);
        assert!((m.distance_m.unwrap() - 7.247).abs() < 1e-9, "{w}x{h}");
        assert!(
            (m.bearing_deg.unwrap() - base.bearing_deg.unwrap()).abs() < 1e-9,
            "{w}x{h}"
        );
    }
}

#[test]
fn left_edge_and_pinhole_bearings_through_the_ranger() {
    let obs = [PartObservation::new(
        "back",
        box_at(0.0, 300.0, 1.0, 1.0),
        0.95,
    )];
    let linear = ranger(RangingConfig::default()).locate(&obs).unwrap();
    assert!((linear.bearing_deg.unwrap() + 60.0).abs() < 1e-12);
    let config = RangingConfig {
        bearing_model: BearingModel::Pinhole,
        ..RangingConfig::default()
    };
    let obs = [PartObservation::new(
        "back",
        box_at(480.0, 300.0, 1.0, 1.0),
        0.95,
    )];
    let pinhole = ranger(config).locate(&obs).unwrap();
    // atan(−480 / (960 / tan 60°)) = −atan(tan(60°) / 2) = −40.8934°.
    assert!((pinhole.bearing_deg.unwrap() + 40.893_394_649_131).abs() < 1e-9);
}

#[test]
fn person_class_for_coco_models_is_an_opt_in_extension() {
    let person = box_at(960.0, 600.0, 1.0, 3.0);
    let obs = [PartObservation::new("person", person, 0.9)];
    let paper = ranger(RangingConfig::default()).locate(&obs).unwrap();
    assert!(!paper.identified && paper.observations[0].real_size_cm.is_none());
    let config = RangingConfig {
        real_sizes: RealSizeTable::with_person(),
        ..RangingConfig::default()
    };
    let coco = ranger(config).locate(&obs).unwrap();
    // 66.38 × 180 / 600 − 2.71 = 17.204 m.
    assert!((coco.distance_m.unwrap() - 17.204).abs() < 1e-9);
}

#[test]
fn approach_through_ranger_kalman_and_speed_levels() {
    // The lifebuoy runs at the commanded speed towards a person at 25 m, at 10 frames/s.
    // The detector sees a face; every 7th frame sees nothing; two frames have a false arm.
    let ranger = ranger(RangingConfig::default());
    let mut filter =
        TemporalFilter::try_new(TemporalConfig::Kalman(KalmanConfig::default())).unwrap();
    let mut speed = SpeedController::try_new(SpeedConfig::default()).unwrap();
    let (dt, mut truth, mut own_speed) = (0.1, 25.0, 0.0);
    let mut levels = Vec::new();
    for frame in 0..400 {
        let face = box_at(column_for(-10.0), diagonal_for(30.0, truth), 1.0, 1.2);
        let mut obs = vec![PartObservation::new("face", face, 0.9)];
        if frame % 7 == 3 {
            obs.clear();
        }
        if frame == 50 || frame == 51 {
            obs.push(PartObservation::new(
                "arm",
                box_at(column_for(40.0), 700.0, 1.0, 1.0),
                0.3,
            ));
        }
        let m = ranger.locate(&obs).unwrap();
        let d = filter.update(m.distance_m, own_speed, dt).unwrap();
        let command = speed.update(d, m.bearing_deg).unwrap();
        if levels.last() != Some(&command.level) {
            levels.push(command.level);
        }
        if let Some(d) = d {
            assert!(
                (d - truth).abs() < 0.2 * truth + 0.5,
                "frame {frame}: {d} vs {truth}"
            );
        }
        own_speed = command.speed_mps;
        truth = (truth - own_speed * dt).max(0.2);
        if truth <= 0.2 {
            break;
        }
    }
    assert_eq!(
        levels,
        [SpeedLevel::Full, SpeedLevel::Cruise, SpeedLevel::Coast]
    );
}

#[test]
fn calibration_of_the_ranger_is_validated() {
    let config = RangingConfig {
        calibration: Calibration {
            a: -1.0,
            ..Calibration::default()
        },
        ..RangingConfig::default()
    };
    assert!(matches!(
        FrameRanger::try_new(config),
        Err(RangingError::InvalidCalibration { .. })
    ));
}

//! Frame-level properties of FrameRanger::locate over random detections.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use lifebuoy_ranging::{BBox, BearingModel, Camera, FrameRanger, PartObservation, RangingConfig};
use proptest::prelude::*;

const CLASSES: [&str; 8] = [
    "face",
    "face_side",
    "arm",
    "hand",
    "back",
    "lifejacket",
    "boat",
    "person",
];

/// (class index, xmin, ymin, width, height, confidence) on a 1/64 px grid, so that mirroring
/// about the centre column is exact.
fn detection() -> impl Strategy<Value = (usize, f64, f64, f64, f64, f64)> {
    (
        0..CLASSES.len(),
        0u32..(1900 * 64),
        0u32..(1000 * 64),
        64u32..(600 * 64),
        64u32..(600 * 64),
        0.0f64..=1.0,
    )
        .prop_map(|(c, x, y, w, h, p)| {
            let grid = |v: u32| f64::from(v) / 64.0;
            (c, grid(x), grid(y), grid(w), grid(h), p)
        })
}

fn observations(raw: &[(usize, f64, f64, f64, f64, f64)]) -> Vec<PartObservation<'static>> {
    raw.iter()
        .map(|&(c, x, y, w, h, p)| {
            PartObservation::new(CLASSES[c], BBox::new(x, y, x + w, y + h), p)
        })
        .collect()
}

fn ranger(pinhole: bool) -> FrameRanger {
    let bearing_model = if pinhole {
        BearingModel::Pinhole
    } else {
        BearingModel::Linear
    };
    FrameRanger::try_new(RangingConfig {
        bearing_model,
        ..RangingConfig::default()
    })
    .unwrap()
}

proptest! {
    #[test]
    fn fused_values_are_finite_and_within_the_kept_per_box_values(
        raw in prop::collection::vec(detection(), 0..25),
        pinhole in any::<bool>(),
    ) {
        let m = ranger(pinhole).locate(&observations(&raw)).unwrap();
        prop_assert_eq!(m.observations.len(), raw.len());
        prop_assert!(m.confidence_sum.is_finite());
        prop_assert_eq!(m.identified, m.distance_m.is_some());
        prop_assert_eq!(m.identified, m.bearing_deg.is_some());
        let span = |values: Vec<f64>| {
            (values.iter().copied().fold(f64::INFINITY, f64::min), values.iter().copied().fold(f64::NEG_INFINITY, f64::max))
        };
        if let Some(b) = m.bearing_deg {
            let (lo, hi) = span(m.observations.iter().filter(|o| o.bearing_kept).filter_map(|o| o.bearing_deg).collect());
            prop_assert!(lo <= b && b <= hi, "{lo} <= {b} <= {hi}");
        }
        if let Some(d) = m.distance_m {
            let (lo, hi) = span(m.observations.iter().filter(|o| o.distance_kept).filter_map(|o| o.distance_m).collect());
            prop_assert!(d >= 0.0 && lo <= d && d <= hi, "{lo} <= {d} <= {hi}");
        }
    }

    #[test]
    fn mirroring_the_frame_negates_the_bearing(
        raw in prop::collection::vec(detection(), 1..25),
        pinhole in any::<bool>(),
    ) {
        let width = f64::from(Camera::default().width_px);
        let mirrored: Vec<_> = raw.iter().map(|&(c, x, y, w, h, p)| (c, width - x - w, y, w, h, p)).collect();
        let r = ranger(pinhole);
        let a = r.locate(&observations(&raw)).unwrap();
        let b = r.locate(&observations(&mirrored)).unwrap();
        prop_assert_eq!(a.bearing_deg.map(|v| -v), b.bearing_deg);
        prop_assert_eq!(a.distance_m, b.distance_m);
    }

    #[test]
    fn a_bigger_box_is_never_farther_in_a_frame(
        x in 0.0f64..1800.0,
        w in 1.0f64..500.0,
        h in 1.0f64..500.0,
        grow in 0.0f64..500.0,
        class in 0usize..6,
    ) {
        let r = ranger(false);
        let small = BBox::new(x, 100.0, x + w, 100.0 + h);
        let big = BBox::new(x, 100.0, x + w + grow, 100.0 + h + grow);
        let d = |b| r.locate(&[PartObservation::new(CLASSES[class], b, 0.9)]).unwrap().distance_m.unwrap();
        prop_assert!(d(big) <= d(small));
    }
}

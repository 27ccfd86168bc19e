//! Darknet's DIoU worked by hand from darknet `src/box.c` (`box_iou`, `box_c`, `box_diou`,
//! `box_diounms`), on a 200 x 100 (non-square) image.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use lifebuoy_postprocess::{BBox, Candidate, NmsConfig, NmsMethod, nms};

const IMAGE: (f32, f32) = (200.0, 100.0);

fn pair() -> [Candidate; 2] {
    [
        Candidate::new(BBox::new(40.0, 20.0, 120.0, 80.0), 0.9, 0),
        Candidate::new(BBox::new(60.0, 30.0, 140.0, 90.0), 0.8, 0),
    ]
}

/// Pixels: intersection 60 x 50 = 3000, areas 80 x 60 = 4800 each, union 6600:
/// IoU = 0.454545 (the same in relative coordinates: IoU is scale invariant).
///
/// Relative (darknet): A = (0.2, 0.2)-(0.6, 0.8), B = (0.3, 0.3)-(0.7, 0.9); centres (0.4, 0.5)
/// and (0.5, 0.6): d = 0.1^2 + 0.1^2 = 0.02; enclosing box 0.5 x 0.7: c = 0.25 + 0.49 = 0.74;
/// d / c = 0.027027; box_diou = IoU - (d/c)^0.6 = 0.454545 - 0.114572 = 0.339973.
///
/// On pixels: centres (80, 50) and (100, 60): d = 400 + 100 = 500; enclosing 100 x 70:
/// c = 10000 + 4900 = 14900; d / c = 0.033557; IoU - (d/c)^0.6 = 0.454545 - 0.130458 = 0.324088.
///
/// With `beta_nms = 1` (box_diounms): 0.454545 - 0.027027 = 0.427518 (relative).
#[test]
fn hand_worked_values() {
    let [a, b] = pair();
    let (ra, rb) = (
        a.bbox.to_relative(IMAGE.0, IMAGE.1),
        b.bbox.to_relative(IMAGE.0, IMAGE.1),
    );
    let near = |x: f32, y: f64| (f64::from(x) - y).abs() < 2e-6;
    assert!(near(a.bbox.iou(&b.bbox), 0.454_545));
    assert!(near(ra.iou(&rb), 0.454_545));
    assert!(
        near(ra.darknet_diou(&rb), 0.339_973),
        "{}",
        ra.darknet_diou(&rb)
    );
    assert!(near(a.bbox.darknet_diou(&b.bbox), 0.324_088));
    assert!(near(ra.darknet_diounms(&rb, 1.0), 0.427_518));
    assert!(near(ra.diou(&rb), 0.427_518));
}

/// So at threshold 0.33 darknet (relative coordinates) suppresses B, while the same formula
/// on pixels would keep it: the caller must pass the image size.
#[test]
fn the_reference_size_decides() {
    let run = |reference_size| {
        let config = NmsConfig {
            method: NmsMethod::DarknetGreedy,
            iou_threshold: 0.33,
            reference_size,
            ..NmsConfig::default()
        };
        nms(&pair(), &config).unwrap().len()
    };
    assert_eq!(run(Some(IMAGE)), 1);
    assert_eq!(run(None), 2);
    // Plain IoU NMS does not care: 0.4545 > 0.45 suppresses either way.
    for reference_size in [Some(IMAGE), None] {
        let config = NmsConfig {
            reference_size,
            ..NmsConfig::default()
        };
        assert_eq!(nms(&pair(), &config).unwrap().len(), 1);
    }
    // And at darknet's 0.45 the DIoU rule keeps both (0.340 <= 0.45) where IoU NMS keeps one.
    let config = NmsConfig::darknet("greedynms", 0.6, IMAGE).unwrap();
    assert_eq!(nms(&pair(), &config).unwrap().len(), 2);
}

//! Darknet's default thresholds, named once for the whole project (AlexeyAB darknet,
//! `src/detector.c`): the detection pipeline, the NMS and the evaluation take their defaults
//! from here, so `lifebuoy` with no options reproduces `darknet detector test` and
//! `darknet detector map`.

/// `darknet detector test -thresh`'s default: a box is kept when objectness x class
/// probability exceeds it (`test_detector`, `thresh = .25`).
pub const DETECTION_THRESHOLD: f32 = 0.25;

/// The overlap threshold of darknet's NMS (`test_detector` and `validate_detector_map`,
/// `nms = .45`).
pub const NMS_THRESHOLD: f32 = 0.45;

/// The detection threshold of `darknet detector map` (`validate_detector_map`,
/// `thresh = .005`): boxes this unlikely still count towards the precision-recall curve.
pub const MAP_THRESHOLD: f32 = 0.005;

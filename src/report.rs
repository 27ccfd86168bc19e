//! The JSON report the `detect` example writes: one object per image.
//!
//! ```json
//! [{"image": "dog.jpg", "width": 768, "height": 576,
//!   "detections": [{"class_id": 16, "class_name": "dog", "confidence": 0.98,
//!                   "bbox": [xmin, ymin, xmax, ymax]}],
//!   "identified": false, "confidence_sum": 0.0, "bearing_deg": null, "distance_m": null}]
//! ```
//!
//! `bbox` is in pixels of the original image; `bearing_deg` and `distance_m` are `null` unless
//! the image is identified as showing a person in the water (Eq. 4).

use serde::{Deserialize, Serialize};

use crate::pipeline::{Detection, FrameReport};

/// One image in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageReport {
    /// The image path as given.
    pub image: String,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Detections after NMS.
    pub detections: Vec<Detection>,
    /// Eq. 4.
    pub identified: bool,
    /// Eq. 4's sum.
    pub confidence_sum: f64,
    /// Eq. 6, degrees, negative = left.
    pub bearing_deg: Option<f64>,
    /// Eq. 10, metres.
    pub distance_m: Option<f64>,
}

impl ImageReport {
    /// The report of one processed image.
    pub fn new(image: impl Into<String>, frame: &FrameReport) -> Self {
        Self {
            image: image.into(),
            width: frame.width,
            height: frame.height,
            detections: frame.detections.clone(),
            identified: frame.identified,
            confidence_sum: frame.confidence_sum,
            bearing_deg: frame.bearing_deg,
            distance_m: frame.distance_m,
        }
    }
}

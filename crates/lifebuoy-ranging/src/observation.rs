//! The per-frame input: one detected box (after NMS) with its class and confidence.

use crate::error::ObservationIssue;

/// An axis-aligned box `[xmin, ymin, xmax, ymax]` in pixels of the frame it was detected in
/// (x to the right, y down, origin at the top-left corner of the frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BoxXyxy {
    /// Left edge, px.
    pub xmin: f64,
    /// Top edge, px.
    pub ymin: f64,
    /// Right edge, px.
    pub xmax: f64,
    /// Bottom edge, px.
    pub ymax: f64,
}

impl BoxXyxy {
    /// A box from its four edges in pixels.
    pub const fn new(xmin: f64, ymin: f64, xmax: f64, ymax: f64) -> Self {
        Self {
            xmin,
            ymin,
            xmax,
            ymax,
        }
    }

    /// Horizontal centre `(xmin + xmax) / 2` in px (§V.B, the input of Eq. 5).
    pub fn centre_x_px(&self) -> f64 {
        (self.xmin + self.xmax) / 2.0
    }

    /// Width `xmax - xmin` in px.
    pub fn width_px(&self) -> f64 {
        self.xmax - self.xmin
    }

    /// Height `ymax - ymin` in px.
    pub fn height_px(&self) -> f64 {
        self.ymax - self.ymin
    }

    /// Diagonal `w = sqrt((xmax - xmin)^2 + (ymax - ymin)^2)` in px (Eq. 8).
    pub fn diagonal_px(&self) -> f64 {
        libm::hypot(self.width_px(), self.height_px())
    }

    /// Checks that all edges are finite and that width and height are positive.
    pub fn check(&self) -> Result<(), ObservationIssue> {
        let edges = [self.xmin, self.ymin, self.xmax, self.ymax];
        if !edges.iter().all(|v| v.is_finite()) {
            Err(ObservationIssue::NonFiniteBox)
        } else if self.width_px() > 0.0 && self.height_px() > 0.0 {
            Ok(())
        } else {
            Err(ObservationIssue::NonPositiveSize)
        }
    }
}

/// One detection of a frame, as the NMS stage hands it over.
///
/// `class_name` is looked up in the [`RealSizeTable`](crate::RealSizeTable); a class that is
/// not in the table (a boat, a buoy class of a COCO model) is *not a body part*: it is
/// reported back but neither counts towards Eq. 4 nor is ranged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartObservation<'a> {
    /// The detector's class name, e.g. `"face"`, `"hand"`, `"person"`.
    pub class_name: &'a str,
    /// The box in pixels of the frame, at the [`Camera`](crate::Camera)'s resolution.
    pub bbox: BoxXyxy,
    /// The detection confidence P in [0, 1] (Eq. 4, and the weight of Eq. 6 and 10).
    pub confidence: f64,
}

impl<'a> PartObservation<'a> {
    /// An observation from a class name, a box and a confidence.
    pub const fn new(class_name: &'a str, bbox: BoxXyxy, confidence: f64) -> Self {
        Self {
            class_name,
            bbox,
            confidence,
        }
    }

    /// Checks the box and that the confidence is a number in [0, 1].
    pub fn check(&self) -> Result<(), ObservationIssue> {
        self.bbox.check()?;
        if (0.0..=1.0).contains(&self.confidence) {
            Ok(())
        } else {
            Err(ObservationIssue::InvalidConfidence)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonal_is_eq_8() {
        // A 3-4-5 triangle scaled by 40: 120 x 160 px has a 200 px diagonal.
        let b = BoxXyxy::new(100.0, 50.0, 220.0, 210.0);
        assert_eq!(b.diagonal_px(), 200.0);
        assert_eq!(b.centre_x_px(), 160.0);
    }

    #[test]
    fn bad_boxes_are_named() {
        let nan = BoxXyxy::new(f64::NAN, 0.0, 1.0, 1.0);
        assert_eq!(nan.check(), Err(ObservationIssue::NonFiniteBox));
        let zero_width = BoxXyxy::new(5.0, 0.0, 5.0, 10.0);
        assert_eq!(zero_width.check(), Err(ObservationIssue::NonPositiveSize));
        let negative_height = BoxXyxy::new(0.0, 10.0, 5.0, 0.0);
        assert_eq!(
            negative_height.check(),
            Err(ObservationIssue::NonPositiveSize)
        );
    }

    #[test]
    fn confidence_must_be_a_probability() {
        let b = BoxXyxy::new(0.0, 0.0, 1.0, 1.0);
        for confidence in [f64::NAN, -0.1, 1.5] {
            let o = PartObservation::new("face", b, confidence);
            assert_eq!(
                o.check(),
                Err(ObservationIssue::InvalidConfidence),
                "{confidence}"
            );
        }
        assert_eq!(PartObservation::new("face", b, 0.0).check(), Ok(()));
    }
}

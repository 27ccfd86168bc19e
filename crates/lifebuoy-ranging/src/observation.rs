//! The per-frame input: one detected box (after NMS) with its class and confidence.

use crate::error::ObservationIssue;
use lifebuoy_postprocess::BBox;

/// Checks a box for ranging: all edges finite and a positive width and height (a zero-size box
/// has no Eq. 8 diagonal to range from).
pub(crate) fn check_box(bbox: &BBox<f64>) -> Result<(), ObservationIssue> {
    let edges = [bbox.xmin, bbox.ymin, bbox.xmax, bbox.ymax];
    if !edges.iter().all(|v| v.is_finite()) {
        Err(ObservationIssue::NonFiniteBox)
    } else if bbox.width() > 0.0 && bbox.height() > 0.0 {
        Ok(())
    } else {
        Err(ObservationIssue::NonPositiveSize)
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
    /// The box in pixels of the frame (`x` right, `y` down, origin top-left), at the
    /// [`Camera`](crate::Camera)'s resolution. Its centre `x` is Eq. 5's input and its
    /// [`diagonal`](BBox::diagonal) Eq. 8's `w`.
    pub bbox: BBox<f64>,
    /// The detection confidence P in [0, 1] (Eq. 4, and the weight of Eq. 6 and 10).
    pub confidence: f64,
}

impl<'a> PartObservation<'a> {
    /// An observation from a class name, a box and a confidence.
    pub const fn new(class_name: &'a str, bbox: BBox<f64>, confidence: f64) -> Self {
        Self {
            class_name,
            bbox,
            confidence,
        }
    }

    /// Checks the box and that the confidence is a number in [0, 1].
    pub fn check(&self) -> Result<(), ObservationIssue> {
        check_box(&self.bbox)?;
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
        let b = BBox::new(100.0, 50.0, 220.0, 210.0);
        assert_eq!(b.diagonal(), 200.0_f64);
        assert_eq!(b.center().0, 160.0);
    }

    #[test]
    fn bad_boxes_are_named() {
        let nan = BBox::new(f64::NAN, 0.0, 1.0, 1.0);
        assert_eq!(check_box(&nan), Err(ObservationIssue::NonFiniteBox));
        let zero_width = BBox::new(5.0, 0.0, 5.0, 10.0);
        assert_eq!(
            check_box(&zero_width),
            Err(ObservationIssue::NonPositiveSize)
        );
        let negative_height = BBox::new(0.0, 10.0, 5.0, 0.0);
        assert_eq!(
            check_box(&negative_height),
            Err(ObservationIssue::NonPositiveSize)
        );
    }

    #[test]
    fn confidence_must_be_a_probability() {
        let b = BBox::new(0.0, 0.0, 1.0, 1.0);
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

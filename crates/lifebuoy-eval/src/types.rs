//! The evaluation's inputs: per image, ground truths and scored predictions in pixels.

use crate::error::{EvalError, Result};
use lifebuoy_postprocess::BBox;

/// A labelled object: class, box and the Pascal VOC `difficult` flag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Class index (line of the `.names` file, 0-based).
    pub class_id: usize,
    /// The box in pixels, continuous coordinates (see [`crate::labels`]).
    pub bbox: BBox<f64>,
    /// VOC `difficult`: neither needed (no false negative when missed) nor penalised (a
    /// detection matching it is neither TP nor FP), as in the VOC devkit.
    pub difficult: bool,
}

impl GroundTruth {
    /// A non-difficult ground truth; `bbox` is a [`BBox`] or `[xmin, ymin, xmax, ymax]`.
    pub fn new(class_id: usize, bbox: impl Into<BBox<f64>>) -> Self {
        Self {
            class_id,
            bbox: bbox.into(),
            difficult: false,
        }
    }
}

/// A detection to evaluate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Class index.
    pub class_id: usize,
    /// Confidence, higher is surer (any finite scale).
    pub confidence: f64,
    /// The box in pixels (a detector's `BBox<f32>` converts with `.into()`).
    pub bbox: BBox<f64>,
}

impl Prediction {
    /// A prediction; `bbox` is a [`BBox`] (`f32` from a detector, or `f64`) or
    /// `[xmin, ymin, xmax, ymax]`.
    pub fn new(class_id: usize, confidence: f64, bbox: impl Into<BBox<f64>>) -> Self {
        Self {
            class_id,
            confidence,
            bbox: bbox.into(),
        }
    }
}

/// One image of an evaluation set. The order of the images in a slice is the tie-break order
/// of equal confidences (as pycocotools' sorted image ids), and within an image the order of
/// [`EvalImage::predictions`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvalImage {
    /// Labelled objects.
    pub ground_truths: Vec<GroundTruth>,
    /// Detections (for AP: at a low threshold, as darknet's `detector map` uses 0.005).
    pub predictions: Vec<Prediction>,
}

fn check_box(bbox: &BBox<f64>, what: &str, image: usize, index: usize) -> Result<()> {
    bbox.validate().map_err(|defect| {
        EvalError::InvalidInput(format!(
            "image {image} {what} {index}: box {bbox}: {defect}"
        ))
    })
}

/// Checks that every box is finite and not inverted and every confidence finite.
pub fn validate(images: &[EvalImage]) -> Result<()> {
    for (i, image) in images.iter().enumerate() {
        for (j, g) in image.ground_truths.iter().enumerate() {
            check_box(&g.bbox, "ground truth", i, j)?;
        }
        for (j, p) in image.predictions.iter().enumerate() {
            check_box(&p.bbox, "prediction", i, j)?;
            if !p.confidence.is_finite() {
                return Err(EvalError::InvalidInput(format!(
                    "image {i} prediction {j}: non-finite confidence {}",
                    p.confidence
                )));
            }
        }
    }
    Ok(())
}

/// Checks an IoU threshold in `(0, 1]`.
pub(crate) fn check_iou_threshold(iou: f64) -> Result<()> {
    if iou.is_finite() && iou > 0.0 && iou <= 1.0 {
        Ok(())
    } else {
        Err(EvalError::InvalidInput(format!(
            "IoU threshold {iou} must be in (0, 1]"
        )))
    }
}

/// The class ids that occur in ground truths or predictions, ascending.
pub fn class_ids(images: &[EvalImage]) -> Vec<usize> {
    let mut ids: Vec<usize> = images
        .iter()
        .flat_map(|im| {
            im.ground_truths
                .iter()
                .map(|g| g.class_id)
                .chain(im.predictions.iter().map(|p| p.class_id))
        })
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_known_boxes() {
        // The one IoU (lifebuoy-postprocess) in the continuous coordinates evaluation uses.
        let a = BBox::<f64>::new(0.0, 0.0, 10.0, 10.0);
        assert_eq!(a.iou(&a), 1.0);
        // Half overlap: 50 / (100 + 100 - 50).
        assert!((a.iou(&BBox::new(5.0, 0.0, 15.0, 10.0)) - 50.0 / 150.0).abs() < 1e-15);
        assert_eq!(a.iou(&BBox::new(10.0, 0.0, 20.0, 10.0)), 0.0);
        let point = BBox::new(1.0, 1.0, 1.0, 1.0);
        assert_eq!(point.iou(&point), 0.0);
    }

    #[test]
    fn validate_rejects_nan_and_inverted() {
        let mut im = EvalImage::default();
        im.predictions
            .push(Prediction::new(0, f64::NAN, BBox::new(0.0, 0.0, 1.0, 1.0)));
        assert!(matches!(validate(&[im]), Err(EvalError::InvalidInput(_))));
        let mut im = EvalImage::default();
        im.ground_truths
            .push(GroundTruth::new(0, BBox::new(2.0, 0.0, 1.0, 1.0)));
        assert!(validate(&[im]).is_err());
        assert!(check_iou_threshold(0.0).is_err());
        assert!(check_iou_threshold(0.5).is_ok());
    }

    #[test]
    fn class_ids_are_sorted_and_unique() {
        let im = EvalImage {
            ground_truths: vec![GroundTruth::new(3, [0.0; 4]), GroundTruth::new(1, [0.0; 4])],
            predictions: vec![Prediction::new(3, 0.5, [0.0; 4])],
        };
        assert_eq!(class_ids(&[im]), vec![1, 3]);
    }
}

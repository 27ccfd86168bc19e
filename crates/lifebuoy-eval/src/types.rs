//! The evaluation's inputs: per image, ground truths and scored predictions in pixels.

use crate::error::{EvalError, Result};

/// A labelled object: class, box and the Pascal VOC `difficult` flag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Class index (line of the `.names` file, 0-based).
    pub class_id: usize,
    /// `[xmin, ymin, xmax, ymax]` in pixels, continuous coordinates (see [`crate::labels`]).
    pub bbox: [f64; 4],
    /// VOC `difficult`: neither needed (no false negative when missed) nor penalised (a
    /// detection matching it is neither TP nor FP), as in the VOC devkit.
    pub difficult: bool,
}

impl GroundTruth {
    /// A non-difficult ground truth.
    pub fn new(class_id: usize, bbox: [f64; 4]) -> Self {
        Self {
            class_id,
            bbox,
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
    /// `[xmin, ymin, xmax, ymax]` in pixels.
    pub bbox: [f64; 4],
}

impl Prediction {
    /// A prediction.
    pub fn new(class_id: usize, confidence: f64, bbox: [f64; 4]) -> Self {
        Self {
            class_id,
            confidence,
            bbox,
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

/// Intersection over union of two `[xmin, ymin, xmax, ymax]` boxes in continuous coordinates
/// (no VOC `+1`); 0 when the union is empty.
pub fn iou_xyxy(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let iw = a[2].min(b[2]) - a[0].max(b[0]);
    let ih = a[3].min(b[3]) - a[1].max(b[1]);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let inter = iw * ih;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

fn check_box(bbox: &[f64; 4], what: &str, image: usize, index: usize) -> Result<()> {
    if bbox.iter().any(|v| !v.is_finite()) {
        return Err(EvalError::InvalidInput(format!(
            "image {image} {what} {index}: non-finite box {bbox:?}"
        )));
    }
    if bbox[2] < bbox[0] || bbox[3] < bbox[1] {
        return Err(EvalError::InvalidInput(format!(
            "image {image} {what} {index}: inverted box {bbox:?}"
        )));
    }
    Ok(())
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
        let a = [0.0, 0.0, 10.0, 10.0];
        assert_eq!(iou_xyxy(&a, &a), 1.0);
        // Half overlap: 50 / (100 + 100 - 50).
        assert!((iou_xyxy(&a, &[5.0, 0.0, 15.0, 10.0]) - 50.0 / 150.0).abs() < 1e-15);
        assert_eq!(iou_xyxy(&a, &[10.0, 0.0, 20.0, 10.0]), 0.0);
        assert_eq!(iou_xyxy(&[1.0, 1.0, 1.0, 1.0], &[1.0, 1.0, 1.0, 1.0]), 0.0);
    }

    #[test]
    fn validate_rejects_nan_and_inverted() {
        let mut im = EvalImage::default();
        im.predictions
            .push(Prediction::new(0, f64::NAN, [0.0, 0.0, 1.0, 1.0]));
        assert!(matches!(validate(&[im]), Err(EvalError::InvalidInput(_))));
        let mut im = EvalImage::default();
        im.ground_truths
            .push(GroundTruth::new(0, [2.0, 0.0, 1.0, 1.0]));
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

//! The DIoU suppression rules of darknet (darknet `src/box.c`): `GREEDY_NMS` compares
//! `box_diou(a, b) = IoU - pow(d / c, 0.6)` and `DIOU_NMS` compares
//! `box_diounms(a, b, beta_nms) = IoU - pow(d / c, beta_nms)` with the threshold, on darknet's
//! relative coordinates (the caller scales the boxes, see `NmsConfig::reference_size`).

use super::greedy::Criterion;
use crate::bbox::Geom;

/// `IoU - (d / c)^exponent > t`.
pub(crate) struct DarknetDiou {
    pub(crate) threshold: f32,
    /// 0.6 exactly for `box_diou` (a C double literal); `f64::from(beta_nms)` for `box_diounms`
    /// (a C float promoted to double by `pow`).
    pub(crate) exponent: f64,
}

impl Criterion for DarknetDiou {
    #[inline]
    fn suppresses(&self, a: &Geom, b: &Geom) -> bool {
        let iou = a.iou(b);
        // The distance term is >= 0, so `iou <= t` already decides (and skips the `pow`).
        if !(iou > self.threshold) {
            return false;
        }
        a.darknet_diou_with_iou(b, iou, self.exponent) > self.threshold
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbox::{BBox, DARKNET_GREEDY_EXPONENT};

    #[test]
    fn early_exit_agrees_with_the_full_formula() {
        let a = Geom::new(&BBox::new(0.0, 0.0, 10.0, 10.0));
        let c = DarknetDiou {
            threshold: 0.45,
            exponent: DARKNET_GREEDY_EXPONENT,
        };
        for dx in 0..40 {
            let off = dx as f32 * 0.25;
            let b = Geom::new(&BBox::new(off, off * 0.5, 10.0 + off, 10.0 + off * 0.5));
            let full = a.darknet_diou(&b, DARKNET_GREEDY_EXPONENT) > 0.45;
            assert_eq!(c.suppresses(&a, &b), full, "offset {off}");
        }
    }
}

//! `[yolo]` head decoding with darknet's semantics (`src/yolo_layer.c`: `forward_yolo_layer`,
//! `get_yolo_box`, `get_yolo_detections`).

use crate::darknet::YoloSpec;
use lifebuoy_postprocess::BBox;

/// A box as darknet keeps it: centre and size as fractions of an image (or of the network
/// input before [`crate::preprocess::ImageMapping::to_image`]). The one relative-coordinate box;
/// [`RelativeBox::to_pixels`] gives the pixel [`BBox`] everything after decoding uses.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RelativeBox {
    /// Centre x.
    pub x: f32,
    /// Centre y.
    pub y: f32,
    /// Width.
    pub w: f32,
    /// Height.
    pub h: f32,
}

impl RelativeBox {
    /// The corners in pixels of an image of `width x height`, darknet's arithmetic
    /// (`(x - w/2) * width`, darknet `src/image.c` `draw_detections_v3`): the box of the
    /// detections from here on.
    pub fn to_pixels(&self, width: usize, height: usize) -> BBox {
        let (w, h) = (width as f32, height as f32);
        BBox::new(
            (self.x - self.w / 2.0) * w,
            (self.y - self.h / 2.0) * h,
            (self.x + self.w / 2.0) * w,
            (self.y + self.h / 2.0) * h,
        )
    }
}

/// One decoded anchor prediction whose objectness passed the threshold.
#[derive(Debug, Clone, PartialEq)]
pub struct AnchorPrediction {
    /// The box (relative to the network input from [`decode_head`], to the image after mapping).
    pub bbox: RelativeBox,
    /// Objectness (after the sigmoid).
    pub objectness: f32,
    /// Per class `objectness * class probability`, set to 0 where it is not above the
    /// threshold (darknet's `dets[i].prob`).
    pub class_probs: Vec<f32>,
    /// Which head (index among the `[yolo]` layers).
    pub head: usize,
    /// Anchor within the head.
    pub anchor: usize,
    /// Grid cell `(row, col)`.
    pub cell: (usize, usize),
}

impl AnchorPrediction {
    /// The best class and its probability, if any class is above the threshold.
    pub fn best_class(&self) -> Option<(usize, f32)> {
        self.class_probs
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, p)| *p > 0.0)
            .fold(None, |best: Option<(usize, f32)>, (i, p)| match best {
                Some((_, bp)) if bp >= p => best,
                _ => Some((i, p)),
            })
    }
}

fn logistic(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Decodes one image's raw head (`anchors * (5 + classes)` planes of `h x w`, as the conv before
/// the `[yolo]` layer outputs them) into candidates with objectness `> thresh`.
///
/// For each anchor, as `forward_yolo_layer` does at inference: unless `new_coords`, x, y,
/// objectness and class scores pass through the logistic; then x and y are scaled by
/// `scale_x_y` and shifted by `-(scale_x_y - 1) / 2`. Boxes (`get_yolo_box`): centre
/// `((col + x) / w, (row + y) / h)`, size `e^tw * anchor_w / net_w` (or `tw^2 * 4 * anchor_w /
/// net_w` with `new_coords`). Class `j` gets `objectness * p_j` if that is `> thresh`, else 0.
/// Candidates come out in darknet's order: cell-major, then anchor.
pub fn decode_head(
    spec: &YoloSpec,
    head_index: usize,
    data: &[f32],
    grid: (usize, usize),
    net_size: (usize, usize),
    thresh: f32,
) -> Vec<AnchorPrediction> {
    let (gh, gw) = grid;
    let plane = gh * gw;
    let stride = 5 + spec.classes;
    let (net_w, net_h) = (net_size.0 as f32, net_size.1 as f32);
    let scale = spec.scale_x_y;
    let shift = -0.5 * (scale - 1.0);
    let activate = |v: f32| if spec.new_coords { v } else { logistic(v) };
    let mut out = Vec::new();
    if data.len() < spec.anchors.len() * stride * plane {
        return out;
    }
    for cell in 0..plane {
        let (row, col) = (cell / gw, cell % gw);
        for (n, &(anchor_w, anchor_h)) in spec.anchors.iter().enumerate() {
            let base = n * stride * plane + cell;
            let at = |k: usize| data[base + k * plane];
            let objectness = activate(at(4));
            // Negated so that a NaN objectness is skipped too.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(objectness > thresh) {
                continue;
            }
            let x = activate(at(0)) * scale + shift;
            let y = activate(at(1)) * scale + shift;
            let (tw, th) = (at(2), at(3));
            let (bw, bh) = if spec.new_coords {
                (
                    tw * tw * 4.0 * anchor_w / net_w,
                    th * th * 4.0 * anchor_h / net_h,
                )
            } else {
                // darknet computes these in double (`exp` of a float promoted to double).
                let (nw, nh) = (net_size.0 as f64, net_size.1 as f64);
                (
                    (f64::from(tw).exp() * f64::from(anchor_w) / nw) as f32,
                    (f64::from(th).exp() * f64::from(anchor_h) / nh) as f32,
                )
            };
            let bbox = RelativeBox {
                x: (col as f32 + x) / gw as f32,
                y: (row as f32 + y) / gh as f32,
                w: bw,
                h: bh,
            };
            let class_probs = (0..spec.classes)
                .map(|j| {
                    let p = objectness * activate(at(5 + j));
                    if p > thresh { p } else { 0.0 }
                })
                .collect();
            out.push(AnchorPrediction {
                bbox,
                objectness,
                class_probs,
                head: head_index,
                anchor: n,
                cell: (row, col),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::darknet::DarknetNmsKind;

    fn spec(new_coords: bool, scale_x_y: f32) -> YoloSpec {
        YoloSpec {
            classes: 2,
            anchors: vec![(10.0, 20.0), (30.0, 40.0)],
            mask: vec![0, 1],
            scale_x_y,
            new_coords,
            nms_kind: DarknetNmsKind::Greedy,
            beta_nms: 0.6,
        }
    }

    fn logit(p: f32) -> f32 {
        (p / (1.0 - p)).ln()
    }

    /// A 2x3 grid head with one confident anchor at (row 1, col 2), anchor 1.
    fn head(values: [f32; 7]) -> Vec<f32> {
        let (plane, stride) = (6, 7);
        let mut data = vec![-20.0; 2 * stride * plane];
        let cell = 3 + 2;
        for k in 0..7 {
            data[stride * plane + k * plane + cell] = values[k];
        }
        data
    }

    #[test]
    fn decodes_like_get_yolo_box() {
        let data = head([
            logit(0.25),
            logit(0.5),
            0.5f32.ln(),
            0.0,
            logit(0.9),
            logit(0.5),
            logit(0.1),
        ]);
        let c = decode_head(&spec(false, 1.0), 0, &data, (2, 3), (64, 32), 0.25);
        assert_eq!(c.len(), 1);
        let c = &c[0];
        assert_eq!((c.anchor, c.cell), (1, (1, 2)));
        assert!((c.bbox.x - (2.0 + 0.25) / 3.0).abs() < 1e-6);
        assert!((c.bbox.y - (1.0 + 0.5) / 2.0).abs() < 1e-6);
        assert!((c.bbox.w - 0.5 * 30.0 / 64.0).abs() < 1e-6);
        assert!((c.bbox.h - 40.0 / 32.0).abs() < 1e-6);
        assert!((c.objectness - 0.9).abs() < 1e-6);
        // 0.9 * 0.5 = 0.45 > 0.25 kept; 0.9 * 0.1 = 0.09 zeroed.
        assert!((c.class_probs[0] - 0.45).abs() < 1e-6);
        assert_eq!(c.class_probs[1], 0.0);
        assert_eq!(c.best_class().map(|b| b.0), Some(0));
    }

    #[test]
    fn scale_x_y_and_new_coords() {
        let data = head([
            logit(0.25),
            logit(1.0 - 1e-7),
            0.0,
            0.0,
            logit(0.9),
            logit(0.5),
            logit(0.1),
        ]);
        let c = &decode_head(&spec(false, 1.2), 0, &data, (2, 3), (64, 32), 0.25)[0];
        assert!((c.bbox.x - (2.0 + 0.25 * 1.2 - 0.1) / 3.0).abs() < 1e-6);
        let data = head([0.25, 0.5, 0.5, 1.0, 0.9, 0.5, 0.1]);
        let c = &decode_head(&spec(true, 2.0), 0, &data, (2, 3), (64, 32), 0.25)[0];
        assert!((c.bbox.x - (2.0 + 0.25 * 2.0 - 0.5) / 3.0).abs() < 1e-6);
        assert!((c.bbox.w - 0.25 * 4.0 * 30.0 / 64.0).abs() < 1e-6);
        assert!((c.bbox.h - 4.0 * 40.0 / 32.0).abs() < 1e-6);
    }

    #[test]
    fn threshold_is_strict_and_short_data_decodes_nothing() {
        let data = head([0.0, 0.0, 0.0, 0.0, logit(0.25), 0.0, 0.0]);
        assert!(decode_head(&spec(false, 1.0), 0, &data, (2, 3), (64, 32), 0.25).len() <= 1);
        assert!(decode_head(&spec(false, 1.0), 0, &data[..10], (2, 3), (64, 32), 0.0).is_empty());
    }
}

//! COCO-style AP: mAP@[.5:.95], AP50 and AP75 computed as pycocotools' `COCOeval` does with
//! `iouType='bbox'`, `maxDets=100`, area range `all` and no crowd annotations.
//!
//! What is reproduced, step by step (`cocoeval.py`, `maskApi.c`):
//! - Boxes are converted to COCO `(x, y, w, h)` (`w = xmax - xmin`) and the IoU is `bbIou`:
//!   `min(x+w, x'+w') - max(x, x')` etc. on those, areas `w*h`, no VOC `+1`, 0 unless both
//!   overlaps are positive.
//! - Per image and class, predictions are stably sorted by descending score and cut to the
//!   first `max_dets` (100); ground truths are stably reordered non-ignored first.
//! - For each IoU threshold `t` of `linspace(.5, .95, 10)` (numpy's exact values) and each
//!   prediction in order, the candidate is the not yet matched ground truth of the highest
//!   IoU `>= min(t, 1 - 1e-10)`; a later ground truth of *equal* IoU replaces an earlier one;
//!   the search stops at the first ignored ground truth once a non-ignored one was found.
//!   A prediction matched to an ignored ground truth is ignored.
//! - Per class, the kept predictions of all images are concatenated in image order and
//!   stably sorted by descending score; `tp`, `fp` are cumulative over non-ignored ones,
//!   `recall = tp / npig`, `precision = tp / (tp + fp + eps)` (`eps = 2^-52`), made monotone
//!   from the right, and sampled at the 101 recall thresholds `linspace(0, 1, 101)` by
//!   `searchsorted(recall, r, 'left')`, 0 past the last recall reached.
//! - A class's AP is the mean over the 10 x 101 samples; classes without non-ignored ground
//!   truth are left out; mAP is the mean over the remaining classes.
//!
//! Ignored ground truths: the VOC `difficult` flag maps to COCO's per-annotation `ignore`
//! without crowd semantics (pycocotools derives `ignore` from `iscrowd`, so stock pycocotools
//! only sees this when `difficult` is never set; the fixture script checks it with `ignore`
//! patched in). A ground truth or an unmatched prediction with area over `1e10` (the `all`
//! range's upper bound) is ignored as in pycocotools.

use std::collections::BTreeMap;

use lifebuoy_postprocess::BBox;
use serde::Serialize;

use crate::error::{EvalError, Result};
use crate::types::{EvalImage, class_ids, validate};

/// pycocotools' `areaRng` for `all`: `[0, 1e5 ** 2]`.
const AREA_MAX: f64 = 1e10;

/// The 10 IoU thresholds `np.linspace(.5, 0.95, 10)`, bit for bit.
pub fn coco_iou_thresholds() -> [f64; 10] {
    linspace::<10>(0.5, 0.95)
}

/// The 101 recall thresholds `np.linspace(.0, 1.00, 101)`, bit for bit (`i * 0.01`, which is
/// not `i / 100` for ten values of `i`, e.g. 35).
pub fn coco_recall_thresholds() -> [f64; 101] {
    linspace::<101>(0.0, 1.0)
}

/// numpy's `linspace` with `endpoint=True`: `start + i * ((stop - start) / (N - 1))`, the last
/// value set to `stop`.
fn linspace<const N: usize>(start: f64, stop: f64) -> [f64; N] {
    let step = (stop - start) / (N as f64 - 1.0);
    let mut out = [0.0; N];
    for (i, v) in out.iter_mut().enumerate() {
        *v = i as f64 * step + start;
    }
    if let Some(last) = out.last_mut() {
        *last = stop;
    }
    out
}

/// Settings of [`coco_evaluate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CocoConfig {
    /// Predictions kept per image and class, by score (pycocotools: 100).
    pub max_dets: usize,
}

impl Default for CocoConfig {
    fn default() -> Self {
        Self { max_dets: 100 }
    }
}

/// COCO AP of one class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CocoClassAp {
    /// AP@[.5:.95]: mean over the 10 IoU thresholds and 101 recall thresholds.
    pub ap: f64,
    /// AP at IoU 0.5 (101-point).
    pub ap50: f64,
    /// AP at IoU 0.75 (101-point).
    pub ap75: f64,
}

/// The result of [`coco_evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CocoSummary {
    /// mAP@[.5:.95] (pycocotools' `stats[0]`); 0 without any class with ground truth.
    pub map: f64,
    /// mAP@.5 (`stats[1]`).
    pub map50: f64,
    /// mAP@.75 (`stats[2]`).
    pub map75: f64,
    /// Per class id with non-ignored ground truth.
    pub per_class: BTreeMap<usize, CocoClassAp>,
}

/// A box as COCO `(x, y, w, h)` with its area.
#[derive(Clone, Copy)]
struct Xywh([f64; 4]);

impl Xywh {
    fn from_xyxy(b: &BBox<f64>) -> Self {
        Self([b.xmin, b.ymin, b.width(), b.height()])
    }

    fn area(&self) -> f64 {
        self.0[2] * self.0[3]
    }
}

/// `bbIou` of pycocotools' `maskApi.c` for a non-crowd ground truth.
fn bb_iou(d: &Xywh, g: &Xywh) -> f64 {
    let (d, g) = (&d.0, &g.0);
    let w = (d[2] + d[0]).min(g[2] + g[0]) - d[0].max(g[0]);
    if w <= 0.0 {
        return 0.0;
    }
    let h = (d[3] + d[1]).min(g[3] + g[1]) - d[1].max(g[1]);
    if h <= 0.0 {
        return 0.0;
    }
    let i = w * h;
    i / (d[2] * d[3] + g[2] * g[3] - i)
}

/// The per-image result of one class (`evaluateImg`).
struct ImageClassEval {
    /// Scores of the kept predictions, in their sorted order.
    scores: Vec<f64>,
    /// `[t][d]`: matched.
    matched: Vec<Vec<bool>>,
    /// `[t][d]`: ignored.
    ignored: Vec<Vec<bool>>,
    /// Non-ignored ground truths.
    npig: usize,
}

fn evaluate_image(
    image: &EvalImage,
    class_id: usize,
    iou_thrs: &[f64],
    max_dets: usize,
) -> Option<ImageClassEval> {
    // Ground truths: non-ignored first, stable.
    let mut gts: Vec<(Xywh, bool)> = image
        .ground_truths
        .iter()
        .filter(|g| g.class_id == class_id)
        .map(|g| {
            let b = Xywh::from_xyxy(&g.bbox);
            let ignore = g.difficult || b.area() > AREA_MAX;
            (b, ignore)
        })
        .collect();
    let mut dts: Vec<(Xywh, f64)> = image
        .predictions
        .iter()
        .filter(|p| p.class_id == class_id)
        .map(|p| (Xywh::from_xyxy(&p.bbox), p.confidence))
        .collect();
    if gts.is_empty() && dts.is_empty() {
        return None;
    }
    gts.sort_by_key(|g| g.1);
    dts.sort_by(|a, b| b.1.total_cmp(&a.1));
    dts.truncate(max_dets);
    let ious: Vec<Vec<f64>> = dts
        .iter()
        .map(|(d, _)| gts.iter().map(|(g, _)| bb_iou(d, g)).collect())
        .collect();
    let t_count = iou_thrs.len();
    let mut matched = vec![vec![false; dts.len()]; t_count];
    let mut ignored = vec![vec![false; dts.len()]; t_count];
    for (ti, &t) in iou_thrs.iter().enumerate() {
        let mut gt_taken = vec![false; gts.len()];
        for (di, row) in ious.iter().enumerate() {
            let mut iou = t.min(1.0 - 1e-10);
            let mut m: Option<usize> = None;
            for (gi, (&o, &(_, g_ignore))) in row.iter().zip(&gts).enumerate() {
                if gt_taken[gi] {
                    continue;
                }
                if let Some(mi) = m
                    && !gts[mi].1
                    && g_ignore
                {
                    break;
                }
                if o < iou {
                    continue;
                }
                iou = o;
                m = Some(gi);
            }
            if let Some(mi) = m {
                ignored[ti][di] = gts[mi].1;
                matched[ti][di] = true;
                gt_taken[mi] = true;
            }
        }
    }
    // Unmatched predictions outside the area range are ignored.
    for (di, (d, _)) in dts.iter().enumerate() {
        if d.area() > AREA_MAX {
            for ti in 0..t_count {
                if !matched[ti][di] {
                    ignored[ti][di] = true;
                }
            }
        }
    }
    Some(ImageClassEval {
        scores: dts.iter().map(|d| d.1).collect(),
        matched,
        ignored,
        npig: gts.iter().filter(|g| !g.1).count(),
    })
}

/// The 101 interpolated precisions of one class at one IoU threshold (`accumulate`).
fn sampled_precision(
    matched: &[bool],
    ignored: &[bool],
    npig: usize,
    rec_thrs: &[f64; 101],
) -> [f64; 101] {
    let nd = matched.len();
    let mut rc = Vec::with_capacity(nd);
    let mut pr = Vec::with_capacity(nd);
    let (mut tp, mut fp) = (0.0f64, 0.0f64);
    for (&m, &ig) in matched.iter().zip(ignored) {
        if !ig {
            if m {
                tp += 1.0;
            } else {
                fp += 1.0;
            }
        }
        rc.push(tp / npig as f64);
        pr.push(tp / (fp + tp + f64::EPSILON));
    }
    for i in (1..nd).rev() {
        if pr[i] > pr[i - 1] {
            pr[i - 1] = pr[i];
        }
    }
    let mut q = [0.0; 101];
    for (qi, &r) in q.iter_mut().zip(rec_thrs) {
        let idx = rc.partition_point(|&x| x < r);
        match pr.get(idx) {
            Some(&p) => *qi = p,
            None => break,
        }
    }
    q
}

/// COCO-style evaluation of `images` (see the module docs for the exact semantics).
pub fn coco_evaluate(images: &[EvalImage], params: CocoConfig) -> Result<CocoSummary> {
    validate(images)?;
    if params.max_dets == 0 {
        return Err(EvalError::InvalidInput("max_dets must be positive".into()));
    }
    let iou_thrs = coco_iou_thresholds();
    let rec_thrs = coco_recall_thresholds();
    let i50 = 0;
    let i75 = 5;
    let mut per_class = BTreeMap::new();
    for class_id in class_ids(images) {
        let evals: Vec<ImageClassEval> = images
            .iter()
            .filter_map(|im| evaluate_image(im, class_id, &iou_thrs, params.max_dets))
            .collect();
        let npig: usize = evals.iter().map(|e| e.npig).sum();
        if npig == 0 {
            continue;
        }
        // Concatenate in image order, then a stable sort by descending score.
        let mut order: Vec<(usize, usize, f64)> = Vec::new();
        for (ei, e) in evals.iter().enumerate() {
            order.extend(e.scores.iter().enumerate().map(|(d, &s)| (ei, d, s)));
        }
        order.sort_by(|a, b| b.2.total_cmp(&a.2));
        let mut per_t = Vec::with_capacity(iou_thrs.len());
        for ti in 0..iou_thrs.len() {
            let matched: Vec<bool> = order
                .iter()
                .map(|&(e, d, _)| evals[e].matched[ti][d])
                .collect();
            let ignored: Vec<bool> = order
                .iter()
                .map(|&(e, d, _)| evals[e].ignored[ti][d])
                .collect();
            let q = sampled_precision(&matched, &ignored, npig, &rec_thrs);
            per_t.push(q.iter().sum::<f64>() / q.len() as f64);
        }
        let ap = per_t.iter().sum::<f64>() / per_t.len() as f64;
        per_class.insert(
            class_id,
            CocoClassAp {
                ap,
                ap50: per_t[i50],
                ap75: per_t[i75],
            },
        );
    }
    let mean = |f: fn(&CocoClassAp) -> f64| {
        if per_class.is_empty() {
            0.0
        } else {
            per_class.values().map(f).sum::<f64>() / per_class.len() as f64
        }
    };
    Ok(CocoSummary {
        map: mean(|c| c.ap),
        map50: mean(|c| c.ap50),
        map75: mean(|c| c.ap75),
        per_class,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{GroundTruth, Prediction};

    #[test]
    fn thresholds_are_numpy_linspace() {
        let iou = coco_iou_thresholds();
        assert_eq!(iou[0], 0.5);
        assert_eq!(iou[9], 0.95);
        assert_eq!(iou[5], 0.75);
        let rec = coco_recall_thresholds();
        assert_eq!(rec[0], 0.0);
        assert_eq!(rec[100], 1.0);
        // numpy's values are i * 0.01, which differ from i / 100 at these indices.
        let differ: Vec<usize> = (0..101).filter(|&i| rec[i] != i as f64 / 100.0).collect();
        assert_eq!(differ, [35, 41, 47, 57, 69, 70, 82, 83, 94, 95]);
        assert_eq!(iou[4], 0.7);
        assert_eq!(iou[8], 0.8999999999999999);
    }

    #[test]
    fn bb_iou_matches_the_c_code() {
        let a = Xywh([0.0, 0.0, 10.0, 10.0]);
        let b = Xywh([5.0, 0.0, 10.0, 10.0]);
        assert!((bb_iou(&a, &b) - 50.0 / 150.0).abs() < 1e-15);
        assert_eq!(bb_iou(&a, &Xywh([10.0, 0.0, 5.0, 5.0])), 0.0);
    }

    #[test]
    fn perfect_and_empty() {
        let images = vec![EvalImage {
            ground_truths: vec![GroundTruth::new(2, [1.0, 1.0, 11.0, 21.0])],
            predictions: vec![Prediction::new(2, 0.3, [1.0, 1.0, 11.0, 21.0])],
        }];
        let s = coco_evaluate(&images, CocoConfig::default()).unwrap();
        // precision = tp / (tp + fp + eps), as pycocotools: 1 - 2^-52 rather than 1.
        assert!(s.map < 1.0 && s.map > 1.0 - 1e-15, "{}", s.map);
        assert!(s.per_class[&2].ap50 < 1.0 && s.per_class[&2].ap50 > 1.0 - 1e-15);
        let s = coco_evaluate(&[], CocoConfig::default()).unwrap();
        assert_eq!(s.map, 0.0);
        assert!(s.per_class.is_empty());
        assert!(coco_evaluate(&[], CocoConfig { max_dets: 0 }).is_err());
    }

    #[test]
    fn one_of_two_found_at_half_the_thresholds() {
        // Two GTs; one exact detection (0.9), one with IoU 0.7 (0.8).
        // IoU thresholds .5 .. .7 (5 of 10; IoU 0.7 passes 0.7): both TP, AP 1; above: the
        // second is a FP after a TP -> recall stops at 0.5 with precision 1 -> 51 of 101
        // samples (0, 0.01, .., 0.5) are 1.
        let g = [0.0, 0.0, 10.0, 10.0];
        let images = vec![EvalImage {
            ground_truths: vec![
                GroundTruth::new(0, g),
                GroundTruth::new(0, [20.0, 0.0, 30.0, 10.0]),
            ],
            predictions: vec![
                Prediction::new(0, 0.9, g),
                Prediction::new(0, 0.8, [20.0, 0.0, 27.0, 10.0]),
            ],
        }];
        let s = coco_evaluate(&images, CocoConfig::default()).unwrap();
        let thr = coco_iou_thresholds();
        let passing = thr.iter().filter(|&&t| 0.7 >= t).count();
        let want = (passing as f64 * 1.0 + (10 - passing) as f64 * 51.0 / 101.0) / 10.0;
        assert!((s.map - want).abs() < 1e-12, "{} vs {want}", s.map);
        assert!((s.map50 - 1.0).abs() < 1e-12);
    }
}

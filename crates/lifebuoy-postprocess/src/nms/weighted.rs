//! The paper's weighted DIoU-NMS (§IV.A): DIoU-NMS decides which boxes survive; each survivor's
//! corners are then replaced by the mean of its cluster, i.e. itself and every box it
//! suppressed (all of which passed the score threshold, the paper's "bounding box whose
//! confidence is greater than the threshold").
//!
//! The suppression decisions use the original boxes, so the kept set is exactly that of
//! `Diou { beta }` (with `beta = 0.6`, of darknet's `greedynms`); only coordinates change. Sums
//! are accumulated in `f64` (no overflow for any valid input) and the mean is clamped to the
//! cluster's hull, so the output box lies within the union of its cluster and keeps
//! `xmin <= xmax`, `ymin <= ymax`.

use alloc::vec::Vec;

use super::Positions;
use super::greedy::Sink;
use crate::bbox::BBox;
use crate::candidate::KeptCandidate;
use crate::config::Weighting;

/// Running sums of one cluster.
#[derive(Clone, Copy, Debug)]
struct Cluster {
    weight: f64,
    sum: [f64; 4],
    hull: BBox,
}

impl Cluster {
    fn new(b: &BBox) -> Self {
        Self {
            weight: 0.0,
            sum: [0.0; 4],
            hull: *b,
        }
    }

    fn add(&mut self, b: &BBox, w: f64) {
        self.weight += w;
        for (s, v) in self.sum.iter_mut().zip([b.xmin, b.ymin, b.xmax, b.ymax]) {
            *s += w * f64::from(v);
        }
        self.hull = self.hull.hull(b);
    }

    fn mean(&self) -> BBox {
        let h = self.hull;
        let m = |s: f64, lo: f32, hi: f32| ((s / self.weight) as f32).clamp(lo, hi);
        let [x0, y0, x1, y1] = self.sum;
        BBox::new(
            m(x0, h.xmin, h.xmax),
            m(y0, h.ymin, h.ymax),
            m(x1, h.xmin, h.xmax),
            m(y1, h.ymin, h.ymax),
        )
    }
}

/// A [`Sink`] that averages each kept box with what it absorbs.
pub(crate) struct WeightedSink<'a> {
    pub(crate) at: Positions<'a>,
    pub(crate) weighting: Weighting,
    pub(crate) out: &'a mut Vec<KeptCandidate>,
    cluster: Option<Cluster>,
}

impl<'a> WeightedSink<'a> {
    pub(crate) fn new(
        at: Positions<'a>,
        weighting: Weighting,
        out: &'a mut Vec<KeptCandidate>,
    ) -> Self {
        Self {
            at,
            weighting,
            out,
            cluster: None,
        }
    }

    fn add(&mut self, pos: usize) {
        let (Some(c), Some(cl)) = (self.at.candidate(pos), self.cluster.as_mut()) else {
            return;
        };
        let w = match self.weighting {
            Weighting::Mean => 1.0,
            // Scores passed `score > score_threshold >= 0`, so the total weight is > 0.
            Weighting::ConfidenceWeighted => f64::from(c.1.score),
        };
        cl.add(&c.1.bbox, w);
    }
}

impl Sink for WeightedSink<'_> {
    fn begin(&mut self, pos: usize) {
        self.cluster = self.at.candidate(pos).map(|(_, c)| Cluster::new(&c.bbox));
        self.add(pos);
    }

    fn absorb(&mut self, _kept: usize, gone: usize) {
        self.add(gone);
    }

    fn end(&mut self, pos: usize) {
        if let (Some(cl), Some((index, c))) = (self.cluster.take(), self.at.candidate(pos)) {
            self.out.push(KeptCandidate {
                bbox: cl.mean(),
                score: c.score,
                class_id: c.class_id,
                index,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_stays_in_hull_and_ordered() {
        let a = BBox::new(1.0, 1.0, 1.0, 1.0);
        let mut c = Cluster::new(&a);
        for _ in 0..7 {
            c.add(&a, 0.1);
        }
        let m = c.mean();
        assert_eq!(m, a);
        let mut c = Cluster::new(&BBox::new(0.0, 0.0, 2.0, 2.0));
        c.add(&BBox::new(0.0, 0.0, 2.0, 2.0), 1.0);
        c.add(&BBox::new(1.0, 1.0, 4.0, 3.0), 1.0);
        assert_eq!(c.mean(), BBox::new(0.5, 0.5, 3.0, 2.5));
        let big = BBox::MAX_ABS_COORD;
        let mut c = Cluster::new(&BBox::new(big, big, big, big));
        for _ in 0..1000 {
            c.add(&BBox::new(big, big, big, big), f64::from(f32::MAX));
        }
        assert_eq!(c.mean(), BBox::new(big, big, big, big));
    }
}

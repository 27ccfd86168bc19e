//! Greedy hard suppression, shared by [`NmsMethod::Greedy`](crate::NmsMethod::Greedy), the DIoU
//! rules and the weighted method: walk the bucket in score order, keep every box not yet
//! suppressed, and suppress the pending boxes it exceeds the criterion with.
//!
//! This is darknet's loop (darknet `src/box.c`, `do_nms_sort` / `diounms_sort`: for `i` in
//! sorted order, skip if `prob == 0`, zero `prob` of every later `j` with `crit(a, b) > thresh`)
//! and torchvision's, with the candidates of each kept box found through the spatial [`Grid`]
//! instead of a scan of all later boxes.

use super::grid::Grid;
use crate::bbox::Geom;

/// A box's fate while a bucket is processed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Fate {
    Pending,
    Kept,
    Gone,
}

/// A suppression rule: does kept box `a` remove later box `b`?
pub(crate) trait Criterion {
    fn suppresses(&self, a: &Geom, b: &Geom) -> bool;

    /// An IoU at or below which the rule never suppresses (0 when it can at any overlap).
    fn min_iou(&self) -> f32;
}

/// `IoU(a, b) > t` (darknet `box_iou`, torchvision `nms`).
pub(crate) struct Iou {
    pub(crate) threshold: f32,
}

impl Criterion for Iou {
    #[inline]
    fn suppresses(&self, a: &Geom, b: &Geom) -> bool {
        a.iou(b) > self.threshold
    }

    fn min_iou(&self) -> f32 {
        self.threshold
    }
}

/// What the engine reports, in order: `begin(kept)`, `absorb(kept, gone)` for each box it
/// suppresses, `end(kept)`.
pub(crate) trait Sink {
    fn begin(&mut self, pos: usize);
    fn absorb(&mut self, kept: usize, gone: usize);
    fn end(&mut self, pos: usize);
}

/// Runs greedy suppression over positions `0..geoms.len()`, which must be in score order.
/// Stops after `limit` kept boxes (their clusters are complete by then).
pub(crate) fn suppress<C: Criterion, S: Sink>(
    geoms: &[Geom],
    grid: &mut Grid,
    fate: &mut [Fate],
    criterion: &C,
    limit: usize,
    sink: &mut S,
) {
    let mut kept = 0usize;
    for (pos, g) in geoms.iter().enumerate() {
        if kept >= limit {
            break;
        }
        match fate.get_mut(pos) {
            Some(f) if *f == Fate::Pending => *f = Fate::Kept,
            _ => continue,
        }
        kept += 1;
        grid.remove(pos);
        sink.begin(pos);
        // The grid only yields pending boxes that overlap; a suppressed one leaves it.
        grid.for_each_overlapping(g, criterion.min_iou(), |p, h| {
            let gone = criterion.suppresses(g, h);
            if gone {
                if let Some(f) = fate.get_mut(p) {
                    *f = Fate::Gone;
                }
                sink.absorb(pos, p);
            }
            gone
        });
        sink.end(pos);
    }
}

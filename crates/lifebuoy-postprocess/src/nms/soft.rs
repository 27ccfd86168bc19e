//! Soft-NMS (Bodla, Singh, Chellappa, Davis: "Soft-NMS - Improving Object Detection With One
//! Line of Code", ICCV 2017): repeatedly pick the box with the highest *current* score, then
//! decay, instead of remove, the remaining boxes that overlap it.
//!
//! Picks come from a max-heap holding one entry per pending box, keyed by a score that is at
//! least its current one: a decay only lowers the current score, and a popped entry whose key
//! is stale is re-inserted at the current score. The first entry popped with an up-to-date key
//! is the true maximum, which is the paper's "re-sort after every pick" in `O(log n)` per
//! surfacing box, with a heap that never outgrows the bucket. Only boxes overlapping the pick are decayed (the factor is exactly 1
//! at `IoU = 0`), found through the [`Grid`]. A box whose score falls to `<= score_threshold` is
//! dropped at once: it could only be picked after every box above the threshold, and decays
//! only lower scores, so it can change nothing (ensemble-boxes keeps decaying such boxes and
//! filters `scores > thresh` at the end: the same result).

use alloc::collections::BinaryHeap;
use core::cmp::Ordering;

use super::greedy::Fate;
use super::grid::Grid;
use crate::bbox::Geom;

/// The decay applied to a remaining box's score, from its IoU with the pick.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Decay {
    /// `1 - IoU` when `IoU > n_t`, else 1.
    Linear { n_t: f32 },
    /// `exp(-IoU^2 / sigma)`.
    Gaussian { sigma: f32 },
}

impl Decay {
    #[inline]
    fn factor(self, iou: f32) -> f32 {
        match self {
            Decay::Linear { n_t } => {
                if iou > n_t {
                    1.0 - iou
                } else {
                    1.0
                }
            }
            Decay::Gaussian { sigma } => libm::expf(-(iou * iou) / sigma),
        }
    }
}

/// A heap entry: highest score first, ties to the lowest input index.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Entry {
    score: f32,
    index: u32,
    pos: u32,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Entry {}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        self.score
            .total_cmp(&other.score)
            .then_with(|| other.index.cmp(&self.index))
    }
}

/// Buffers of one soft-NMS run.
pub(crate) struct SoftState<'a> {
    pub(crate) fate: &'a mut [Fate],
    pub(crate) current: &'a mut alloc::vec::Vec<f32>,
    pub(crate) heap: &'a mut BinaryHeap<Entry>,
}

/// Runs soft-NMS over one bucket. `scores[pos]` and `index[pos]` are each position's score and
/// input index. Calls `emit(pos, decayed_score)` for each kept box, in pick order (which is
/// descending decayed score), at most `limit` times.
#[allow(clippy::too_many_arguments)]
pub(crate) fn soft_nms(
    geoms: &[Geom],
    grid: &mut Grid,
    scores: impl Iterator<Item = f32>,
    index: &[u32],
    state: SoftState<'_>,
    decay: Decay,
    threshold: f32,
    limit: usize,
    mut emit: impl FnMut(usize, f32),
) {
    let SoftState {
        fate,
        current,
        heap,
    } = state;
    current.clear();
    current.extend(scores);
    heap.clear();
    heap.extend(
        current
            .iter()
            .zip(index)
            .enumerate()
            .map(|(pos, (&score, &index))| Entry {
                score,
                index,
                pos: pos as u32,
            }),
    );
    let mut kept = 0usize;
    while kept < limit {
        let Some(top) = heap.pop() else { break };
        let p = top.pos as usize;
        let (Some(f), Some(&now), Some(g)) = (fate.get_mut(p), current.get(p), geoms.get(p)) else {
            continue;
        };
        if *f != Fate::Pending {
            continue; // dropped below the threshold since it was pushed
        }
        if now.to_bits() != top.score.to_bits() {
            // Decayed since pushed: its key was >= its score, re-insert it at its score.
            heap.push(Entry { score: now, ..top });
            continue;
        }
        *f = Fate::Kept;
        kept += 1;
        grid.remove(p);
        emit(p, now);
        // The grid only yields pending boxes that overlap; one dropped below the threshold
        // leaves it. Decayed boxes keep their (now stale, higher) heap entry.
        // Every positive overlap decays a score.
        grid.for_each_overlapping(geoms, g, 0.0, |q, h| {
            let (Some(fq), Some(sq)) = (fate.get_mut(q), current.get_mut(q)) else {
                return true;
            };
            let w = decay.factor(g.iou(h));
            if !(w < 1.0) {
                return false;
            }
            let decayed = *sq * w;
            if !(decayed > threshold) {
                *fq = Fate::Gone;
                return true;
            }
            *sq = decayed;
            false
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decays_match_the_paper() {
        let lin = Decay::Linear { n_t: 0.3 };
        assert_eq!(lin.factor(0.2), 1.0);
        assert_eq!(lin.factor(0.3), 1.0);
        assert!((lin.factor(0.7) - 0.3).abs() < 1e-7);
        let g = Decay::Gaussian { sigma: 0.5 };
        assert_eq!(g.factor(0.0), 1.0);
        assert!((g.factor(0.5) - libm::expf(-0.5)).abs() < 1e-7);
        assert!(g.factor(1.0) > 0.0);
    }

    #[test]
    fn heap_order_is_score_then_lowest_index() {
        let mut h = BinaryHeap::new();
        for (score, index) in [(0.5, 3), (0.9, 7), (0.5, 1), (0.9, 2)] {
            h.push(Entry {
                score,
                index,
                pos: 0,
            });
        }
        let order: alloc::vec::Vec<u32> =
            core::iter::from_fn(|| h.pop().map(|e| e.index)).collect();
        assert_eq!(order, [2, 7, 1, 3]);
    }
}

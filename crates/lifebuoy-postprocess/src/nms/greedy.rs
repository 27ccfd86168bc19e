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

/// `IoU(a, b) > t` (darknet `box_iou`, torchvision `nms`), decided without the division.
///
/// The f32 quotient `I / U` is the exact quotient `q` rounded to nearest (ties to even), so it
/// exceeds `t` iff `q` lies above the midpoint `m` of `t` and the next f32 (or at it, when the
/// tie rounds up). `m` has at most 25 significant bits and `U` 24, so `m * U` is exact in f64
/// and `I > m * U` compares `q` with `m` exactly: the same decisions as `a.iou(b) > t`, with a
/// multiplication instead of a division (a test checks it on random and constructed pairs).
pub(crate) struct Iou {
    threshold: f32,
    midpoint: f64,
    /// Whether a quotient exactly at `midpoint` rounds up to the next f32 (its significand is
    /// even).
    tie_rounds_up: bool,
}

impl Iou {
    /// For a threshold in `[0, 1]` (as `NmsConfig::validate` ensures).
    pub(crate) fn new(threshold: f32) -> Self {
        let next = threshold.next_up();
        Self {
            threshold,
            // Both are f32 of the same or adjacent binades: the sum and the halving are exact.
            midpoint: (f64::from(threshold) + f64::from(next)) / 2.0,
            tie_rounds_up: next.to_bits() & 1 == 0,
        }
    }

    /// Whether the f32 quotient `i / u` exceeds the threshold (`i`, `u` positive and finite).
    #[inline]
    fn quotient_exceeds(&self, i: f32, u: f32) -> bool {
        let (i, bound) = (f64::from(i), self.midpoint * f64::from(u));
        i > bound || (self.tie_rounds_up && i == bound)
    }
}

impl Criterion for Iou {
    #[inline]
    fn suppresses(&self, a: &Geom, b: &Geom) -> bool {
        a.intersection_and_union(b)
            .is_some_and(|(i, u)| self.quotient_exceeds(i, u))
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
        grid.for_each_overlapping(geoms, g, criterion.min_iou(), |p, h| {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbox::BBox;

    /// The division-free decision equals `i / u > t` in f32: on random quotients, on quotients
    /// one ulp either side of every threshold tried, and on exact ties.
    #[test]
    fn quotient_decision_equals_the_f32_division() {
        let mut rng = crate::test_util::XorShift(0x9e37_79b9_7f4a_7c15);
        let thresholds = [
            0.0f32,
            -0.0,
            f32::from_bits(1),
            1e-30,
            0.01,
            0.3,
            0.45,
            0.5,
            0.7,
            f32::from_bits(0x3f7f_ffff), // the f32 below 1: its next f32 is 1.0
            1.0,
        ];
        for &t in &thresholds {
            let c = Iou::new(t);
            let check = |i: f32, u: f32| {
                assert_eq!(
                    c.quotient_exceeds(i, u),
                    i / u > t,
                    "t {t:e} i {i:e} u {u:e}"
                );
            };
            for _ in 0..20_000 {
                let u = f32::from_bits((rng.next_u64() >> 41) as u32 | 0x3f80_0000) * 1e3;
                // i / u spread over [0, 1.25), then moved next to t.
                let i = u * rng.next_f32() * 1.25;
                check(i, u);
                let near = u * t;
                for k in [near.next_down(), near, near.next_up()] {
                    if k > 0.0 {
                        check(k, u);
                    }
                }
            }
            // Powers of two: `i / u` is exact, so `t * u` and its neighbours hit `t` exactly.
            for e in -20..20 {
                let u = 2f32.powi(e);
                for i in [t * u, (t * u).next_up(), (t * u).next_down()] {
                    if i > 0.0 && i.is_finite() {
                        check(i, u);
                    }
                }
            }
        }
        // Exact ties at a midpoint (only when the midpoint has few bits): t = 0, the quotient
        // 2^-150 rounds to 0 (even), so it does not exceed; 3 * 2^-150 rounds up to 2^-148.
        let c = Iou::new(0.0);
        let tiny = f32::from_bits(1); // 2^-149
        assert!(!c.quotient_exceeds(tiny, 2.0));
        assert_eq!(tiny / 2.0, 0.0);
        assert!(c.quotient_exceeds(tiny * 3.0, 2.0));
        // t = 2^-149: midpoint 1.5 * 2^-149, and 3 * 2^-150 rounds to even 2^-148: exceeds.
        let c = Iou::new(tiny);
        assert!(c.quotient_exceeds(tiny * 3.0, 2.0));
        assert_eq!(tiny * 3.0 / 2.0, tiny * 2.0);
    }

    /// The criterion equals `IoU > t` on boxes, overlapping or not.
    #[test]
    fn suppresses_exactly_when_the_iou_exceeds() {
        let mut rng = crate::test_util::XorShift(0x2545_f491_4f6c_dd1d);
        for _ in 0..20_000 {
            let mut next = || rng.next_f32();
            let a = BBox::new(0.0, 0.0, 1.0 + next(), 1.0 + next());
            let (dx, dy) = (next() * 2.0 - 1.0, next() * 2.0 - 1.0);
            let b = BBox::new(dx, dy, dx + next() * 2.0, dy + next() * 2.0);
            let (ga, gb) = (Geom::new(&a), Geom::new(&b));
            let iou = ga.iou(&gb);
            for t in [0.0, 0.45, next(), iou, iou.next_down(), iou.next_up()] {
                if (0.0..=1.0).contains(&t) {
                    assert_eq!(
                        Iou::new(t).suppresses(&ga, &gb),
                        iou > t,
                        "{a:?} {b:?} t {t}"
                    );
                }
            }
        }
    }
}

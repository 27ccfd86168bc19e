//! Validation, score filtering and the one sort: candidate indices ordered by
//! `(class, score descending, input index)` (by `(score descending, input index)` when
//! class-agnostic), so that each class is a contiguous bucket already in processing order.
//!
//! Keys are `!score_bits << 32 | index`, generated in index order. Scores that pass are
//! `> threshold >= 0`, i.e. positive finite, whose IEEE bits order like the values, so ascending
//! keys are score descending. A stable LSD radix sort on the 32 score bits (three 11-bit passes,
//! histograms from one pass, a pass skipped when all keys share its digit) keeps equal scores
//! in index order; a stable
//! counting sort by class then forms the buckets (a stable comparison sort when class ids are
//! too sparse for a table). `O(n)` for the usual dense class ids.

use alloc::vec::Vec;

use crate::candidate::{Candidate, KeptCandidate};
use crate::config::{InvalidInput, NmsConfig};
use crate::error::NmsError;

/// Class ids up to this bound are grouped with a counting sort.
const DENSE_CLASSES: usize = 1 << 16;

/// Working memory of [`Order::select`].
#[derive(Debug, Default)]
pub(crate) struct Order {
    /// The sorted keys; the low 32 bits of each are a candidate index.
    pub(crate) keys: Vec<u64>,
    tmp: Vec<u64>,
    counts: Vec<u32>,
    /// Class of every candidate (`u32::MAX` when it does not fit), read in input order and then
    /// looked up by index from L1-sized memory instead of from the candidates.
    class: Vec<u32>,
}

/// The input index of a key.
#[inline]
pub(crate) fn index_of(key: u64) -> usize {
    (key & 0xffff_ffff) as usize
}

/// Whether the score and box are usable, in one branch (NaN fails every comparison).
#[inline]
fn usable(c: &Candidate) -> bool {
    let m = crate::bbox::BBox::MAX_ABS_COORD;
    let b = &c.bbox;
    (c.score.abs() <= f32::MAX)
        & (b.xmin.abs() <= m)
        & (b.ymin.abs() <= m)
        & (b.xmax.abs() <= m)
        & (b.ymax.abs() <= m)
        & (b.xmin <= b.xmax)
        & (b.ymin <= b.ymax)
}

/// Digits of [`radix_by_high32`]: three of 11 bits cover the 32 score bits.
const DIGIT_BITS: usize = 11;
const DIGITS: usize = 1 << DIGIT_BITS;

/// Stable LSD radix sort of `keys` by their high 32 bits, three 11-bit digits (all histograms
/// from one pass; a pass is skipped when every key has the same digit).
///
/// With `class = Some(table)`, the last pass sorts by `(table[index_of(key)], top digit)`
/// instead (ids below `classes`): the keys come out grouped by class, each class in key order,
/// without a separate grouping pass. `top` holds that pass's `classes * 2048` counters.
pub(crate) fn radix_by_high32(
    keys: &mut Vec<u64>,
    tmp: &mut Vec<u64>,
    top: &mut Vec<u32>,
    class: Option<&[u32]>,
    classes: usize,
) {
    let n = keys.len();
    if n < 2 {
        return;
    }
    let digit = |k: u64, d: usize| ((k >> (32 + DIGIT_BITS * d)) as usize) & (DIGITS - 1);
    let top_digit = |k: u64| {
        let c = class.map_or(0, |t| t.get(index_of(k)).map_or(0, |&c| c as usize));
        c * DIGITS + digit(k, 2)
    };
    let mut hist = [[0u32; DIGITS]; 2];
    top.clear();
    top.resize(classes.max(1) * DIGITS, 0);
    for &k in keys.iter() {
        for (d, h) in hist.iter_mut().enumerate() {
            if let Some(c) = h.get_mut(digit(k, d)) {
                *c += 1;
            }
        }
        if let Some(c) = top.get_mut(top_digit(k)) {
            *c += 1;
        }
    }
    tmp.clear();
    tmp.resize(n, 0);
    for (d, h) in hist.iter_mut().enumerate() {
        scatter_pass(keys, tmp, h, |k| digit(k, d));
    }
    scatter_pass(keys, tmp, top, top_digit);
}

/// One stable counting-sort pass of `keys` by `digit` from its histogram `h` (a radix pass of
/// [`radix_by_high32`], or the grouping by class), leaving the result in `keys` (`tmp` as
/// long, scratch); skipped when every key has the same digit (it would not move any). A
/// function of its own, so that the compiler knows a store to `tmp` moves no counter or length.
fn scatter_pass(
    keys: &mut Vec<u64>,
    tmp: &mut Vec<u64>,
    h: &mut [u32],
    digit: impl Fn(u64) -> usize,
) {
    if h.iter().any(|&c| c as usize == keys.len()) {
        return;
    }
    let mut acc = 0u32;
    for c in h.iter_mut() {
        let v = *c;
        *c = acc;
        acc += v;
    }
    for &k in keys.iter() {
        if let Some(c) = h.get_mut(digit(k)) {
            if let Some(t) = tmp.get_mut(*c as usize) {
                *t = k;
            }
            *c += 1;
        }
    }
    core::mem::swap(keys, tmp);
}

impl Order {
    /// Validates every candidate and sorts the indices of those above the score threshold.
    pub(crate) fn select(
        &mut self,
        candidates: &[Candidate],
        config: &NmsConfig,
    ) -> Result<(), NmsError> {
        self.keys.clear();
        self.class.clear();
        if candidates.len() > u32::MAX as usize {
            return Err(NmsError::TooManyCandidates {
                count: candidates.len(),
                max: u32::MAX as usize,
            });
        }
        let mut max_class = 0usize;
        for (index, c) in candidates.iter().enumerate() {
            self.class
                .push(u32::try_from(c.class_id).unwrap_or(u32::MAX));
            if !usable(c) {
                match config.invalid_input {
                    InvalidInput::Reject => {
                        self.keys.clear();
                        return Err(defect(index, c));
                    }
                    InvalidInput::Skip => continue,
                }
            }
            if !(c.score > config.score_threshold) {
                continue;
            }
            max_class = max_class.max(c.class_id);
            self.keys
                .push((u64::from(!c.score.to_bits()) << 32) | index as u64);
        }
        let grouped = !config.class_agnostic && max_class > 0;
        let classes = max_class.saturating_add(1);
        if grouped && classes.saturating_mul(DIGITS) <= 2 * self.keys.len() {
            // Few classes for the keys: the last radix pass groups them (its counters at most
            // twice the keys, so their prefix sum costs less than a grouping pass).
            let table = Some(self.class.as_slice());
            radix_by_high32(
                &mut self.keys,
                &mut self.tmp,
                &mut self.counts,
                table,
                classes,
            );
        } else {
            radix_by_high32(&mut self.keys, &mut self.tmp, &mut self.counts, None, 1);
            if grouped {
                self.group_by_class(candidates, max_class);
            }
        }
        Ok(())
    }

    /// Stable grouping of `keys` by their candidate's class.
    fn group_by_class(&mut self, candidates: &[Candidate], max_class: usize) {
        if max_class >= DENSE_CLASSES || max_class > 4 * self.keys.len() {
            let class = |k: u64| candidates.get(index_of(k)).map_or(0, |c| c.class_id);
            self.keys.sort_by_key(|&k| class(k));
            return;
        }
        // Dense ids: every class fits in u32, so the table holds them all.
        let table = &self.class;
        let class = |k: u64| table.get(index_of(k)).map_or(0, |&c| c as usize);
        self.counts.clear();
        self.counts.resize(max_class + 1, 0);
        for &k in &self.keys {
            if let Some(c) = self.counts.get_mut(class(k)) {
                *c += 1;
            }
        }
        self.tmp.clear();
        self.tmp.resize(self.keys.len(), 0);
        scatter_pass(&mut self.keys, &mut self.tmp, &mut self.counts, class);
    }
}

impl Order {
    /// Sorts `out` by (score descending, input index ascending): a radix sort on the score
    /// bits (scores are > threshold >= 0, so the key trick holds, decayed scores included),
    /// then runs of equal scores by index. `merged` is scratch.
    pub(crate) fn sort_detections(
        &mut self,
        out: &mut Vec<KeptCandidate>,
        merged: &mut Vec<KeptCandidate>,
    ) {
        self.keys.clear();
        self.keys.extend(
            out.iter()
                .enumerate()
                .map(|(i, d)| (u64::from(!d.score.to_bits()) << 32) | i as u64),
        );
        radix_by_high32(&mut self.keys, &mut self.tmp, &mut self.counts, None, 1);
        merged.clear();
        merged.extend(
            self.keys
                .iter()
                .filter_map(|&k| out.get(index_of(k)).copied()),
        );
        for run in merged.chunk_by_mut(|a, b| a.score.to_bits() == b.score.to_bits()) {
            if run.len() > 1 {
                run.sort_unstable_by_key(|d| d.index);
            }
        }
        out.clear();
        out.extend_from_slice(merged);
    }
}

/// The error for an unusable candidate (score first, then the box's first defect).
#[cold]
fn defect(index: usize, c: &Candidate) -> NmsError {
    match c.bbox.validate() {
        _ if !c.score.is_finite() => NmsError::InvalidScore {
            index,
            score: c.score,
        },
        Err(defect) => NmsError::InvalidBox {
            index,
            bbox: c.bbox,
            defect,
        },
        // Unreachable: `usable` and `validate` test the same conditions.
        Ok(()) => NmsError::InvalidScore {
            index,
            score: c.score,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbox::BBox;

    fn sorted(cands: &[Candidate], agnostic: bool) -> Vec<usize> {
        let mut o = Order::default();
        let config = NmsConfig {
            score_threshold: 0.0,
            class_agnostic: agnostic,
            ..NmsConfig::default()
        };
        assert!(o.select(cands, &config).is_ok());
        o.keys.iter().map(|&k| index_of(k)).collect()
    }

    /// The order equals a comparison sort by (class, score desc, index), including ties,
    /// scores sharing digits, and sparse class ids.
    #[test]
    fn matches_a_comparison_sort() {
        let mut rng = crate::test_util::XorShift(0x2545_f491_4f6c_dd1d);
        let mut next = || rng.next_u64();
        for &(n, classes, levels) in &[
            (0usize, 1u64, 1000u64),
            (1, 1, 1000),
            (500, 3, 7),
            (2000, 80, 100_000),
            (300, 1, 1 << 30),
            // Enough keys for the last radix pass to group the classes (classes * 2048 at
            // most twice the keys), with few score levels (skipped digits), equal scores,
            // and many.
            (5000, 4, 7),
            (4096, 2, 1),
            (20_000, 6, 1 << 30),
        ] {
            for sparse in [false, true] {
                let cands: Vec<Candidate> = (0..n)
                    .map(|_| {
                        let score = ((next() % levels) + 1) as f32 / levels as f32;
                        let class = (next() % classes) as usize;
                        let class = if sparse { class * 1_000_003 } else { class };
                        Candidate::new(BBox::new(0.0, 0.0, 1.0, 1.0), score, class)
                    })
                    .collect();
                for agnostic in [false, true] {
                    let mut want: Vec<usize> = (0..n).collect();
                    want.sort_by(|&a, &b| {
                        let (ca, cb) = (&cands[a], &cands[b]);
                        let class = |c: &Candidate| if agnostic { 0 } else { c.class_id };
                        class(ca)
                            .cmp(&class(cb))
                            .then(cb.score.total_cmp(&ca.score))
                            .then(a.cmp(&b))
                    });
                    assert_eq!(sorted(&cands, agnostic), want, "n {n} agnostic {agnostic}");
                }
            }
        }
    }
}

//! Multi-object-tracking metrics: CLEAR MOT (MOTA, MOTP, identity switches) and the ID
//! measures (IDTP, IDFP, IDFN, IDF1), following [py-motmetrics] 1.4.0 exactly.
//!
//! The input is a sequence of [`MotFrame`]s, each with the ground-truth objects and the
//! tracker's hypotheses of one frame as ids and 2-D positions. [`evaluate_mot`] does what
//! motmetrics does with `MOTAccumulator(auto_id=True)` fed, frame by frame, with
//! `mm.distances.norm2squared_matrix(truth, hypotheses, max_d2=max_distance**2)`, and then
//! `mm.metrics.create().compute(...)`.
//!
//! # Distances are squared
//!
//! Like motmetrics' `norm2squared_matrix`, the distance of a truth/hypothesis pair is the
//! **squared** euclidean distance `d² = dx² + dy²`; a pair can be matched when
//! `d² <= max_distance²` (the gate). The per-frame assignment minimises the sum of squared
//! distances, and [`MotSummary::motp`] is the mean *squared* distance of the matches (m²
//! when positions are in metres; take its square root for an RMS distance).
//!
//! # Per-frame rules (CLEAR MOT, Bernardin & Stiefelhagen 2008, as motmetrics does it)
//!
//! For each frame, with `m` the last hypothesis each truth id was matched to (kept over
//! frames where the truth or its hypothesis is absent):
//!
//! 1. Every truth, in the frame's order, whose `m` hypothesis is present, not yet taken in
//!    this frame and within the gate is matched to it again (a match, never a switch).
//! 2. The remaining truths and hypotheses are assigned by a minimum-cost assignment
//!    (Hungarian algorithm) over the squared distances of the pairs within the gate: first
//!    as many pairs as possible, then the least total cost (motmetrics replaces the
//!    out-of-gate pairs by one large cost and drops them afterwards; this does the same).
//!    A matched truth that was matched before to a different hypothesis is a **switch**
//!    (also when that hypothesis is absent now); otherwise a match. `m` is updated.
//! 3. Unmatched truths are **misses** (FN), unmatched hypotheses **false positives** (FP).
//!
//! With `N` the number of truth appearances over all frames ([`MotSummary::num_objects`]):
//!
//! - `MOTA = 1 - (FN + FP + IDSW) / N`
//! - `MOTP = Σ d²(matches and switches) / (matches + switches)`
//!
//! # ID measures (Ristani et al. 2016, motmetrics' `id_global_assignment`)
//!
//! For every truth id `o` and hypothesis id `h`, `ex(o, h)` is the number of frames in which
//! both are present *and within the gate* (whether or not step 2 matched them). Each truth
//! id is paired with at most one hypothesis id, and vice versa, so that the total `ex` of
//! the pairs, IDTP, is as large as possible. motmetrics solves this as a square
//! `(no + nh)²` assignment with dummy rows and columns whose cost is the IDFP + IDFN of
//! the pairing, `N + P - 2·IDTP`; this module solves the equivalent maximum-weight matching
//! on the `ex` matrix directly, which gives the same IDTP. Then, with `P` the number of
//! hypothesis appearances:
//!
//! - `IDFN = N - IDTP`, `IDFP = P - IDTP`
//! - `IDF1 = 2·IDTP / (N + P) = 2·IDTP / (2·IDTP + IDFP + IDFN)`
//!
//! # Degenerate input
//!
//! The ratios follow motmetrics' IEEE arithmetic rather than an error: with no truth
//! objects, MOTA is NaN (no false positives either) or −∞; with no matches MOTP is NaN;
//! with no truth and no hypotheses IDF1 is NaN. An empty sequence therefore gives all
//! counts 0 and MOTA, MOTP and IDF1 NaN. (NaN and ±∞ serialise as JSON `null`.)
//!
//! # Ties
//!
//! When two assignments of a frame have exactly the same total cost (e.g. two hypotheses at
//! the same distance from a truth), which one wins is up to the solver: this module's
//! Hungarian algorithm may pick a different one than SciPy's `linear_sum_assignment`, which
//! motmetrics uses, and the switch counts can then differ. The IDF1 numbers do not depend
//! on which maximum matching is taken. The test fixtures of `tools/mot_fixture.py` have no
//! equal distances within a frame. motmetrics stores ids as `f64`, so it merges ids above
//! 2⁵³ that differ; this module compares the `u64`s exactly.
//!
//! ```
//! use lifebuoy_eval::{MotFrame, MotObject, evaluate_mot};
//!
//! # fn main() -> lifebuoy_eval::Result<()> {
//! let at = |id, x: f64| MotObject { id, position: [x, 0.0] };
//! let frames = vec![
//!     MotFrame { truth: vec![at(1, 0.0)], hypotheses: vec![at(7, 0.1)] },
//!     MotFrame { truth: vec![at(1, 1.0)], hypotheses: vec![at(7, 1.1), at(8, 9.0)] },
//! ];
//! let summary = evaluate_mot(&frames, 0.5)?;
//! assert_eq!((summary.num_matches, summary.num_false_positives), (2, 1));
//! assert!((summary.mota - 0.5).abs() < 1e-12); // 1 - (0 + 1 + 0) / 2
//! assert!((summary.motp - 0.01).abs() < 1e-12); // mean squared distance
//! assert_eq!((summary.idtp, summary.idfp, summary.idfn), (2, 1, 0));
//! # Ok(())
//! # }
//! ```
//!
//! [py-motmetrics]: https://github.com/cheind/py-motmetrics

use std::collections::{BTreeMap, HashMap, HashSet};

use crate::error::{EvalError, Result};

/// One frame of a tracking sequence: ground-truth objects and tracker hypotheses, each an id
/// and a 2-D position (metres, any consistent plane).
///
/// Ids must be unique within `truth` and within `hypotheses` of one frame; a truth and a
/// hypothesis may share an id (they are different id spaces).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct MotFrame {
    /// Ground-truth objects present in this frame.
    pub truth: Vec<MotObject>,
    /// Tracker outputs (hypotheses) of this frame.
    pub hypotheses: Vec<MotObject>,
}

/// A tracked object or a hypothesis: its track id and position.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotObject {
    /// Track id, stable over frames.
    pub id: u64,
    /// Position `[x, y]` (metres, any consistent plane); must be finite.
    pub position: [f64; 2],
}

/// The CLEAR MOT and ID measures of a sequence (see the [module docs](self) for the rules).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct MotSummary {
    /// Number of frames, empty ones included.
    pub num_frames: usize,
    /// Truth appearances over all frames (`N`).
    pub num_objects: usize,
    /// Matches that are not switches.
    pub num_matches: usize,
    /// Identity switches (IDSW).
    pub num_switches: usize,
    /// Hypotheses left unmatched (FP).
    pub num_false_positives: usize,
    /// Truths left unmatched (FN).
    pub num_misses: usize,
    /// `1 - (FN + FP + IDSW) / N`; NaN or −∞ when `N == 0`.
    pub mota: f64,
    /// Mean **squared** distance of the matches and switches; NaN when there are none.
    pub motp: f64,
    /// Truth appearances covered by the globally assigned hypothesis id.
    pub idtp: usize,
    /// Hypothesis appearances not covered by their assigned truth id.
    pub idfp: usize,
    /// Truth appearances not covered by their assigned hypothesis id.
    pub idfn: usize,
    /// `2·IDTP / (2·IDTP + IDFP + IDFN)`; NaN when there are no truths and no hypotheses.
    pub idf1: f64,
    /// Distinct truth ids.
    pub num_unique_objects: usize,
    /// Distinct hypothesis ids.
    pub num_hypotheses_ids: usize,
}

/// Evaluates a tracking sequence with the CLEAR MOT and ID measures, as py-motmetrics 1.4.0
/// does with `norm2squared_matrix(..., max_d2=max_distance**2)` (see the
/// [module docs](self)).
///
/// # Errors
///
/// [`EvalError::InvalidInput`] when `max_distance` is not finite and positive, a position is
/// not finite, or an id occurs twice among the truths or among the hypotheses of a frame.
pub fn evaluate_mot(frames: &[MotFrame], max_distance: f64) -> Result<MotSummary> {
    if !(max_distance.is_finite() && max_distance > 0.0) {
        return Err(EvalError::InvalidInput(format!(
            "MOT max_distance must be finite and positive, got {max_distance}"
        )));
    }
    for (f, frame) in frames.iter().enumerate() {
        check_objects(&frame.truth, f, "truth")?;
        check_objects(&frame.hypotheses, f, "hypothesis")?;
    }
    let max_d2 = max_distance * max_distance;

    let mut summary = MotSummary {
        num_frames: frames.len(),
        ..MotSummary::default()
    };
    let mut num_predictions = 0usize;
    let mut motp_sum = 0.0f64;
    // Last hypothesis matched to each truth id (motmetrics' `m`).
    let mut last_match: HashMap<u64, u64> = HashMap::new();
    let mut truth_ids: HashSet<u64> = HashSet::new();
    let mut hypothesis_ids: HashSet<u64> = HashSet::new();
    // Frames in which a truth id and a hypothesis id are within the gate.
    let mut overlaps: BTreeMap<(u64, u64), usize> = BTreeMap::new();

    for frame in frames {
        let (truth, hyps) = (&frame.truth, &frame.hypotheses);
        let (n, k) = (truth.len(), hyps.len());
        summary.num_objects += n;
        num_predictions += k;
        truth_ids.extend(truth.iter().map(|o| o.id));
        hypothesis_ids.extend(hyps.iter().map(|h| h.id));

        let mut dist: Vec<Option<f64>> = Vec::with_capacity(n * k);
        for o in truth {
            for h in hyps {
                let d2 = squared_distance(o.position, h.position);
                // motmetrics: `C[C > max_d2] = nan`, then only finite entries pair (`d2`
                // overflows to +inf for far-apart huge coordinates; `max_d2` is never NaN).
                let gated = (d2.is_finite() && d2 <= max_d2).then_some(d2);
                if gated.is_some() {
                    *overlaps.entry((o.id, h.id)).or_insert(0) += 1;
                }
                dist.push(gated);
            }
        }

        let mut truth_done = vec![false; n];
        let mut hyp_done = vec![false; k];
        // 1. Carry forward the previous correspondences that are still within the gate.
        for (i, o) in truth.iter().enumerate() {
            let Some(&previous) = last_match.get(&o.id) else {
                continue;
            };
            let Some(j) = (0..k).find(|&j| !hyp_done[j] && hyps[j].id == previous) else {
                continue;
            };
            if let Some(d2) = dist[i * k + j] {
                truth_done[i] = true;
                hyp_done[j] = true;
                summary.num_matches += 1;
                motp_sum += d2;
            }
        }
        // 2. Minimum-cost assignment of the rest.
        for (i, j, d2) in gated_assignment(&dist, n, k, &truth_done, &hyp_done) {
            let (o, h) = (truth[i].id, hyps[j].id);
            match last_match.insert(o, h) {
                Some(previous) if previous != h => summary.num_switches += 1,
                _ => summary.num_matches += 1,
            }
            truth_done[i] = true;
            hyp_done[j] = true;
            motp_sum += d2;
        }
        // 3. and 4. Misses and false positives.
        summary.num_misses += truth_done.iter().filter(|done| !**done).count();
        summary.num_false_positives += hyp_done.iter().filter(|done| !**done).count();
    }

    let detections = summary.num_matches + summary.num_switches;
    summary.mota = 1.0
        - (summary.num_misses + summary.num_switches + summary.num_false_positives) as f64
            / summary.num_objects as f64;
    summary.motp = motp_sum / detections as f64;
    summary.idtp = max_overlap(&overlaps);
    summary.idfn = summary.num_objects - summary.idtp;
    summary.idfp = num_predictions - summary.idtp;
    summary.idf1 = (2 * summary.idtp) as f64 / (summary.num_objects + num_predictions) as f64;
    summary.num_unique_objects = truth_ids.len();
    summary.num_hypotheses_ids = hypothesis_ids.len();
    Ok(summary)
}

fn check_objects(objects: &[MotObject], frame: usize, what: &str) -> Result<()> {
    let mut seen = HashSet::with_capacity(objects.len());
    for object in objects {
        if !object.position.iter().all(|c| c.is_finite()) {
            return Err(EvalError::InvalidInput(format!(
                "MOT frame {frame}: {what} {} has a non-finite position {:?}",
                object.id, object.position
            )));
        }
        if !seen.insert(object.id) {
            return Err(EvalError::InvalidInput(format!(
                "MOT frame {frame}: {what} id {} occurs twice",
                object.id
            )));
        }
    }
    Ok(())
}

/// `dx² + dy²`, summed in that order as numpy's `np.sum(delta ** 2, axis=-1)` does.
fn squared_distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    dx * dx + dy * dy
}

/// Step 2 of a frame: motmetrics' `linear_sum_assignment` on the `n × k` matrix whose taken
/// rows and columns and out-of-gate pairs are NaN. As its `add_expensive_edges`, the
/// missing pairs cost `2·r·c + 1` (`r = min(n, k)`, `c` = largest |cost| + 1), so the
/// optimum has as many real pairs as possible, and those are returned as
/// `(row, column, cost)`.
fn gated_assignment(
    dist: &[Option<f64>],
    n: usize,
    k: usize,
    row_done: &[bool],
    col_done: &[bool],
) -> Vec<(usize, usize, f64)> {
    let entry = |i: usize, j: usize| {
        if row_done[i] || col_done[j] {
            None
        } else {
            dist[i * k + j]
        }
    };
    let mut largest: Option<f64> = None;
    for i in 0..n {
        for j in 0..k {
            if let Some(d) = entry(i, j) {
                largest = Some(largest.map_or(d.abs(), |l: f64| l.max(d.abs())));
            }
        }
    }
    let Some(largest) = largest else {
        return Vec::new();
    };
    let expensive = 2.0 * n.min(k) as f64 * (largest + 1.0) + 1.0;
    let mut costs = Vec::with_capacity(n * k);
    for i in 0..n {
        for j in 0..k {
            costs.push(entry(i, j).unwrap_or(expensive));
        }
    }
    min_cost_assignment(&costs, n, k)
        .into_iter()
        .filter_map(|(i, j)| entry(i, j).map(|d| (i, j, d)))
        .collect()
}

/// IDTP: the largest total overlap of a one-to-one pairing of truth ids with hypothesis ids.
fn max_overlap(overlaps: &BTreeMap<(u64, u64), usize>) -> usize {
    let mut rows: Vec<u64> = overlaps.keys().map(|&(o, _)| o).collect();
    let mut cols: Vec<u64> = overlaps.keys().map(|&(_, h)| h).collect();
    rows.dedup(); // keys are sorted by truth id
    cols.sort_unstable();
    cols.dedup();
    let (n, k) = (rows.len(), cols.len());
    if n == 0 || k == 0 {
        return 0;
    }
    let row_index: HashMap<u64, usize> = rows.iter().enumerate().map(|(i, &o)| (o, i)).collect();
    let col_index: HashMap<u64, usize> = cols.iter().enumerate().map(|(j, &h)| (h, j)).collect();
    // Counts are integers far below 2^53: the negated weights are exact in f64.
    let mut costs = vec![0.0f64; n * k];
    for (&(o, h), &count) in overlaps {
        if let (Some(&i), Some(&j)) = (row_index.get(&o), col_index.get(&h)) {
            costs[i * k + j] = -(count as f64);
        }
    }
    min_cost_assignment(&costs, n, k)
        .into_iter()
        .filter_map(|(i, j)| {
            let (o, h) = (*rows.get(i)?, *cols.get(j)?);
            overlaps.get(&(o, h)).copied()
        })
        .sum()
}

/// Minimum-cost assignment of a dense row-major `n × k` matrix of finite costs: `min(n, k)`
/// `(row, column)` pairs, sorted by row ([`lifebuoy_ranging::min_cost_assignment`], the
/// Hungarian method the person tracker uses). Both callers build finite matrices, the only
/// input it rejects, so an error cannot happen here and gives no pairs.
fn min_cost_assignment(costs: &[f64], n: usize, k: usize) -> Vec<(usize, usize)> {
    lifebuoy_ranging::min_cost_assignment(costs, n, k)
        .map(|by_row| {
            by_row
                .into_iter()
                .enumerate()
                .filter_map(|(i, j)| j.map(|j| (i, j)))
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(id: u64, x: f64, y: f64) -> MotObject {
        MotObject {
            id,
            position: [x, y],
        }
    }

    fn frame(truth: Vec<MotObject>, hypotheses: Vec<MotObject>) -> MotFrame {
        MotFrame { truth, hypotheses }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn perfect_tracking() {
        let frames: Vec<MotFrame> = (0..10)
            .map(|t| {
                let x = f64::from(t);
                frame(
                    vec![at(1, x, 0.0), at(2, x, 5.0)],
                    vec![at(10, x, 0.0), at(20, x, 5.0)],
                )
            })
            .collect();
        let s = evaluate_mot(&frames, 1.0).unwrap();
        assert_eq!(s.num_frames, 10);
        assert_eq!(s.num_objects, 20);
        assert_eq!((s.num_matches, s.num_switches), (20, 0));
        assert_eq!((s.num_misses, s.num_false_positives), (0, 0));
        assert_eq!(s.mota, 1.0);
        assert_eq!(s.motp, 0.0);
        assert_eq!((s.idtp, s.idfp, s.idfn), (20, 0, 0));
        assert_eq!(s.idf1, 1.0);
        assert_eq!((s.num_unique_objects, s.num_hypotheses_ids), (2, 2));
    }

    #[test]
    fn one_swap_mid_sequence() {
        // Truth 1 at y=0, truth 2 at y=5; the tracker swaps its ids 10/20 after frame 3.
        // Frame 4: both truths are matched to the other id, 2 switches; the new pairs then
        // carry forward. MOTA = 1 - 2/16. ID measures: each truth id overlaps each
        // hypothesis id in 4 frames, so IDTP = 8 of 16, IDF1 = 0.5.
        let frames: Vec<MotFrame> = (0..8)
            .map(|t| {
                let x = f64::from(t);
                let (a, b) = if t < 4 { (10, 20) } else { (20, 10) };
                frame(
                    vec![at(1, x, 0.0), at(2, x, 5.0)],
                    vec![at(a, x + 0.1, 0.0), at(b, x, 5.2)],
                )
            })
            .collect();
        let s = evaluate_mot(&frames, 1.0).unwrap();
        assert_eq!((s.num_matches, s.num_switches), (14, 2));
        assert_eq!((s.num_misses, s.num_false_positives), (0, 0));
        assert!(close(s.mota, 0.875));
        assert!(close(s.motp, (8.0 * 0.01 + 8.0 * 0.04) / 16.0));
        assert_eq!((s.idtp, s.idfp, s.idfn), (8, 8, 8));
        assert!(close(s.idf1, 0.5));
    }

    #[test]
    fn all_misses() {
        let frames = vec![frame(vec![at(1, 0.0, 0.0), at(2, 3.0, 0.0)], vec![]); 5];
        let s = evaluate_mot(&frames, 1.0).unwrap();
        assert_eq!((s.num_objects, s.num_misses, s.num_matches), (10, 10, 0));
        assert_eq!(s.mota, 0.0);
        assert!(s.motp.is_nan());
        assert_eq!((s.idtp, s.idfp, s.idfn), (0, 0, 10));
        assert_eq!(s.idf1, 0.0);
    }

    #[test]
    fn all_false_positives() {
        let frames = vec![frame(vec![], vec![at(3, 0.0, 0.0)]); 4];
        let s = evaluate_mot(&frames, 1.0).unwrap();
        assert_eq!((s.num_objects, s.num_false_positives), (0, 4));
        assert_eq!(s.mota, f64::NEG_INFINITY); // 1 - 4/0, as motmetrics
        assert!(s.motp.is_nan());
        assert_eq!((s.idtp, s.idfp, s.idfn), (0, 4, 0));
        assert_eq!(s.idf1, 0.0);
        // Out of the gate: truths are missed and hypotheses are false positives.
        let far = vec![frame(vec![at(1, 0.0, 0.0)], vec![at(3, 2.0, 0.0)]); 4];
        let s = evaluate_mot(&far, 1.0).unwrap();
        assert_eq!((s.num_misses, s.num_false_positives), (4, 4));
        assert_eq!(s.mota, -1.0);
    }

    #[test]
    fn empty_sequence_and_empty_frames() {
        let s = evaluate_mot(&[], 1.0).unwrap();
        assert_eq!(s.num_frames, 0);
        assert_eq!(s.num_objects, 0);
        assert!(s.mota.is_nan() && s.motp.is_nan() && s.idf1.is_nan());
        let s = evaluate_mot(&vec![MotFrame::default(); 3], 1.0).unwrap();
        assert_eq!(s.num_frames, 3);
        assert!(s.mota.is_nan() && s.motp.is_nan() && s.idf1.is_nan());
    }

    #[test]
    fn previous_match_is_kept_over_a_closer_hypothesis() {
        // Frame 1: truth 1 matches hypothesis 10. Frame 2: 11 is closer, but 10 is still in
        // the gate, so the correspondence carries forward and 11 is a false positive.
        let frames = vec![
            frame(vec![at(1, 0.0, 0.0)], vec![at(10, 0.0, 0.0)]),
            frame(
                vec![at(1, 0.0, 0.0)],
                vec![at(11, 0.1, 0.0), at(10, 0.9, 0.0)],
            ),
        ];
        let s = evaluate_mot(&frames, 1.0).unwrap();
        assert_eq!(
            (s.num_matches, s.num_switches, s.num_false_positives),
            (2, 0, 1)
        );
        assert!(close(s.motp, 0.81 / 2.0));
    }

    #[test]
    fn switch_when_the_previous_hypothesis_is_gone() {
        // Truth 1 is tracked by 10, disappears, and comes back tracked by 11: a switch.
        let frames = vec![
            frame(vec![at(1, 0.0, 0.0)], vec![at(10, 0.0, 0.0)]),
            frame(vec![], vec![]),
            frame(vec![at(1, 0.0, 0.0)], vec![at(11, 0.0, 0.0)]),
        ];
        let s = evaluate_mot(&frames, 1.0).unwrap();
        assert_eq!((s.num_matches, s.num_switches), (1, 1));
        assert_eq!((s.idtp, s.idfp, s.idfn), (1, 1, 1));
    }

    #[test]
    fn assignment_maximises_pairs_in_the_gate() {
        // Greedy nearest would pair truth 1 with hypothesis 20 (d² 0.01) and leave truth 2
        // unmatched; the assignment pairs 1-10 and 2-20.
        let frames = vec![frame(
            vec![at(1, 0.0, 0.0), at(2, 1.0, 0.0)],
            vec![at(10, -0.8, 0.0), at(20, 0.1, 0.0)],
        )];
        let s = evaluate_mot(&frames, 1.0).unwrap();
        assert_eq!(
            (s.num_matches, s.num_misses, s.num_false_positives),
            (2, 0, 0)
        );
        assert!(close(s.motp, (0.64 + 0.81) / 2.0));
    }

    #[test]
    fn hungarian_rectangular() {
        // 2 × 3 and its transpose.
        let costs = [4.0, 1.0, 3.5, 2.0, 0.0, 5.0];
        assert_eq!(min_cost_assignment(&costs, 2, 3), vec![(0, 1), (1, 0)]);
        let t = [4.0, 2.0, 1.0, 0.0, 3.5, 5.0];
        assert_eq!(min_cost_assignment(&t, 3, 2), vec![(0, 1), (1, 0)]);
        let square = [1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 3.0, 6.0, 9.0];
        let pairs = min_cost_assignment(&square, 3, 3);
        let total: f64 = pairs.iter().map(|&(i, j)| square[i * 3 + j]).sum();
        assert_eq!(total, 10.0);
    }

    #[test]
    fn rejects_bad_input() {
        let ok = frame(vec![at(1, 0.0, 0.0)], vec![at(1, 0.0, 0.0)]);
        for d in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                evaluate_mot(std::slice::from_ref(&ok), d),
                Err(EvalError::InvalidInput(_))
            ));
        }
        let nan = frame(vec![at(1, f64::NAN, 0.0)], vec![]);
        let dup_truth = frame(vec![at(1, 0.0, 0.0), at(1, 1.0, 0.0)], vec![]);
        let dup_hyp = frame(vec![], vec![at(2, 0.0, 0.0), at(2, 1.0, 0.0)]);
        for bad in [nan, dup_truth, dup_hyp] {
            let err = evaluate_mot(&[ok.clone(), bad], 1.0).unwrap_err();
            assert!(err.to_string().contains("frame 1"), "{err}");
        }
    }
}

//! The entry point and the per-bucket driver.
//!
//! 1. Validate the config and every candidate; keep those with `score > score_threshold`
//!    (`O(n)`).
//! 2. Sort them once by `(class, score descending, input index)` (a stable radix sort, `O(n)`,
//!    see `order`); each class is then a contiguous bucket already in score order (one bucket
//!    for class-agnostic runs).
//! 3. Per bucket: precompute each box's geometry (area, centre; relative coordinates for the
//!    DIoU rules when `reference_size` is set), index the bucket in a spatial [`Grid`], and run
//!    the method, which only ever examines boxes that can overlap the kept one.
//! 4. Sort the survivors by `(score descending, input index)` and apply `max_detections`.

mod diou;
mod greedy;
mod grid;
mod order;
mod soft;
mod weighted;

use alloc::collections::BinaryHeap;
use alloc::vec::Vec;

use self::diou::DarknetDiou;
use self::greedy::{Criterion, Fate, Iou, Sink};
use self::grid::Grid;
use self::order::{Order, index_of};
use self::soft::{Decay, SoftState};
use self::weighted::WeightedSink;
use crate::bbox::{DARKNET_GREEDY_EXPONENT, Geom};
use crate::candidate::{Candidate, KeptCandidate};
use crate::config::{NmsConfig, NmsMethod};
use crate::error::NmsError;

/// Reusable working memory for [`nms_into`], so that a per-frame pipeline allocates only while
/// its candidate counts grow. Holds no results; any scratch works with any call.
#[derive(Debug, Default)]
pub struct NmsScratch {
    order: Order,
    geoms: Vec<Geom>,
    index: Vec<u32>,
    fate: Vec<Fate>,
    grid: Grid,
    current: Vec<f32>,
    heap: BinaryHeap<soft::Entry>,
    merged: Vec<KeptCandidate>,
}

/// Runs non-maximum suppression and returns the survivors, highest score first (ties: lower
/// input index first).
///
/// See [`NmsMethod`] for the rules, [`NmsConfig`] for thresholds, per-class/agnostic mode,
/// `max_detections` and darknet's relative coordinates, and the crate documentation for the
/// complexity. Allocates its working memory; use [`nms_into`] to reuse it.
///
/// # Errors
/// [`NmsError::InvalidParameter`] for a config outside its documented ranges;
/// [`NmsError::InvalidBox`] / [`NmsError::InvalidScore`] for an unusable candidate (unless
/// [`InvalidInput::Skip`](crate::InvalidInput::Skip)); [`NmsError::TooManyCandidates`] beyond `u32::MAX` candidates.
pub fn nms(candidates: &[Candidate], config: &NmsConfig) -> Result<Vec<KeptCandidate>, NmsError> {
    let mut out = Vec::new();
    nms_into(candidates, config, &mut NmsScratch::default(), &mut out)?;
    Ok(out)
}

/// [`nms`] writing into `out` (cleared first) and reusing `scratch`.
///
/// # Errors
/// As [`nms`]; on error `out` is left empty.
pub fn nms_into(
    candidates: &[Candidate],
    config: &NmsConfig,
    scratch: &mut NmsScratch,
    out: &mut Vec<KeptCandidate>,
) -> Result<(), NmsError> {
    out.clear();
    config.validate()?;
    scratch.order.select(candidates, config)?;
    let limit = config.max_detections.unwrap_or(usize::MAX);
    if limit == 0 {
        return Ok(());
    }
    let NmsScratch {
        order,
        geoms,
        index,
        fate,
        grid,
        current,
        heap,
        merged,
    } = scratch;
    let mut buckets_with_output = 0usize;
    let relative = match config.method {
        NmsMethod::Diou { .. } | NmsMethod::DarknetGreedy | NmsMethod::WeightedDiou { .. } => {
            config.reference_size
        }
        NmsMethod::Greedy | NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. } => None,
    };
    // The DIoU rules' criterion, built once for all buckets (it tabulates its exponent).
    let diou = match config.method {
        NmsMethod::Diou { beta } | NmsMethod::WeightedDiou { beta, .. } => {
            Some(DarknetDiou::new(config.iou_threshold, f64::from(beta)))
        }
        NmsMethod::DarknetGreedy => Some(DarknetDiou::new(
            config.iou_threshold,
            DARKNET_GREEDY_EXPONENT,
        )),
        NmsMethod::Greedy | NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. } => None,
    };
    let class = |k: &u64| candidates.get(index_of(*k)).map(|c| c.class_id);
    let same_bucket = |a: &u64, b: &u64| config.class_agnostic || class(a) == class(b);
    for bucket in order.keys.chunk_by(same_bucket) {
        let emitted = out.len();
        geoms.clear();
        index.clear();
        for &k in bucket {
            let i = index_of(k);
            let Some(c) = candidates.get(i) else {
                continue;
            };
            let b = match relative {
                Some((w, h)) => c.bbox.to_relative(w, h),
                None => c.bbox,
            };
            geoms.push(Geom::new(&b));
            index.push(i as u32);
        }
        fate.clear();
        fate.resize(geoms.len(), Fate::Pending);
        grid.build(geoms);
        let at = Positions { candidates, index };
        let t = config.iou_threshold;
        match config.method {
            NmsMethod::Greedy => hard(geoms, grid, fate, &Iou::new(t), limit, at, out),
            NmsMethod::Diou { .. } | NmsMethod::DarknetGreedy => {
                if let Some(c) = &diou {
                    hard(geoms, grid, fate, c, limit, at, out);
                }
            }
            NmsMethod::WeightedDiou { weighting, .. } => {
                if let Some(c) = &diou {
                    let mut sink = WeightedSink::new(at, weighting, out);
                    greedy::suppress(geoms, grid, fate, c, limit, &mut sink);
                }
            }
            NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. } => {
                let decay = match config.method {
                    NmsMethod::SoftGaussian { sigma } => Decay::Gaussian { sigma },
                    _ => Decay::Linear { n_t: t },
                };
                let scores = index
                    .iter()
                    .map(|&i| candidates.get(i as usize).map_or(0.0, |c| c.score));
                let state = SoftState {
                    fate,
                    current,
                    heap,
                };
                soft::soft_nms(
                    geoms,
                    grid,
                    scores,
                    index,
                    state,
                    decay,
                    config.score_threshold,
                    limit,
                    |pos, score| {
                        if let Some((index, c)) = at.candidate(pos) {
                            out.push(KeptCandidate {
                                bbox: c.bbox,
                                score,
                                class_id: c.class_id,
                                index,
                            });
                        }
                    },
                );
            }
        }
        buckets_with_output += usize::from(out.len() > emitted);
    }
    // Each bucket emitted its detections in (score desc, index) order; merge the runs.
    if buckets_with_output > 1 {
        order.sort_detections(out, merged);
    }
    out.truncate(limit);
    Ok(())
}

/// Maps a bucket position to its input index and candidate.
#[derive(Clone, Copy)]
pub(crate) struct Positions<'a> {
    candidates: &'a [Candidate],
    index: &'a [u32],
}

impl<'a> Positions<'a> {
    #[inline]
    pub(crate) fn candidate(&self, pos: usize) -> Option<(usize, &'a Candidate)> {
        let i = *self.index.get(pos)? as usize;
        Some((i, self.candidates.get(i)?))
    }
}

/// Emits each kept box unchanged.
struct KeepSink<'a> {
    at: Positions<'a>,
    out: &'a mut Vec<KeptCandidate>,
}

impl Sink for KeepSink<'_> {
    fn begin(&mut self, pos: usize) {
        if let Some((index, c)) = self.at.candidate(pos) {
            self.out.push(KeptCandidate {
                bbox: c.bbox,
                score: c.score,
                class_id: c.class_id,
                index,
            });
        }
    }

    fn absorb(&mut self, _kept: usize, _gone: usize) {}

    fn end(&mut self, _pos: usize) {}
}

fn hard<C: Criterion>(
    geoms: &[Geom],
    grid: &mut Grid,
    fate: &mut [Fate],
    criterion: &C,
    limit: usize,
    at: Positions<'_>,
    out: &mut Vec<KeptCandidate>,
) {
    greedy::suppress(
        geoms,
        grid,
        fate,
        criterion,
        limit,
        &mut KeepSink { at, out },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbox::{BBox, BoxDefect};
    use crate::config::{InvalidInput, Weighting};
    use alloc::vec;

    fn c(x0: f32, y0: f32, x1: f32, y1: f32, score: f32, class: usize) -> Candidate {
        Candidate::new(BBox::new(x0, y0, x1, y1), score, class)
    }

    /// One of each rule family.
    const METHODS: [NmsMethod; 5] = [
        NmsMethod::Greedy,
        NmsMethod::DarknetGreedy,
        NmsMethod::Diou { beta: 1.0 },
        NmsMethod::SoftGaussian { sigma: 0.5 },
        NmsMethod::weighted_diou(),
    ];

    fn is_soft(m: NmsMethod) -> bool {
        matches!(m, NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. })
    }

    fn run(cands: &[Candidate], config: &NmsConfig) -> Vec<KeptCandidate> {
        match nms(cands, config) {
            Ok(d) => d,
            Err(e) => panic!("{e}"),
        }
    }

    fn indices(d: &[KeptCandidate]) -> Vec<usize> {
        d.iter().map(|d| d.index).collect()
    }

    fn close(a: &BBox, b: &BBox) -> bool {
        [
            (a.xmin, b.xmin),
            (a.ymin, b.ymin),
            (a.xmax, b.xmax),
            (a.ymax, b.ymax),
        ]
        .iter()
        .all(|(u, v)| (u - v).abs() < 1e-4)
    }

    /// The closed-form case: three overlapping boxes, two above the score threshold.
    /// The third (0.2 <= 0.25) takes no part, so the output is the mean of the first two.
    fn three_boxes() -> [Candidate; 3] {
        [
            c(10.0, 10.0, 50.0, 90.0, 0.9, 0),
            c(12.0, 8.0, 54.0, 86.0, 0.6, 0),
            c(11.0, 12.0, 49.0, 92.0, 0.2, 0),
        ]
    }

    #[test]
    fn weighted_mean_of_the_two_boxes_above_threshold() {
        let config = NmsConfig::with_method(NmsMethod::weighted_diou());
        let d = run(&three_boxes(), &config);
        assert_eq!(indices(&d), [0]);
        // ((10 + 12) / 2, (10 + 8) / 2, (50 + 54) / 2, (90 + 86) / 2)
        assert!(
            close(&d[0].bbox, &BBox::new(11.0, 9.0, 52.0, 88.0)),
            "{d:?}"
        );
        assert_eq!(d[0].score, 0.9);
        // The kept set is DarknetGreedy's (beta 0.6), the box the mean.
        let plain = run(
            &three_boxes(),
            &NmsConfig::with_method(NmsMethod::DarknetGreedy),
        );
        assert_eq!(indices(&plain), [0]);
        assert_eq!(plain[0].bbox, three_boxes()[0].bbox);
    }

    #[test]
    fn confidence_weighted_mean() {
        let config = NmsConfig::with_method(NmsMethod::WeightedDiou {
            weighting: Weighting::ConfidenceWeighted,
            beta: 0.6,
        });
        let d = run(&three_boxes(), &config);
        // (0.9 * 10 + 0.6 * 12) / 1.5 = 10.8, (0.9 * 10 + 0.6 * 8) / 1.5 = 9.2,
        // (0.9 * 50 + 0.6 * 54) / 1.5 = 51.6, (0.9 * 90 + 0.6 * 86) / 1.5 = 88.4.
        assert!(
            close(&d[0].bbox, &BBox::new(10.8, 9.2, 51.6, 88.4)),
            "{d:?}"
        );
    }

    #[test]
    fn lowering_the_threshold_brings_the_third_box_in() {
        let config = NmsConfig {
            score_threshold: 0.1,
            ..NmsConfig::with_method(NmsMethod::weighted_diou())
        };
        let d = run(&three_boxes(), &config);
        assert!(
            close(&d[0].bbox, &BBox::new(11.0, 10.0, 51.0, 268.0 / 3.0)),
            "{d:?}"
        );
    }

    #[test]
    fn per_class_and_agnostic() {
        let same = [
            c(0.0, 0.0, 10.0, 10.0, 0.9, 0),
            c(0.0, 0.0, 10.0, 10.0, 0.8, 1),
            c(0.5, 0.0, 10.5, 10.0, 0.7, 0),
        ];
        for method in METHODS.into_iter().filter(|m| !is_soft(*m)) {
            let per = run(&same, &NmsConfig::with_method(method));
            assert_eq!(indices(&per), [0, 1], "{method}");
            let agn = NmsConfig {
                class_agnostic: true,
                ..NmsConfig::with_method(method)
            };
            assert_eq!(indices(&run(&same, &agn)), [0], "{method}");
        }
    }

    #[test]
    fn exact_ties_go_to_the_lower_index() {
        let tied = [
            c(0.0, 0.0, 10.0, 10.0, 0.5, 0),
            c(1.0, 0.0, 11.0, 10.0, 0.5, 0),
            c(100.0, 0.0, 110.0, 10.0, 0.5, 0),
        ];
        for method in [NmsMethod::Greedy, NmsMethod::SoftLinear] {
            let d = run(&tied, &NmsConfig::with_method(method));
            assert_eq!(d.first().map(|d| d.index), Some(0), "{method}");
            assert!(
                d.iter()
                    .all(|d| d.index != 1 || method == NmsMethod::SoftLinear)
            );
        }
    }

    #[test]
    fn max_detections_and_empty_inputs() {
        let cands = [
            c(0.0, 0.0, 1.0, 1.0, 0.3, 0),
            c(5.0, 5.0, 6.0, 6.0, 0.9, 1),
            c(9.0, 9.0, 10.0, 10.0, 0.6, 0),
        ];
        let top = |k| {
            let config = NmsConfig {
                max_detections: Some(k),
                ..NmsConfig::default()
            };
            indices(&run(&cands, &config))
        };
        assert_eq!(top(0), [] as [usize; 0]);
        assert_eq!(top(1), [1]);
        assert_eq!(top(2), [1, 2]);
        assert_eq!(top(9), [1, 2, 0]);
        assert!(run(&[], &NmsConfig::default()).is_empty());
        let below = [
            c(0.0, 0.0, 1.0, 1.0, 0.25, 0),
            c(0.0, 0.0, 1.0, 1.0, -3.0, 0),
        ];
        assert!(run(&below, &NmsConfig::default()).is_empty());
    }

    #[test]
    fn zero_area_boxes_are_kept_and_suppress_nothing() {
        let cands = [
            c(5.0, 5.0, 5.0, 5.0, 0.9, 0),
            c(0.0, 0.0, 10.0, 10.0, 0.8, 0),
            c(5.0, 0.0, 5.0, 10.0, 0.7, 0),
        ];
        for method in METHODS {
            let config = NmsConfig {
                iou_threshold: 0.0,
                ..NmsConfig::with_method(method)
            };
            let d = run(&cands, &config);
            assert_eq!(indices(&d), [0, 1, 2], "{method}");
            assert!(d.iter().all(|d| d.score == cands[d.index].score));
        }
    }

    #[test]
    fn invalid_candidates_are_rejected_or_skipped() {
        let good = c(0.0, 0.0, 1.0, 1.0, 0.9, 0);
        let cases = [
            (
                c(0.0, 0.0, 1.0, 1.0, f32::NAN, 0),
                NmsError::InvalidScore {
                    index: 1,
                    score: f32::NAN,
                },
            ),
            (
                c(2.0, 0.0, 1.0, 1.0, 0.9, 0),
                NmsError::InvalidBox {
                    index: 1,
                    bbox: BBox::new(2.0, 0.0, 1.0, 1.0),
                    defect: BoxDefect::Inverted,
                },
            ),
            (
                c(0.0, f32::INFINITY, 1.0, 1.0, 0.9, 0),
                NmsError::InvalidBox {
                    index: 1,
                    bbox: BBox::new(0.0, f32::INFINITY, 1.0, 1.0),
                    defect: BoxDefect::NonFinite,
                },
            ),
            (
                // Invalid even though below the score threshold.
                c(0.0, 0.0, 1e19, 1.0, 0.01, 0),
                NmsError::InvalidBox {
                    index: 1,
                    bbox: BBox::new(0.0, 0.0, 1e19, 1.0),
                    defect: BoxDefect::OutOfRange,
                },
            ),
        ];
        for (bad, want) in cases {
            let cands = [good, bad, good];
            match nms(&cands, &NmsConfig::default()) {
                // NaN != NaN: compare the variant and index for the score case.
                Err(NmsError::InvalidScore { index, score }) => {
                    assert!(matches!(want, NmsError::InvalidScore { .. }));
                    assert_eq!(index, 1);
                    assert!(score.is_nan());
                }
                other => assert_eq!(other, Err(want)),
            }
            let skip = NmsConfig {
                invalid_input: InvalidInput::Skip,
                ..NmsConfig::default()
            };
            assert_eq!(indices(&run(&cands, &skip)), [0]);
        }
    }

    #[test]
    fn darknet_multilabel_box_keeps_both_classes() {
        // Box 0 is a "dog" 0.9 and a "cat" 0.6 (darknet's dog.jpg case); box 1, nearly the same,
        // is a "cat" 0.8. Per class: dog keeps box 0; cat keeps box 1, which suppresses box 0's
        // cat entry, exactly as diounms_sort zeroes dets[0].prob[cat].
        let dets = [
            (BBox::new(100.0, 200.0, 300.0, 400.0), [0.9f32, 0.6]),
            (BBox::new(102.0, 198.0, 304.0, 401.0), [0.1, 0.8]),
        ];
        let mut cands = Vec::new();
        let mut origin = Vec::new();
        for (d, (b, p)) in dets.iter().enumerate() {
            for cand in crate::expand_multilabel(*b, p, 0.25) {
                origin.push((d, cand.class_id));
                cands.push(cand);
            }
        }
        assert_eq!(origin, [(0, 0), (0, 1), (1, 1)]);
        let config = match NmsConfig::darknet("greedynms", 0.6, (768.0, 576.0)) {
            Ok(c) => c,
            Err(e) => panic!("{e}"),
        };
        let kept: Vec<_> = run(&cands, &config)
            .iter()
            .map(|d| origin[d.index])
            .collect();
        assert_eq!(kept, [(0, 0), (1, 1)]);
    }

    #[test]
    fn scratch_reuse_matches_fresh_runs() {
        let mut scratch = NmsScratch::default();
        let mut out = vec![];
        let big: Vec<Candidate> = (0..300)
            .map(|i| {
                let x = (i % 20) as f32 * 7.0;
                let y = (i / 20) as f32 * 9.0;
                c(
                    x,
                    y,
                    x + 12.0,
                    y + 15.0,
                    0.3 + (i % 17) as f32 * 0.04,
                    i % 2,
                )
            })
            .collect();
        for method in [
            NmsMethod::Greedy,
            NmsMethod::SoftGaussian { sigma: 0.5 },
            NmsMethod::weighted_diou(),
        ] {
            for cands in [&big[..], &three_boxes()[..], &big[..50]] {
                let config = NmsConfig::with_method(method);
                assert!(nms_into(cands, &config, &mut scratch, &mut out).is_ok());
                assert_eq!(out, run(cands, &config));
            }
        }
        // A failing call leaves `out` empty.
        let bad = NmsConfig {
            iou_threshold: 2.0,
            ..NmsConfig::default()
        };
        assert!(nms_into(&big, &bad, &mut scratch, &mut out).is_err());
        assert!(out.is_empty());
    }
}

//! The entry point and the per-bucket driver.
//!
//! 1. Validate the config and every candidate; keep those with `score > score_threshold`
//!    (`O(n)`).
//! 2. Sort them once by `(class, score descending, input index)` packed in one `u128` key
//!    (`O(n log n)`); each class is then a contiguous bucket already in score order (one
//!    bucket for class-agnostic runs).
//! 3. Per bucket: precompute each box's geometry (area, centre; relative coordinates for the
//!    DIoU rules when `reference_size` is set), index the bucket in a spatial [`Grid`], and run
//!    the method, which only ever examines boxes that can overlap the kept one.
//! 4. Sort the survivors by `(score descending, input index)` and apply `max_detections`.

mod diou;
mod greedy;
mod grid;
mod soft;
mod weighted;

use alloc::collections::BinaryHeap;
use alloc::vec::Vec;

use self::diou::DarknetDiou;
use self::greedy::{Criterion, Fate, Iou, Sink};
use self::grid::Grid;
use self::soft::{Decay, SoftState};
use self::weighted::WeightedSink;
use crate::bbox::{DARKNET_GREEDY_EXPONENT, Geom};
use crate::candidate::{Candidate, Detection};
use crate::config::{InvalidInput, NmsConfig, NmsMethod};
use crate::error::NmsError;

/// Reusable working memory for [`nms_into`], so that a per-frame pipeline allocates only while
/// its candidate counts grow. Holds no results; any scratch works with any call.
#[derive(Debug, Default)]
pub struct NmsScratch {
    keys: Vec<u128>,
    geoms: Vec<Geom>,
    index: Vec<u32>,
    fate: Vec<Fate>,
    grid: Grid,
    current: Vec<f32>,
    heap: BinaryHeap<soft::Entry>,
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
/// [`InvalidInput::Skip`]); [`NmsError::TooManyCandidates`] beyond `u32::MAX` candidates.
pub fn nms(candidates: &[Candidate], config: &NmsConfig) -> Result<Vec<Detection>, NmsError> {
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
    out: &mut Vec<Detection>,
) -> Result<(), NmsError> {
    out.clear();
    config.validate()?;
    select(candidates, config, &mut scratch.keys)?;
    let limit = config.max_detections.unwrap_or(usize::MAX);
    if limit == 0 {
        return Ok(());
    }
    let NmsScratch {
        keys,
        geoms,
        index,
        fate,
        grid,
        current,
        heap,
    } = scratch;
    let relative = match config.method {
        NmsMethod::Diou { .. } | NmsMethod::DarknetGreedy | NmsMethod::WeightedDiou { .. } => {
            config.reference_size
        }
        NmsMethod::Greedy | NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. } => None,
    };
    for bucket in keys.chunk_by(|a, b| a >> 64 == b >> 64) {
        geoms.clear();
        index.clear();
        for &k in bucket {
            // The low 32 bits are the input index (see `select`).
            let i = k as u32;
            let Some(c) = candidates.get(i as usize) else {
                continue;
            };
            let b = match relative {
                Some((w, h)) => c.bbox.to_relative(w, h),
                None => c.bbox,
            };
            geoms.push(Geom::new(&b));
            index.push(i);
        }
        fate.clear();
        fate.resize(geoms.len(), Fate::Pending);
        grid.build(geoms);
        let at = Positions { candidates, index };
        let t = config.iou_threshold;
        match config.method {
            NmsMethod::Greedy => hard(geoms, grid, fate, &Iou { threshold: t }, limit, at, out),
            NmsMethod::Diou { beta } => {
                let c = DarknetDiou {
                    threshold: t,
                    exponent: f64::from(beta),
                };
                hard(geoms, grid, fate, &c, limit, at, out);
            }
            NmsMethod::DarknetGreedy => {
                let c = DarknetDiou {
                    threshold: t,
                    exponent: DARKNET_GREEDY_EXPONENT,
                };
                hard(geoms, grid, fate, &c, limit, at, out);
            }
            NmsMethod::WeightedDiou { weighting, beta } => {
                let c = DarknetDiou {
                    threshold: t,
                    exponent: f64::from(beta),
                };
                let mut sink = WeightedSink::new(at, weighting, out);
                greedy::suppress(geoms, grid, fate, &c, limit, &mut sink);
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
                            out.push(Detection {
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
    }
    out.sort_unstable_by(|a, b| b.score.total_cmp(&a.score).then(a.index.cmp(&b.index)));
    out.truncate(limit);
    Ok(())
}

/// Validates every candidate and collects the sort keys of those above the score threshold:
/// `class << 64 | !score_bits << 32 | index` (0 for the class when class-agnostic). Scores that
/// pass are `> threshold >= 0`, i.e. positive finite, whose IEEE bits order like the values, so
/// ascending keys are class ascending, score descending, index ascending.
fn select(
    candidates: &[Candidate],
    config: &NmsConfig,
    keys: &mut Vec<u128>,
) -> Result<(), NmsError> {
    keys.clear();
    if candidates.len() > u32::MAX as usize {
        return Err(NmsError::TooManyCandidates {
            count: candidates.len(),
            max: u32::MAX as usize,
        });
    }
    for (index, c) in candidates.iter().enumerate() {
        let defect = if !c.score.is_finite() {
            Some(NmsError::InvalidScore {
                index,
                score: c.score,
            })
        } else {
            c.bbox.validate().err().map(|defect| NmsError::InvalidBox {
                index,
                bbox: c.bbox,
                defect,
            })
        };
        if let Some(e) = defect {
            match config.invalid_input {
                InvalidInput::Reject => {
                    keys.clear();
                    return Err(e);
                }
                InvalidInput::Skip => continue,
            }
        }
        if !(c.score > config.score_threshold) {
            continue;
        }
        let class = if config.class_agnostic {
            0
        } else {
            c.class_id as u64
        };
        keys.push(
            (u128::from(class) << 64) | (u128::from(!c.score.to_bits()) << 32) | index as u128,
        );
    }
    keys.sort_unstable();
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
    out: &'a mut Vec<Detection>,
}

impl Sink for KeepSink<'_> {
    fn begin(&mut self, pos: usize) {
        if let Some((index, c)) = self.at.candidate(pos) {
            self.out.push(Detection {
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
    grid: &Grid,
    fate: &mut [Fate],
    criterion: &C,
    limit: usize,
    at: Positions<'_>,
    out: &mut Vec<Detection>,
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

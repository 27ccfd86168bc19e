//! What the `nms` fuzz target does with one input, shared by the fuzz target
//! (`fuzz/fuzz_targets/nms.rs` includes this file) and the replay test
//! (`tests/hostile_inputs.rs`). A panic is a bug.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]
// `!(x > t)` is deliberate, as in the crate root: the exact negation of the rule `IoU > t`.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use lifebuoy_postprocess::{
    BBox, Candidate, InvalidInput, NmsConfig, NmsMethod, NmsScratch, Weighting, nms, nms_into,
};

/// Reads the fuzz input front to back; an exhausted input reads as zeros.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }

    fn raw_f32(&mut self) -> f32 {
        f32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }

    /// Mostly `lo + (b / 255) (hi - lo)`; one time in eight, any `f32` bit pattern (NaN, inf,
    /// negative, huge).
    fn f32_in(&mut self, lo: f32, hi: f32) -> f32 {
        let mode = self.u8();
        if mode & 7 == 7 {
            self.raw_f32()
        } else {
            lo + f32::from(self.u8()) / 255.0 * (hi - lo)
        }
    }

    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// Decodes a config and up to 4096 candidates from the bytes.
pub fn decode(data: &[u8]) -> (NmsConfig, Vec<Candidate>) {
    let mut b = Bytes(data);
    let weighting = if b.u8() & 1 == 0 {
        Weighting::Mean
    } else {
        Weighting::ConfidenceWeighted
    };
    let method = match b.u8() % 6 {
        0 => NmsMethod::Greedy,
        1 => NmsMethod::Diou {
            beta: b.f32_in(0.0, 2.0),
        },
        2 => NmsMethod::DarknetGreedy,
        3 => NmsMethod::SoftLinear,
        4 => NmsMethod::SoftGaussian {
            sigma: b.f32_in(0.0, 2.0),
        },
        _ => NmsMethod::WeightedDiou {
            weighting,
            beta: b.f32_in(0.0, 2.0),
        },
    };
    let flags = b.u8();
    let iou_threshold = b.f32_in(0.0, 1.0);
    let score_threshold = b.f32_in(0.0, 1.0);
    let max_detections = (flags & 2 != 0).then(|| usize::from(b.u8()));
    let reference_size = (flags & 4 != 0).then(|| (b.f32_in(1.0, 2000.0), b.f32_in(1.0, 2000.0)));
    let config = NmsConfig {
        method,
        iou_threshold,
        score_threshold,
        class_agnostic: flags & 1 != 0,
        max_detections,
        reference_size,
        invalid_input: if flags & 8 != 0 {
            InvalidInput::Skip
        } else {
            InvalidInput::Reject
        },
    };
    let mut candidates = Vec::new();
    while !b.is_empty() && candidates.len() < 4096 {
        let x = b.f32_in(-50.0, 500.0);
        let y = b.f32_in(-50.0, 500.0);
        let w = b.f32_in(-5.0, 200.0);
        let h = b.f32_in(-5.0, 200.0);
        let score = b.f32_in(0.0, 1.0);
        let class_id = usize::from(b.u8() & 3);
        candidates.push(Candidate::new(
            BBox::new(x, y, x + w, y + h),
            score,
            class_id,
        ));
    }
    (config, candidates)
}

fn finite(b: &BBox) -> bool {
    [b.xmin, b.ymin, b.xmax, b.ymax]
        .iter()
        .all(|v| v.is_finite())
}

/// Target `nms`: any config and candidates through [`nms`]: a typed error or detections that
/// are finite, sorted, within `max_detections`, refer to real candidates of the same class, and
/// equal what [`nms_into`] gives with a reused scratch.
pub fn nms_target(data: &[u8]) {
    let (config, candidates) = decode(data);
    let Ok(kept) = nms(&candidates, &config) else {
        return;
    };
    let soft = matches!(
        config.method,
        NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. }
    );
    let weighted = matches!(config.method, NmsMethod::WeightedDiou { .. });
    if let Some(max) = config.max_detections {
        assert!(kept.len() <= max);
    }
    for d in &kept {
        let c = candidates.get(d.index).expect("index of a real candidate");
        assert!(d.score.is_finite() && finite(&d.bbox), "{d:?}");
        assert!(d.score > config.score_threshold, "{d:?} {config:?}");
        assert_eq!(d.class_id, c.class_id);
        assert!(c.bbox.validate().is_ok() && c.score.is_finite(), "{c:?}");
        if !soft {
            assert_eq!(d.score, c.score);
        }
        if !weighted {
            assert_eq!(d.bbox, c.bbox);
        }
    }
    for pair in kept.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        assert!(
            a.score > b.score || (a.score == b.score && a.index < b.index),
            "order: {a:?} before {b:?}"
        );
    }
    if config.invalid_input == InvalidInput::Reject {
        assert!(
            candidates
                .iter()
                .all(|c| c.bbox.validate().is_ok() && c.score.is_finite())
        );
    }
    // Greedy IoU: no two kept boxes of one pool overlap by more than the threshold.
    if config.method == NmsMethod::Greedy && kept.len() <= 512 {
        for (i, a) in kept.iter().enumerate() {
            for b in &kept[i + 1..] {
                if config.class_agnostic || a.class_id == b.class_id {
                    assert!(
                        !(a.bbox.iou(&b.bbox) > config.iou_threshold),
                        "{a:?} and {b:?} both kept"
                    );
                }
            }
        }
    }
    let mut scratch = NmsScratch::default();
    let mut again = Vec::new();
    nms_into(&candidates, &config, &mut scratch, &mut again).expect("same input, same answer");
    nms_into(&candidates, &config, &mut scratch, &mut again).expect("same input, same answer");
    assert_eq!(again, kept);
}

//! Hostile NMS inputs: the committed corpus (`tests/hostile/nms/`, replayed through the fuzz
//! target's harness) and hand-written cases with their exact errors. `HOSTILE_INPUTS.md` at
//! the repository root tabulates them; `--nocapture` prints them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "hostile/harness.rs"]
mod harness;

use lifebuoy_test_support::replay;

use std::time::{Duration, Instant};

use lifebuoy_postprocess::{
    BBox, BoxDefect, Candidate, InvalidInput, NmsConfig, NmsError, NmsMethod, nms,
};

#[test]
fn replay_nms_corpus() {
    replay!("nms", harness::nms_target);
}

fn nms_err(case: &str, candidates: &[Candidate], config: &NmsConfig) -> NmsError {
    let err = nms(candidates, config).unwrap_err();
    println!("CASE {case}: {err}");
    err
}

const GOOD: Candidate = Candidate::new(BBox::new(0.0, 0.0, 10.0, 10.0), 0.9, 0);

#[test]
fn hostile_candidates_and_configs() {
    let config = NmsConfig::default();
    let nan_box = Candidate::new(BBox::new(0.0, f32::NAN, 1.0, 1.0), 0.9, 0);
    assert!(matches!(
        nms_err("nms NaN coordinate", &[GOOD, nan_box], &config),
        NmsError::InvalidBox {
            index: 1,
            bbox,
            defect: BoxDefect::NonFinite
        } if bbox.ymin.is_nan()
    ));
    let huge = Candidate::new(BBox::new(0.0, 0.0, 1e30, 1.0), 0.9, 0);
    assert_eq!(
        nms_err("nms coordinate 1e30", &[huge], &config),
        NmsError::InvalidBox {
            index: 0,
            bbox: huge.bbox,
            defect: BoxDefect::OutOfRange
        }
    );
    let inverted = Candidate::new(BBox::new(5.0, 0.0, 1.0, 1.0), 0.9, 0);
    assert_eq!(
        nms_err("nms inverted box", &[inverted], &config),
        NmsError::InvalidBox {
            index: 0,
            bbox: inverted.bbox,
            defect: BoxDefect::Inverted
        }
    );
    let inf_score = Candidate::new(GOOD.bbox, f32::INFINITY, 0);
    assert_eq!(
        nms_err("nms infinite score", &[inf_score], &config),
        NmsError::InvalidScore {
            index: 0,
            score: f32::INFINITY
        }
    );
    // Skipping leaves them out.
    let skip = NmsConfig {
        invalid_input: InvalidInput::Skip,
        ..config
    };
    let kept = nms(&[nan_box, huge, inverted, inf_score, GOOD], &skip).unwrap();
    assert_eq!(kept.len(), 1);
    assert_eq!(kept[0].index, 4);
    let bad = |c: NmsConfig| nms(&[GOOD], &c).unwrap_err();
    let err = bad(NmsConfig {
        iou_threshold: f32::NAN,
        ..config
    });
    println!("CASE nms NaN iou_threshold: {err}");
    assert!(matches!(
        err,
        NmsError::InvalidParameter {
            name: "iou_threshold",
            ..
        }
    ));
    let err = bad(NmsConfig {
        method: NmsMethod::SoftGaussian { sigma: 0.0 },
        ..config
    });
    println!("CASE nms sigma 0: {err}");
    assert!(matches!(
        err,
        NmsError::InvalidParameter { name: "sigma", .. }
    ));
    let err = bad(NmsConfig {
        reference_size: Some((0.0, 480.0)),
        ..config
    });
    println!("CASE nms reference size 0: {err}");
    assert!(matches!(
        err,
        NmsError::InvalidParameter {
            name: "reference_size.0",
            ..
        }
    ));
}

#[test]
fn worst_case_candidate_sets_finish() {
    // 20k identical boxes (one survives per class) and 5k crossing bars, each overlapping
    // half of the others without suppressing any (the O(m k) worst case), for every method.
    let same: Vec<Candidate> = (0..20_000)
        .map(|i| {
            Candidate::new(
                BBox::new(10.0, 10.0, 50.0, 90.0),
                0.3 + (i % 7) as f32 * 0.1,
                i % 3,
            )
        })
        .collect();
    let nested: Vec<Candidate> = (0..5_000)
        .map(|i| {
            let at = (i / 2) as f32 * 10.0;
            let bar = if i % 2 == 0 {
                BBox::new(0.0, at, 25_000.0, at + 10.0)
            } else {
                BBox::new(at, 0.0, at + 10.0, 25_000.0)
            };
            Candidate::new(bar, 0.9, 0)
        })
        .collect();
    let methods = [
        NmsMethod::Greedy,
        NmsMethod::DarknetGreedy,
        NmsMethod::Diou { beta: 0.6 },
        NmsMethod::SoftLinear,
        NmsMethod::SoftGaussian { sigma: 0.5 },
        NmsMethod::weighted_diou(),
    ];
    let started = Instant::now();
    for method in methods {
        let config = NmsConfig::with_method(method);
        let kept = nms(&same, &config).unwrap();
        assert!(kept.iter().all(|d| d.score.is_finite()));
        if !matches!(
            method,
            NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. }
        ) {
            assert_eq!(kept.len(), 3, "{method}");
        }
        let kept = nms(&nested, &config).unwrap();
        assert!(kept.iter().all(|d| d.score.is_finite()));
        assert_eq!(kept.len(), 5_000, "{method}");
    }
    assert!(started.elapsed() < Duration::from_secs(120));
}

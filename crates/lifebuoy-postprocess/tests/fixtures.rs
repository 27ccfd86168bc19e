//! The committed reference fixtures (written by `tools/gen_nms_fixtures.py`; see its docstring
//! for what each file holds and how the comparison is made apples to apples).
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use common::{Case, load};
use lifebuoy_postprocess::{NmsConfig, NmsMethod, nms};

const TOL: f64 = 1e-6;

/// Runs every case of a fixture file: kept indices in output order, scores to 1e-6.
/// Returns the cases.
fn check_file(file: &str) -> Vec<Case> {
    let cases = load(file);
    for case in &cases {
        let got = nms(&case.cands, &case.nms_config()).expect("valid fixture");
        let got: Vec<(usize, f64)> = got.iter().map(|d| (d.index, f64::from(d.score))).collect();
        let gi: Vec<usize> = got.iter().map(|p| p.0).collect();
        let wi: Vec<usize> = case.expect.iter().map(|p| p.0).collect();
        assert_eq!(gi, wi, "{}: kept indices", case.name);
        for ((i, g), (_, w)) in got.iter().zip(&case.expect) {
            assert!(
                (g - w).abs() <= TOL,
                "{}: candidate {i}: score {g} vs reference {w}",
                case.name
            );
        }
    }
    cases
}

#[test]
fn ensemble_boxes_nms() {
    check_file("ensemble_nms.txt");
}

#[test]
fn ensemble_boxes_soft_nms_linear_and_gaussian() {
    let cases = check_file("ensemble_soft.txt");
    for method in ["soft-linear", "soft-gaussian"] {
        assert!(
            cases.iter().any(|c| c.config["method"] == method),
            "{method}"
        );
    }
}

/// torchvision returns indices by decreasing score: the same order as ours.
#[test]
fn torchvision_batched_nms_order() {
    check_file("torchvision_batched.txt");
}

/// Darknet detections: expand the multi-label boxes, run per-class NMS, compare the surviving
/// `(detection, class, prob)` with the transcription of darknet's `diounms_sort` / `do_nms_sort`.
#[test]
fn darknet_box_c_transcription() {
    let cases = load("darknet.txt");
    for case in &cases {
        let mut config = case.nms_config();
        // The method the cfg's nms_kind selects must be the fixture's.
        let from_kind = NmsMethod::from_darknet_nms_kind(&case.config["kind"], case.get("beta"))
            .expect("known kind");
        assert_eq!(from_kind, config.method, "{}", case.name);
        if let Some(size) = config.reference_size {
            let darknet =
                NmsConfig::darknet(&case.config["kind"], case.get("beta"), size).expect("config");
            assert_eq!(darknet, config, "{}: NmsConfig::darknet", case.name);
        }
        config.score_threshold = case.get("score");
        let (cands, origin) = case.multilabel(config.score_threshold);
        let got = nms(&cands, &config).expect("valid fixture");
        let mut got: Vec<(usize, usize, f64)> = got
            .iter()
            .map(|d| {
                let (det, class) = origin[d.index];
                (det, class, f64::from(d.score))
            })
            .collect();
        got.sort_by_key(|g| (g.0, g.1));
        let mut want = case.expect_ml.clone();
        want.sort_by_key(|w| (w.0, w.1));
        let key = |v: &[(usize, usize, f64)]| v.iter().map(|x| (x.0, x.1)).collect::<Vec<_>>();
        assert_eq!(key(&got), key(&want), "{}", case.name);
        for (g, w) in got.iter().zip(&want) {
            assert!((g.2 - w.2).abs() <= TOL, "{}: {g:?} vs {w:?}", case.name);
        }
    }
    // Multi-label boxes really occur and really survive under two classes.
    let ml = cases.iter().any(|c| {
        c.expect_ml
            .iter()
            .any(|a| c.expect_ml.iter().any(|b| a.0 == b.0 && a.1 != b.1))
    });
    assert!(ml, "no box survives under two classes");
}

/// The relative-coordinate effect of darknet's DIoU on a non-square (1280x720) image: the same
/// pixel boxes give a different answer with and without the reference size, and each matches
/// the transcription of darknet run on those coordinates.
#[test]
fn darknet_relative_coordinates_matter_for_non_square_images() {
    let cases = load("darknet.txt");
    for tag in ["relative_suppresses", "relative_keeps"] {
        let rel = cases
            .iter()
            .find(|c| c.name == format!("nonsquare_{tag}_rel"))
            .expect("case");
        let pix = cases
            .iter()
            .find(|c| c.name == format!("nonsquare_{tag}_pix"))
            .expect("case");
        assert_eq!(rel.dets, pix.dets);
        assert_ne!(rel.expect_ml.len(), pix.expect_ml.len(), "{tag}");
        let run = |c: &Case| {
            let (cands, _) = c.multilabel(0.25);
            nms(&cands, &c.nms_config()).expect("valid").len()
        };
        assert_eq!(run(rel), rel.expect_ml.len(), "{tag} relative");
        assert_eq!(run(pix), pix.expect_ml.len(), "{tag} pixels");
    }
}

//! COCO mAP@[.5:.95], mAP@.5, mAP@.75 and per-class AP against pycocotools, and VOC
//! all-point AP against a transcription of py-faster-rcnn's `voc_eval`, on the fixture sets
//! of `tools/gen_eval_fixtures.py` (see that script for what the sets contain).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::Path;

use lifebuoy_eval::{
    CocoConfig, EvalImage, GroundTruth, Prediction, VocMatching, class_ids, coco_evaluate,
};
use serde::Deserialize;

#[derive(Deserialize)]
struct FixtureImage {
    /// `[class, x1, y1, x2, y2, difficult]`.
    gt: Vec<(usize, f64, f64, f64, f64, u8)>,
    /// `[class, score, x1, y1, x2, y2]`.
    dt: Vec<(usize, f64, f64, f64, f64, f64)>,
}

#[derive(Deserialize)]
struct CocoClass {
    ap: f64,
    ap50: f64,
    ap75: f64,
}

#[derive(Deserialize)]
struct CocoExpected {
    map: f64,
    map50: f64,
    map75: f64,
    per_class: BTreeMap<String, CocoClass>,
}

#[derive(Deserialize)]
struct VocExpected {
    map: f64,
    per_class: BTreeMap<String, f64>,
}

#[derive(Deserialize)]
struct Fixture {
    images: Vec<FixtureImage>,
    coco: CocoExpected,
    voc: VocExpected,
}

fn load(name: &str) -> (Vec<EvalImage>, Fixture) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    let text = std::fs::read_to_string(&path).expect("fixture");
    let fixture: Fixture = serde_json::from_str(&text).expect("fixture JSON");
    let images = fixture
        .images
        .iter()
        .map(|im| EvalImage {
            ground_truths: im
                .gt
                .iter()
                .map(|&(c, x1, y1, x2, y2, d)| GroundTruth {
                    class_id: c,
                    bbox: [x1, y1, x2, y2].into(),
                    difficult: d != 0,
                })
                .collect(),
            predictions: im
                .dt
                .iter()
                .map(|&(c, s, x1, y1, x2, y2)| Prediction::new(c, s, [x1, y1, x2, y2]))
                .collect(),
        })
        .collect();
    (images, fixture)
}

const TOL: f64 = 1e-4;

fn check_coco(name: &str) -> f64 {
    let (images, fixture) = load(name);
    let got = coco_evaluate(&images, CocoConfig::default()).unwrap();
    let want = &fixture.coco;
    let mut max_diff: f64 = 0.0;
    let mut check = |what: String, g: f64, w: f64| {
        let d = (g - w).abs();
        assert!(d <= TOL, "{name} {what}: {g} vs pycocotools {w}");
        max_diff = max_diff.max(d);
    };
    check("mAP".into(), got.map, want.map);
    check("mAP50".into(), got.map50, want.map50);
    check("mAP75".into(), got.map75, want.map75);
    let got_classes: Vec<String> = got.per_class.keys().map(|k| k.to_string()).collect();
    let want_classes: Vec<String> = want.per_class.keys().cloned().collect();
    let mut sorted = got_classes.clone();
    sorted.sort();
    assert_eq!(sorted, want_classes, "{name}: classes with ground truth");
    for (id, c) in &got.per_class {
        let w = &want.per_class[&id.to_string()];
        check(format!("class {id} AP"), c.ap, w.ap);
        check(format!("class {id} AP50"), c.ap50, w.ap50);
        check(format!("class {id} AP75"), c.ap75, w.ap75);
    }
    eprintln!("{name}: max |Rust - pycocotools| = {max_diff:e}");
    max_diff
}

#[test]
fn coco_main_equals_pycocotools() {
    let d = check_coco("coco_main.json");
    // The arithmetic is the same, in the same order but for the final means.
    assert!(d < 1e-12, "{d}");
}

#[test]
fn coco_difficult_as_ignore_equals_patched_pycocotools() {
    let d = check_coco("coco_difficult.json");
    assert!(d < 1e-12, "{d}");
}

fn check_voc(name: &str) {
    let (images, fixture) = load(name);
    let got = VocMatching::new(&images, 0.5).unwrap().average_precision();
    assert!(
        (got.map - fixture.voc.map).abs() < 1e-12,
        "{name}: {} vs {}",
        got.map,
        fixture.voc.map
    );
    assert_eq!(got.per_class.len(), fixture.voc.per_class.len());
    for (id, ap) in &got.per_class {
        let want = fixture.voc.per_class[&id.to_string()];
        assert!(
            (ap - want).abs() < 1e-12,
            "{name} class {id}: {ap} vs {want}"
        );
    }
}

#[test]
fn voc_all_point_ap_equals_the_voc_eval_transcription() {
    check_voc("coco_main.json");
    check_voc("coco_difficult.json");
}

#[test]
fn the_fixture_exercises_what_it_claims() {
    let (images, _) = load("coco_main.json");
    let ids = class_ids(&images);
    assert_eq!(ids, [0, 1, 2, 3, 4, 5, 6]);
    // Class 5 has detections only, class 6 ground truth only.
    assert!(
        images
            .iter()
            .all(|im| im.ground_truths.iter().all(|g| g.class_id != 5))
    );
    assert!(
        images
            .iter()
            .all(|im| im.predictions.iter().all(|p| p.class_id != 6))
    );
    // An image over maxDets; empty images; ties in scores.
    assert!(images.iter().any(|im| im.predictions.len() > 100));
    assert!(
        images
            .iter()
            .any(|im| im.ground_truths.is_empty() && im.predictions.is_empty())
    );
    assert!(
        images
            .iter()
            .any(|im| im.ground_truths.is_empty() && !im.predictions.is_empty())
    );
    assert!(
        images
            .iter()
            .any(|im| !im.ground_truths.is_empty() && im.predictions.is_empty())
    );
    let mut scores: Vec<f64> = images
        .iter()
        .flat_map(|im| im.predictions.iter().map(|p| p.confidence))
        .collect();
    let n = scores.len();
    scores.sort_by(f64::total_cmp);
    scores.dedup();
    assert!(
        scores.len() + 20 < n,
        "ties: {} distinct of {n}",
        scores.len()
    );
}

#[test]
fn truncation_and_tie_rules_matter_here() {
    // Without maxDets truncation the result would differ from pycocotools' on this set.
    let (images, fixture) = load("coco_main.json");
    let all = coco_evaluate(&images, CocoConfig { max_dets: 1000 }).unwrap();
    assert!((all.map - fixture.coco.map).abs() > 1e-6);
}

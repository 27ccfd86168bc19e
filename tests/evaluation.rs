//! The evaluation path of the `evaluate` example, end to end on a real model: yolo-fastest-1.1
//! on the six shared PNGs, with YOLO labels written from darknet's own detections of
//! confidence >= 0.5 (`../shared/reference/darknet/yolo-fastest-1.1.json`) and `scream.png`
//! left without a label file.
//!
//! `tests/darknet_reference.rs` shows the pipeline reproduces darknet's detections on these
//! PNGs (IoU >= 0.99998, |dconf| <= 2.2e-6), so the expected numbers follow from the labels:
//! every labelled object is found (recall 1 at 0.25), the false positives are exactly the
//! detections above 0.25 that are not labelled, each class's AP@0.5 is 1 (no unlabelled
//! detection of a class outranks a labelled one: the labels are all of its detections above
//! 0.5), and COCO's mAP@[.5:.95] is 1 up to pycocotools' `eps` (every IoU is above 0.95).
//! Identification: only `person.png` has a person (0.99), which alone passes Eq. 4 (> 0.8).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use lifebuoy_test_support as support;

use std::path::Path;

use lifebuoy::{PipelineConfig, RescuePipeline, cpu_device};
use lifebuoy_eval::{
    BinaryCounts, ClassNames, CocoConfig, EvalImage, EvaluationReport, LabelConfig, LabelFormat,
    Prediction, VocMatching, coco_evaluate, image_is_positive, load_labels, pair_by_stem,
    write_curves,
};
use serde_json::Value;

#[test]
fn yolo_fastest_on_its_own_darknet_detections() {
    let dir = std::env::temp_dir().join(format!("lifebuoy-evaluation-{}", std::process::id()));
    let (images_dir, labels_dir) = (dir.join("images"), dir.join("labels"));
    std::fs::create_dir_all(&images_dir).unwrap();
    std::fs::create_dir_all(&labels_dir).unwrap();

    let text = std::fs::read_to_string(support::shared("reference/darknet/yolo-fastest-1.1.json"))
        .unwrap();
    let frames: Value = serde_json::from_str(&text).unwrap();
    let mut labelled = 0;
    let mut reference_above_025 = 0;
    for f in frames.as_array().unwrap() {
        let stem = Path::new(f["filename"].as_str().unwrap())
            .file_stem()
            .unwrap()
            .to_string_lossy()
            .to_string();
        std::fs::copy(
            support::shared(&format!("images/{stem}.png")),
            images_dir.join(format!("{stem}.png")),
        )
        .unwrap();
        let mut lines = String::new();
        for o in f["objects"].as_array().unwrap() {
            let conf = o["confidence"].as_f64().unwrap();
            reference_above_025 += 1;
            if conf >= 0.5 {
                let r = &o["relative_coordinates"];
                lines += &format!(
                    "{} {} {} {} {}\n",
                    o["class_id"], r["center_x"], r["center_y"], r["width"], r["height"]
                );
                labelled += 1;
            }
        }
        if stem != "scream" {
            std::fs::write(labels_dir.join(format!("{stem}.txt")), lines).unwrap();
        }
    }

    let model = support::shared("models/yolo-fastest-1.1");
    let mut config = PipelineConfig::default();
    config.detect.thresh = 0.005;
    let mut pipeline = RescuePipeline::from_files(
        model.join("yolo-fastest-1.1.cfg"),
        model.join("yolo-fastest-1.1.weights"),
        Some(&model.join("coco.names")),
        config,
        &cpu_device(),
    )
    .unwrap();
    let names = pipeline.names().clone();
    let classes = ClassNames::new((0..names.len()).map(|i| names.name(i)).collect());
    let real_sizes = pipeline.config().ranging.real_sizes.clone();
    let is_part = |id: usize| real_sizes.get(&names.name(id)).is_some();

    let pairing = pair_by_stem(&images_dir, &labels_dir, LabelFormat::Yolo).unwrap();
    assert_eq!(pairing.items.len(), 6);
    assert_eq!(pairing.unlabeled().count(), 1);
    let thresh = 0.25;
    let mut images = Vec::new();
    let mut identification = BinaryCounts::default();
    let mut above = 0;
    for item in &pairing.items {
        let image = image::open(&item.image).unwrap();
        let (w, h) = (image.width(), image.height());
        let labels = load_labels(
            item,
            LabelFormat::Yolo,
            (w, h),
            &classes,
            &LabelConfig::default(),
        )
        .unwrap();
        let dets = pipeline.detect(&image).unwrap();
        let kept: Vec<_> = dets
            .iter()
            .filter(|d| f64::from(d.confidence) > thresh)
            .cloned()
            .collect();
        above += kept.len();
        let identified = pipeline.locate(w, h, &kept).unwrap().identified;
        identification.record(image_is_positive(&labels.objects, is_part), identified);
        images.push(EvalImage {
            ground_truths: labels.objects,
            predictions: dets
                .iter()
                .map(|d| Prediction::new(d.class_id, f64::from(d.confidence), d.bbox))
                .collect(),
        });
    }
    assert_eq!(
        above, reference_above_025,
        "the pipeline reproduces darknet's detections"
    );

    let matching = VocMatching::new(&images, 0.5).unwrap();
    let counts = matching.counts(thresh).unwrap();
    assert_eq!(counts.overall.tp, labelled);
    assert_eq!(counts.overall.fn_, 0);
    assert_eq!(counts.overall.fp, reference_above_025 - labelled);
    let ap = matching.average_precision();
    assert!(
        ap.per_class.values().all(|&a| a == 1.0),
        "{:?}",
        ap.per_class
    );
    assert_eq!(ap.map, 1.0);
    let coco = coco_evaluate(&images, CocoConfig::default()).unwrap();
    assert!(coco.map > 1.0 - 1e-12, "{}", coco.map);
    assert_eq!(
        identification,
        BinaryCounts {
            tp: 1,
            fp: 0,
            fn_: 0,
            tn: 5
        }
    );

    let name = |id: usize| names.name(id);
    let report = EvaluationReport::new(6, &matching, &counts, &coco, identification, &name);
    let json: Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(json["images"], 6);
    assert_eq!(json["identification"]["f1"], 1.0);
    let person = json["classes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "person")
        .unwrap();
    assert_eq!(person["class_id"], 0);
    assert_eq!(person["ap50"], 1.0);
    let files = write_curves(&dir.join("plots"), &matching, &name).unwrap();
    assert!(files.iter().all(|f| f.exists()));
    std::fs::remove_dir_all(&dir).unwrap();
}

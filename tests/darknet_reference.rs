//! End to end against darknet itself: every model in `../shared/models` on every image in
//! `../shared/images`, compared with darknet's own detections (`../shared/reference/darknet`,
//! `darknet detector test ... -thresh 0.25`).
//!
//! On the PNGs (exactly the pixels darknet's stb_image decoder produced from the JPEGs) every
//! reference object must be found — same class, IoU >= 0.9999 — with |confidence difference|
//! <= 2e-5, and no detection above 0.27 may be missing from the reference. Measured on
//! 2026-12-15 (flex backend, x86-64 AVX-512): 95 objects, max |dconf| 2.7e-6, min IoU 0.99998.
//! The bounds sit within 10x of the measured figures, so a regression of 10x fails; they hold
//! the f32 summation-order differences between the AVX-512 and portable (aarch64) kernels.
//!
//! On the JPEGs, decoded by the `image` crate (zune-jpeg) instead of stb_image, pixels differ by
//! a few grey levels and confidences near the 0.25 threshold may cross it; the test requires
//! every reference object above 0.30 to be found with |dconf| <= 0.03 and IoU >= 0.85, and every
//! detection of ours above 0.33 to be in the reference. Measured: 63 objects, max |dconf| 5.9e-3,
//! min IoU 0.9974, so the bounds hold a 5x margin.
//!
//! With the opt-in bf16 convolutions (`Precision::Bf16`, AMX or AVX-512 BF16) on the PNGs,
//! every reference object above 0.30 must be found with |dconf| <= 0.1 and IoU >= 0.9, and
//! every detection of ours above 0.35 must be in the reference (confidences near the 0.25
//! threshold may cross it). Measured on 2026-12-15 (AMX): 63 objects, max |dconf| 4.2e-2, min
//! IoU 0.9799; on 2026-12-23 (AVX-512 BF16, Zen 4): max |dconf| 2.83e-2, min IoU 0.97586; on
//! 2026-12-24 (Zen 4, bf16 maps between the bf16 layers, the head convolutions in bf16): max
//! |dconf| 1.18e-2, min IoU 0.98829. bf16 moves confidences by up to about 1e-2, so where
//! darknet's NMS kept one of two overlapping boxes of a class whose confidences differ by less
//! than 0.025 (a near tie, judged on our f32 boxes before NMS, which are darknet's to 3e-6),
//! bf16 may keep the other: that reference is then matched by the box it beat (within the same
//! bounds), and that box is no extra detection. With convolutions of under 32 products per
//! output in f32 too (2026-12-24, evening): 61 objects, max |dconf| 1.03e-2, min IoU 0.99154,
//! and two near ties gone the other way (yolo-fastest-1.1's class 15 on dog.png, 0.5482 against
//! 0.5397 in f32; mobilenetv2-yolov3-nano-coco's class 1 there, 0.4661 against 0.4652).
//! Where the CPU has neither the network reports f32 and the same bounds apply to it.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use std::path::Path;

use lifebuoy::postprocess::darknet_defaults::NMS_THRESHOLD;
use lifebuoy::{BBox, Detection, PipelineConfig, Precision, RescuePipeline, cpu_device};
use serde_json::Value;

struct Reference {
    class_id: usize,
    confidence: f32,
    bbox: [f32; 4],
}

fn references(model: &str) -> Vec<(String, Vec<Reference>)> {
    let text = std::fs::read_to_string(support::shared(&format!("reference/darknet/{model}.json")))
        .unwrap();
    let frames: Value = serde_json::from_str(&text).unwrap();
    frames
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let file = Path::new(f["filename"].as_str().unwrap())
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .to_string();
            let objects = f["objects"]
                .as_array()
                .unwrap()
                .iter()
                .map(|o| {
                    let r = &o["relative_coordinates"];
                    let g = |k: &str| r[k].as_f64().unwrap() as f32;
                    Reference {
                        class_id: o["class_id"].as_u64().unwrap() as usize,
                        confidence: o["confidence"].as_f64().unwrap() as f32,
                        // relative centre/size, scaled below
                        bbox: [g("center_x"), g("center_y"), g("width"), g("height")],
                    }
                })
                .collect();
            (file, objects)
        })
        .collect()
}

/// IoU of two pixel boxes, evaluated in f64 (as the evaluation crate does).
fn iou(a: BBox, b: BBox) -> f32 {
    BBox::<f64>::from(a).iou(&b.into()) as f32
}

struct Stats {
    worst_conf: f32,
    worst_iou: f32,
    objects: usize,
    /// References matched through a near tie (bf16).
    ties: usize,
}

/// Confidences within which two overlapping boxes of a class are a near tie for NMS under bf16:
/// twice the largest bf16 confidence error measured (1.18e-2), as both boxes may move, in
/// opposite directions.
const BF16_TIE: f32 = 0.025;

/// The boxes NMS had to choose between for reference box `rb` of `class`: `candidates` (our
/// f32 boxes before NMS, darknet's to 3e-6) of that class overlapping the one at `rb` by more
/// than darknet's NMS threshold (the pipeline's default), with a confidence within [`BF16_TIE`] of its.
fn near_ties(candidates: &[Detection], class: usize, rb: BBox) -> Vec<&Detection> {
    let same = |d: &&Detection| d.class_id == class;
    let Some(kept) = candidates
        .iter()
        .filter(same)
        .find(|d| iou(d.bbox, rb) >= 0.999)
    else {
        return Vec::new();
    };
    candidates
        .iter()
        .filter(same)
        .filter(|d| {
            iou(d.bbox, kept.bbox) > NMS_THRESHOLD
                && (d.confidence - kept.confidence).abs() <= BF16_TIE
        })
        .collect()
}

/// Checks one image; returns (max |dconf|, min IoU) over matched references. With
/// `candidates` (bf16 only), a reference that NMS kept over a near tie ([`near_ties`]) is also
/// matched by the box it beat, and that box is no extra detection.
fn check_image(
    what: &str,
    (dets, candidates): (&[Detection], Option<&[Detection]>),
    refs: &[Reference],
    size: (u32, u32),
    (min_ref_conf, max_dconf, min_iou, extra_above): (f32, f32, f32, f32),
    stats: &mut Stats,
) {
    let (w, h) = (size.0 as f32, size.1 as f32);
    let ref_box = |r: &Reference| {
        let [x, y, bw, bh] = r.bbox;
        BBox::new(
            (x - bw / 2.0) * w,
            (y - bh / 2.0) * h,
            (x + bw / 2.0) * w,
            (y + bh / 2.0) * h,
        )
    };
    for r in refs.iter().filter(|r| r.confidence > min_ref_conf) {
        let rb = ref_box(r);
        let matches = |target: BBox, conf: f32| {
            dets.iter()
                .filter(|d| d.class_id == r.class_id)
                .map(|d| (iou(d.bbox, target), (d.confidence - conf).abs()))
                .filter(|(i, _)| *i >= min_iou)
                .min_by(|a, b| a.1.total_cmp(&b.1))
        };
        let best = matches(rb, r.confidence);
        if best.is_none()
            && let Some(candidates) = candidates
        {
            let beaten = near_ties(candidates, r.class_id, rb)
                .into_iter()
                .find(|tie| matches(tie.bbox, tie.confidence).is_some());
            if let Some(tie) = beaten {
                stats.ties += 1;
                eprintln!(
                    "{what}: darknet's class {} conf {} kept over a near tie (conf {} in f32); \
                     ours keeps the other",
                    r.class_id, r.confidence, tie.confidence
                );
                continue;
            }
        }
        let Some((i, dconf)) = best else {
            panic!(
                "{what}: darknet's class {} conf {} at {rb:?} not found; ours: {:?}",
                r.class_id,
                r.confidence,
                dets.iter()
                    .map(|d| (d.class_id, d.confidence, d.bbox))
                    .collect::<Vec<_>>()
            );
        };
        assert!(
            dconf <= max_dconf,
            "{what}: class {} conf {} vs ours {dconf} off",
            r.class_id,
            r.confidence
        );
        stats.worst_conf = stats.worst_conf.max(dconf);
        stats.worst_iou = stats.worst_iou.min(i);
        stats.objects += 1;
    }
    for d in dets.iter().filter(|d| d.confidence > extra_above) {
        let tie_of = |r: &Reference| {
            candidates.is_some_and(|c| {
                near_ties(c, r.class_id, ref_box(r))
                    .iter()
                    .any(|t| iou(d.bbox, t.bbox) >= min_iou)
            })
        };
        let matched = refs
            .iter()
            .any(|r| r.class_id == d.class_id && (iou(d.bbox, ref_box(r)) >= min_iou || tie_of(r)));
        assert!(
            matched,
            "{what}: extra detection {} {} at {:?} not in darknet's output",
            d.class_name, d.confidence, d.bbox
        );
    }
}

fn run(extension: &str, precision: Precision, tolerances: (f32, f32, f32, f32)) {
    let device = cpu_device();
    for (name, cfg, weights, names) in support::shared_models() {
        let mut pipeline = RescuePipeline::from_files(
            &cfg,
            &weights,
            Some(&names),
            PipelineConfig::default(),
            &device,
        )
        .unwrap();
        let effective = pipeline.set_precision(precision);
        // bf16's near ties are judged on our f32 boxes before NMS (darknet's, to 3e-6).
        let mut candidates = (precision == Precision::Bf16).then(|| {
            let all = PipelineConfig {
                nms_threshold: 1.0,
                ..PipelineConfig::default()
            };
            RescuePipeline::from_files(&cfg, &weights, Some(&names), all, &device).unwrap()
        });
        assert_eq!(
            effective == precision,
            precision.is_available(),
            "{precision:?} is available here iff the network takes it"
        );
        let mut stats = Stats {
            worst_conf: 0.0,
            worst_iou: 1.0,
            objects: 0,
            ties: 0,
        };
        for (image, refs) in references(name) {
            let path = support::shared(&format!("images/{image}.{extension}"));
            let img = image::open(&path).unwrap();
            let dets = pipeline.detect(&img).unwrap();
            let all = candidates.as_mut().map(|c| c.detect(&img).unwrap());
            check_image(
                &format!("{name} on {image}.{extension}"),
                (&dets, all.as_deref()),
                &refs,
                (img.width(), img.height()),
                tolerances,
                &mut stats,
            );
        }
        let ties = if candidates.is_some() {
            format!(
                "; {} kept over near ties, matched by the box they beat",
                stats.ties
            )
        } else {
            String::new()
        };
        eprintln!(
            "{name} ({extension}, {effective:?}): {} darknet objects matched, max |dconf| {:.2e}, \
             min IoU {:.5}{ties}",
            stats.objects, stats.worst_conf, stats.worst_iou
        );
        assert!(stats.objects > 0);
    }
}

#[test]
fn png_detections_equal_darknets() {
    run("png", Precision::F32, (0.0, 2e-5, 0.9999, 0.27));
}

#[test]
fn jpeg_detections_are_close_to_darknets() {
    run("jpg", Precision::F32, (0.30, 0.03, 0.85, 0.33));
}

#[test]
fn bf16_png_detections_are_close_to_darknets() {
    run("png", Precision::Bf16, (0.30, 0.1, 0.9, 0.35));
}

//! The rescue pipeline on the public models and images: identification, bearing sign, distance
//! order, temporal correction with the own speed, batch consistency and bad inputs.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use lifebuoy::{
    Detection, NmsChoice, NmsMethodName, PipelineConfig, RescuePipeline, SpeedLevel, cpu_device,
};

fn pipeline(config: PipelineConfig) -> RescuePipeline {
    let (_, cfg, weights, names) = support::shared_models().remove(0);
    RescuePipeline::from_files(cfg, weights, Some(&names), config, &cpu_device()).unwrap()
}

fn person(dets: &[Detection]) -> &Detection {
    dets.iter()
        .filter(|d| d.class_name == "person")
        .max_by(|a, b| a.confidence.total_cmp(&b.confidence))
        .unwrap()
}

#[test]
fn person_jpg_is_identified_with_a_sane_bearing_and_distance() {
    let mut p = pipeline(PipelineConfig::default());
    let frame = image::open(support::shared("images/person.jpg")).unwrap();
    let r = p.process(&frame, 0.0, 0.1).unwrap();
    assert!(r.identified, "{r:?}");
    let person = person(&r.detections);
    assert!(person.confidence > 0.9);
    // The person stands left of the image centre (x ~ 226 of 640): negative bearing, within
    // the camera's half field of view.
    let centre = person.bbox.center().0;
    assert!(centre < 320.0);
    let bearing = r.bearing_deg.unwrap();
    assert!((-60.0..0.0).contains(&bearing), "{bearing}");
    // Eq. 6 with one person: the linear mapping of its centre.
    assert!(
        (bearing - f64::from((centre - 320.0) / 320.0 * 60.0)).abs() < 0.5,
        "{bearing}"
    );
    let d = r.distance_m.unwrap();
    assert!((3.0..30.0).contains(&d), "{d}");
    assert_eq!(
        r.command.level,
        SpeedLevel::Full,
        "beyond 10 m: full speed ({d} m)"
    );
}

#[test]
fn bigger_people_are_nearer() {
    // The same person in a crop fills more of the (narrower) frame, i.e. more of the camera's
    // field of view, so it must range nearer.
    let mut p = pipeline(PipelineConfig::default());
    let frame = image::open(support::shared("images/person.jpg")).unwrap();
    let far = p.process(&frame, 0.0, 0.1).unwrap().distance_m.unwrap();
    let crop = frame.crop_imm(120, 40, 260, 380);
    let near = p.process(&crop, 0.0, 0.1).unwrap().distance_m.unwrap();
    assert!(near < far, "crop {near} m vs full {far} m");
}

#[test]
fn the_temporal_filter_uses_the_own_speed() {
    // Eq. 11-12 with λ = 0.5: the same frame again after 1 s at 2 m/s is predicted 2 m nearer,
    // so the filtered distance is the measurement minus 1 m.
    let mut p = pipeline(PipelineConfig::default());
    let frame = image::open(support::shared("images/person.png")).unwrap();
    let first = p.process(&frame, 2.0, 1.0).unwrap();
    let second = p.process(&frame, 2.0, 1.0).unwrap();
    let raw = second.distance_m.unwrap();
    assert!((first.distance_filtered_m.unwrap() - raw).abs() < 1e-9);
    assert!(
        (second.distance_filtered_m.unwrap() - (raw - 1.0)).abs() < 1e-6,
        "{second:?}"
    );
    // No person: the filter predicts on, the command keeps the last bearing.
    let empty = image::open(support::shared("images/eagle.png")).unwrap();
    let third = p.process(&empty, 2.0, 1.0).unwrap();
    assert!(!third.identified);
    assert!(
        (third.distance_filtered_m.unwrap() - (raw - 3.0)).abs() < 1e-6,
        "{third:?}"
    );
}

#[test]
fn batch_detection_equals_single_images() {
    let p = pipeline(PipelineConfig::default());
    let a = image::open(support::shared("images/person.png")).unwrap();
    let b = image::open(support::shared("images/dog.png")).unwrap();
    let batch = p.detect_batch(&[&a, &b]).unwrap();
    let single = [p.detect(&a).unwrap(), p.detect(&b).unwrap()];
    assert_eq!(batch.len(), single.len());
    assert!(
        single.iter().all(|d| !d.is_empty()),
        "both images hold detections"
    );
    for (x, y) in batch.iter().zip(&single) {
        assert_eq!(x.len(), y.len());
        for (d, e) in x.iter().zip(y) {
            assert_eq!((d.class_id, &d.class_name), (e.class_id, &e.class_name));
            assert!((d.confidence - e.confidence).abs() < 1e-5);
            let (p, q): ([f32; 4], [f32; 4]) = (d.bbox.into(), e.bbox.into());
            assert!(p.iter().zip(q).all(|(p, q)| (p - q).abs() < 1e-3));
        }
    }
}

#[test]
fn every_nms_method_runs_and_weighted_diou_keeps_darknets_boxes() {
    let img = image::open(support::shared("images/dog.png")).unwrap();
    let darknet = pipeline(PipelineConfig::default()).detect(&img).unwrap();
    for name in NmsMethodName::ALL {
        let config = PipelineConfig {
            nms: NmsChoice::Named(name),
            ..PipelineConfig::default()
        };
        let dets = pipeline(config).detect(&img).unwrap();
        assert!(!dets.is_empty(), "{name}");
        if name == NmsMethodName::WeightedDiou {
            // Same keep/suppress decisions as darknet's greedynms (beta 0.6), boxes averaged.
            assert_eq!(dets.len(), darknet.len());
        }
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    let p = pipeline(PipelineConfig::default());
    let empty = image::DynamicImage::new_rgb8(0, 0);
    let err = p.detect(&empty).unwrap_err();
    assert!(err.to_string().contains("empty"), "{err}");
    let (_, cfg, weights, _) = support::shared_models().remove(0);
    let mut config = PipelineConfig::default();
    config.detect.thresh = f32::NAN;
    assert!(RescuePipeline::from_files(&cfg, &weights, None, config, &cpu_device()).is_err());
    let mut config = PipelineConfig::default();
    config.ranging.camera.fov_deg = 190.0;
    assert!(RescuePipeline::from_files(&cfg, &weights, None, config, &cpu_device()).is_err());
    let names = support::shared("models/yolo-fastest-1.1-body/body.names");
    let err = RescuePipeline::from_files(
        &cfg,
        &weights,
        Some(&names),
        PipelineConfig::default(),
        &cpu_device(),
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .contains("1 names for a model with 80 classes"),
        "{err}"
    );
}

#[test]
fn listed_image_extensions_are_exactly_the_decoders_formats() {
    let sorted = |list: &[&'static str]| {
        let mut v = list.to_vec();
        v.sort_unstable();
        v
    };
    assert_eq!(
        sorted(lifebuoy::eval::labels::IMAGE_EXTENSIONS),
        sorted(lifebuoy::IMAGE_EXTENSIONS)
    );
    // Every listed extension decodes (PNG for png, JPEG for the others), and a format that is
    // not listed (BMP) is refused by the decoder.
    let dir = std::env::temp_dir().join(format!("lifebuoy-ext-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let img = lifebuoy::image::DynamicImage::new_rgb8(8, 6);
    for ext in lifebuoy::IMAGE_EXTENSIONS {
        let format = if *ext == "png" {
            lifebuoy::image::ImageFormat::Png
        } else {
            lifebuoy::image::ImageFormat::Jpeg
        };
        let path = dir.join(format!("frame.{ext}"));
        img.save_with_format(&path, format).unwrap();
        let decoded = lifebuoy::decode_image_file(&path, &Default::default()).unwrap();
        assert_eq!((decoded.width(), decoded.height()), (8, 6), "{ext}");
    }
    let bmp = [
        b"BM".as_slice(),
        &[0u8; 52], // a BMP signature and a zeroed header: not PNG or JPEG
    ]
    .concat();
    assert!(lifebuoy::decode_image(&bmp, &Default::default()).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

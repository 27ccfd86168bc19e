//! Hostile label files: the committed corpora (`tests/hostile/{voc,yolo}_labels/`, replayed
//! through the fuzz targets' harness) and hand-written cases with their exact errors.
//! `HOSTILE_INPUTS.md` at the repository root tabulates them; `--nocapture` prints them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "hostile/harness.rs"]
mod harness;

use lifebuoy_test_support::replay;

use std::path::Path;
use std::time::{Duration, Instant};

use lifebuoy_eval::{BBox, ClassNames, LabelConfig, LabelErrorKind, parse_voc, parse_yolo};

#[test]
fn replay_voc_labels_corpus() {
    replay!("voc_labels", harness::voc_labels);
}

#[test]
fn replay_yolo_labels_corpus() {
    replay!("yolo_labels", harness::yolo_labels);
}

fn classes() -> ClassNames {
    ClassNames::new(["face", "hand", "arm", "person"].map(String::from).to_vec())
}

fn voc_kind(case: &str, xml: &str, size: Option<(u32, u32)>) -> LabelErrorKind {
    let err = parse_voc(
        xml,
        Path::new("x.xml"),
        size,
        &classes(),
        &LabelConfig::default(),
    )
    .unwrap_err();
    println!("CASE {case}: {err}");
    err.label_kind().unwrap().clone()
}

fn yolo_kind(case: &str, text: &str, size: (u32, u32)) -> LabelErrorKind {
    let err = parse_yolo(text, Path::new("x.txt"), size, 4, &LabelConfig::default()).unwrap_err();
    println!("CASE {case}: {err}");
    err.label_kind().unwrap().clone()
}

fn object(name: &str, b: [&str; 4]) -> String {
    format!(
        "<object><name>{name}</name><bndbox><xmin>{}</xmin><ymin>{}</ymin><xmax>{}</xmax><ymax>{}</ymax></bndbox></object>",
        b[0], b[1], b[2], b[3]
    )
}

fn annotation(size: &str, objects: &str) -> String {
    format!("<annotation><filename>a.jpg</filename>{size}{objects}</annotation>")
}

const SIZE: &str = "<size><width>640</width><height>480</height><depth>3</depth></size>";

#[test]
fn hostile_voc_files() {
    let laughs = format!(
        "<?xml version=\"1.0\"?><!DOCTYPE lolz [<!ENTITY lol \"lol\">{}]><annotation>&lol9;</annotation>",
        (1..10)
            .map(|i| format!(
                "<!ENTITY lol{i} \"{}\">",
                format!("&lol{};", i - 1).repeat(10)
            ))
            .collect::<String>()
            .replace("&lol0;", "&lol;")
    );
    assert!(matches!(
        voc_kind("voc billion laughs (DTD)", &laughs, None),
        LabelErrorKind::Malformed(_)
    ));
    let deep = format!(
        "<annotation>{}{}</annotation>",
        "<a>".repeat(100_000),
        "</a>".repeat(100_000)
    );
    // roxmltree parses without recursion: deep nesting is just a file without <size>.
    assert_eq!(
        voc_kind("voc 100k nested elements", &deep, None),
        LabelErrorKind::Missing("size")
    );
    assert!(matches!(
        voc_kind("voc not XML", "\u{0}\u{1}binary", None),
        LabelErrorKind::Malformed(_)
    ));
    assert_eq!(
        voc_kind("voc no size, image size unknown", &annotation("", ""), None),
        LabelErrorKind::Missing("size")
    );
    assert_eq!(
        voc_kind(
            "voc width 2^32",
            &annotation(
                "<size><width>4294967296</width><height>4</height></size>",
                ""
            ),
            None
        ),
        LabelErrorKind::BadNumber {
            field: "width",
            value: "4294967296".into(),
            expected: "non-negative integer"
        }
    );
    assert_eq!(
        voc_kind(
            "voc size 0x0",
            &annotation("<size><width>0</width><height>0</height></size>", ""),
            None
        ),
        LabelErrorKind::BadImageSize {
            width: 0,
            height: 0
        }
    );
    assert_eq!(
        voc_kind(
            "voc NaN coordinate",
            &annotation(SIZE, &object("face", ["NaN", "1", "2", "3"])),
            None
        ),
        LabelErrorKind::BadNumber {
            field: "xmin",
            value: "NaN".into(),
            expected: "finite number"
        }
    );
    assert_eq!(
        voc_kind(
            "voc box wholly outside",
            &annotation(SIZE, &object("face", ["1e308", "1", "1.7e308", "3"])),
            None
        ),
        LabelErrorKind::OutsideImage {
            bbox: BBox::new(1e308, 1.0, 1.7e308, 3.0),
            width: 640,
            height: 480
        }
    );
    assert_eq!(
        voc_kind(
            "voc unknown class",
            &annotation(SIZE, &object("boat", ["1", "1", "2", "3"])),
            None
        ),
        LabelErrorKind::UnknownClass("boat".into())
    );
    // 100k objects: one pass.
    let started = Instant::now();
    let many = object("hand", ["1", "1", "20", "30"]).repeat(100_000);
    let a = parse_voc(
        &annotation(SIZE, &many),
        Path::new("x.xml"),
        None,
        &classes(),
        &LabelConfig::default(),
    )
    .unwrap();
    assert_eq!(a.labels.objects.len(), 100_000);
    assert!(started.elapsed() < Duration::from_secs(60));
}

#[test]
fn hostile_yolo_files() {
    let size = (640, 480);
    assert_eq!(
        yolo_kind("yolo six fields", "0 0.5 0.5 0.1 0.1 7\n", size),
        LabelErrorKind::FieldCount(6)
    );
    assert_eq!(
        yolo_kind("yolo negative class", "-1 0.5 0.5 0.1 0.1\n", size),
        LabelErrorKind::BadNumber {
            field: "class",
            value: "-1".into(),
            expected: "non-negative integer"
        }
    );
    assert_eq!(
        yolo_kind(
            "yolo class 2^70",
            "1180591620717411303424 0.5 0.5 0.1 0.1\n",
            size
        ),
        LabelErrorKind::BadNumber {
            field: "class",
            value: "1180591620717411303424".into(),
            expected: "non-negative integer"
        }
    );
    assert_eq!(
        yolo_kind("yolo class beyond the names", "9 0.5 0.5 0.1 0.1\n", size),
        LabelErrorKind::ClassOutOfRange { id: 9, classes: 4 }
    );
    assert_eq!(
        yolo_kind("yolo inf width", "0 0.5 0.5 inf 0.1\n", size),
        LabelErrorKind::BadNumber {
            field: "w",
            value: "inf".into(),
            expected: "finite number"
        }
    );
    // (cx - w/2) * 640 overflows to inf on both sides: a box without area.
    assert_eq!(
        yolo_kind("yolo centre 1e308", "0 1e308 0.5 0.1 0.1\n", size),
        LabelErrorKind::EmptyBox(BBox::new(f64::INFINITY, 216.0, f64::INFINITY, 264.0))
    );
    assert!(matches!(
        yolo_kind("yolo negative width", "0 0.5 0.5 -0.1 0.1\n", size),
        LabelErrorKind::EmptyBox(_)
    ));
    assert_eq!(
        yolo_kind("yolo image 0x0", "0 0.5 0.5 0.1 0.1\n", (0, 0)),
        LabelErrorKind::BadImageSize {
            width: 0,
            height: 0
        }
    );
    let started = Instant::now();
    let text = "1 0.5 0.5 0.1 0.1\n".repeat(200_000);
    let labels = parse_yolo(&text, Path::new("x.txt"), size, 4, &LabelConfig::default()).unwrap();
    assert_eq!(labels.objects.len(), 200_000);
    assert!(started.elapsed() < Duration::from_secs(60));
}

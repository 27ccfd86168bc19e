//! What the `voc_labels` and `yolo_labels` fuzz targets do with one input, shared by the fuzz
//! targets (`fuzz/fuzz_targets/{voc,yolo}_labels.rs` include this file) and the replay test
//! (`tests/hostile_inputs.rs`). A panic is a bug.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use lifebuoy_eval::{
    ClassNames, ImageLabels, LabelConfig, OutOfImage, UnknownClass, parse_voc, parse_yolo,
};

/// What the first bytes of a case choose: the reader, the image size, the label settings,
/// and the rest of the bytes.
type CasePrefix<'a> = (u8, (u32, u32), LabelConfig, &'a [u8]);

/// The 4-byte prefix: flags, then the image width and height (`u16` LE, 0 allowed).
/// Flag bit 0: the boxes outside the image are errors (else clipped); bit 1: unknown
/// classes are skipped (else errors); bit 2 (VOC): the image size is known.
fn prefix(data: &[u8]) -> Option<CasePrefix<'_>> {
    let (head, rest) = data.split_first_chunk::<5>()?;
    let flags = head[0];
    let size = (
        u32::from(u16::from_le_bytes([head[1], head[2]])),
        u32::from(u16::from_le_bytes([head[3], head[4]])),
    );
    let opts = LabelConfig {
        out_of_image: if flags & 1 != 0 {
            OutOfImage::Error
        } else {
            OutOfImage::Clip
        },
        unknown_class: if flags & 2 != 0 {
            UnknownClass::Skip
        } else {
            UnknownClass::Error
        },
    };
    Some((flags, size, opts, rest))
}

/// Boxes that come back are finite, non-empty, inside the image and of a known class.
fn check(labels: &ImageLabels, (w, h): (u32, u32), classes: usize) {
    for gt in &labels.objects {
        let (x0, y0, x1, y1) = (gt.bbox.xmin, gt.bbox.ymin, gt.bbox.xmax, gt.bbox.ymax);
        assert!(gt.bbox.validate().is_ok(), "{gt:?}");
        assert!(x0 < x1 && y0 < y1, "{gt:?}");
        assert!(
            x0 >= 0.0 && y0 >= 0.0 && x1 <= f64::from(w) && y1 <= f64::from(h),
            "{gt:?}"
        );
        assert!(gt.class_id < classes, "{gt:?}");
    }
    for warning in &labels.warnings {
        let _ = warning.to_string();
    }
}

/// Target `voc_labels`: `[flags][width u16][height u16][XML]` through [`parse_voc`] with the
/// classes face, hand, arm, person.
pub fn voc_labels(data: &[u8]) {
    let Some((flags, size, opts, rest)) = prefix(data) else {
        return;
    };
    let text = String::from_utf8_lossy(rest);
    let classes = ClassNames::new(["face", "hand", "arm", "person"].map(String::from).to_vec());
    let image_size = (flags & 4 != 0).then_some(size);
    match parse_voc(&text, Path::new("fuzz.xml"), image_size, &classes, &opts) {
        Ok(a) => {
            assert!(a.width > 0 && a.height > 0);
            if let Some(actual) = image_size {
                assert_eq!((a.width, a.height), actual);
            }
            check(&a.labels, (a.width, a.height), classes.len());
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
}

/// Target `yolo_labels`: `[flags][width u16][height u16][classes u8][text]` through
/// [`parse_yolo`], and the rest also as a `.names` file through [`ClassNames::parse`].
pub fn yolo_labels(data: &[u8]) {
    let Some((_, size, opts, rest)) = prefix(data) else {
        return;
    };
    let Some((&classes, rest)) = rest.split_first() else {
        return;
    };
    let text = String::from_utf8_lossy(rest);
    let names = ClassNames::parse(&text);
    for (i, name) in names.names().iter().enumerate() {
        assert_eq!(names.get(i), Some(name.as_str()));
    }
    match parse_yolo(
        &text,
        Path::new("fuzz.txt"),
        size,
        usize::from(classes),
        &opts,
    ) {
        Ok(labels) => check(&labels, size, usize::from(classes)),
        Err(e) => {
            let _ = e.to_string();
        }
    }
}

//! YOLO label files (darknet's, labelImg's "YOLO" output): `class cx cy w h` per line,
//! normalised by the image size.

use std::path::Path;

use lifebuoy_postprocess::BBox;

use crate::error::{LabelErrorKind, Location, Result};
use crate::labels::{
    ImageLabels, LabelConfig, LabelWarning, UnknownClass, check_size, fit_box, label_error,
    read_text,
};
use crate::types::GroundTruth;

/// Parses a YOLO label file's text: one object per line, `class cx cy w h`, the box centre
/// and size normalised by the `image_size` (`(width, height)`, px). Blank lines are skipped;
/// anything else must be exactly five whitespace-separated fields, an integer class below
/// `num_classes` and four finite numbers. `path` names the file in errors.
pub fn parse_yolo(
    text: &str,
    path: &Path,
    image_size: (u32, u32),
    num_classes: usize,
    opts: &LabelConfig,
) -> Result<ImageLabels> {
    check_size(path, image_size)?;
    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    let mut labels = ImageLabels::default();
    for (n, line) in text.lines().enumerate() {
        let location = Location::Line(n + 1);
        let err = |kind| label_error(path, location, kind);
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        if fields.len() != 5 {
            return Err(err(LabelErrorKind::FieldCount(fields.len())));
        }
        let class_id: usize = fields[0].parse().map_err(|_| {
            err(LabelErrorKind::BadNumber {
                field: "class",
                value: fields[0].into(),
                expected: "non-negative integer",
            })
        })?;
        let mut v = [0.0f64; 4];
        for (k, (slot, name)) in v.iter_mut().zip(["cx", "cy", "w", "h"]).enumerate() {
            let s = fields[k + 1];
            *slot = s
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    err(LabelErrorKind::BadNumber {
                        field: name,
                        value: s.into(),
                        expected: "finite number",
                    })
                })?;
        }
        if class_id >= num_classes {
            let kind = LabelErrorKind::ClassOutOfRange {
                id: class_id,
                classes: num_classes,
            };
            match opts.unknown_class {
                UnknownClass::Error => return Err(err(kind)),
                UnknownClass::Skip => {
                    labels.warnings.push(LabelWarning {
                        path: path.into(),
                        location,
                        message: format!("{kind}: object skipped"),
                    });
                    continue;
                }
            }
        }
        let [cx, cy, bw, bh] = v;
        let bbox = BBox::new(
            (cx - bw / 2.0) * w,
            (cy - bh / 2.0) * h,
            (cx + bw / 2.0) * w,
            (cy + bh / 2.0) * h,
        );
        let bbox = fit_box(bbox, image_size, opts, path, location, &mut labels.warnings)?;
        labels.objects.push(GroundTruth::new(class_id, bbox));
    }
    Ok(labels)
}

/// Reads a YOLO label file (see [`parse_yolo`]).
pub fn read_yolo(
    path: impl AsRef<Path>,
    image_size: (u32, u32),
    num_classes: usize,
    opts: &LabelConfig,
) -> Result<ImageLabels> {
    let path = path.as_ref();
    parse_yolo(&read_text(path)?, path, image_size, num_classes, opts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::EvalError;
    use crate::labels::OutOfImage;
    use crate::labels::fixtures::p;

    #[test]
    fn yolo_good_file() {
        let text = "0 0.5 0.5 0.2 0.4\n\n  3 0.1 0.2 0.1 0.2  \n";
        let l = parse_yolo(text, p(), (200, 100), 6, &LabelConfig::default()).unwrap();
        assert!(l.warnings.is_empty());
        assert_eq!(l.objects.len(), 2);
        let b = l.objects[0].bbox;
        let want = BBox::new(80.0, 30.0, 120.0, 70.0);
        assert!(
            [
                b.xmin - want.xmin,
                b.ymin - want.ymin,
                b.xmax - want.xmax,
                b.ymax - want.ymax
            ]
            .iter()
            .all(|d| d.abs() < 1e-9),
            "{b}"
        );
        assert_eq!(l.objects[1].class_id, 3);
        assert!(!l.objects[1].difficult);
    }

    #[test]
    fn yolo_malformed_lines_name_the_line() {
        let opts = LabelConfig::default();
        let cases: [(&str, LabelErrorKind); 4] = [
            ("0 0.5 0.5 0.2\n", LabelErrorKind::FieldCount(4)),
            (
                "0 0.5 0.5 0.2 0.2\nx 0.5 0.5 0.2 0.2\n",
                LabelErrorKind::BadNumber {
                    field: "class",
                    value: "x".into(),
                    expected: "non-negative integer",
                },
            ),
            (
                "1 0.5 nan 0.2 0.2\n",
                LabelErrorKind::BadNumber {
                    field: "cy",
                    value: "nan".into(),
                    expected: "finite number",
                },
            ),
            (
                "9 0.5 0.5 0.2 0.2\n",
                LabelErrorKind::ClassOutOfRange { id: 9, classes: 6 },
            ),
        ];
        for (i, (text, kind)) in cases.into_iter().enumerate() {
            let e = parse_yolo(text, p(), (200, 100), 6, &opts).unwrap_err();
            let line = if i == 1 { 2 } else { 1 };
            match &e {
                EvalError::Label {
                    path,
                    location,
                    kind: k,
                } => {
                    assert_eq!(path, p());
                    assert_eq!(*location, Location::Line(line), "{e}");
                    assert_eq!(*k, kind);
                }
                other => panic!("{other}"),
            }
            assert!(e.to_string().starts_with(&format!("x.txt:{line}: ")), "{e}");
        }
        let e = parse_yolo("1 0.5 0.5 0 0.2\n", p(), (200, 100), 6, &opts).unwrap_err();
        assert!(
            matches!(e.label_kind(), Some(LabelErrorKind::EmptyBox(_))),
            "{e}"
        );
        assert!(matches!(
            parse_yolo("", p(), (0, 10), 6, &opts)
                .unwrap_err()
                .label_kind(),
            Some(LabelErrorKind::BadImageSize { .. })
        ));
    }

    #[test]
    fn yolo_out_of_image_clip_error_and_wholly_outside() {
        let text = "2 0.95 0.5 0.2 0.2\n";
        let l = parse_yolo(text, p(), (100, 100), 6, &LabelConfig::default()).unwrap();
        let b = l.objects[0].bbox;
        assert!((b.xmin - 85.0).abs() < 1e-9 && b.xmax == 100.0);
        assert_eq!(l.warnings.len(), 1);
        assert_eq!(l.warnings[0].location, Location::Line(1));
        let strict = LabelConfig {
            out_of_image: OutOfImage::Error,
            ..LabelConfig::default()
        };
        let e = parse_yolo(text, p(), (100, 100), 6, &strict).unwrap_err();
        assert!(matches!(
            e.label_kind(),
            Some(LabelErrorKind::OutsideImage { .. })
        ));
        let outside = "2 1.5 0.5 0.2 0.2\n";
        let e = parse_yolo(outside, p(), (100, 100), 6, &LabelConfig::default()).unwrap_err();
        assert!(matches!(
            e.label_kind(),
            Some(LabelErrorKind::OutsideImage { .. })
        ));
    }

    #[test]
    fn yolo_skip_unknown_class() {
        let opts = LabelConfig {
            unknown_class: UnknownClass::Skip,
            ..LabelConfig::default()
        };
        let l = parse_yolo(
            "7 0.5 0.5 0.1 0.1\n0 0.5 0.5 0.1 0.1\n",
            p(),
            (10, 10),
            6,
            &opts,
        )
        .unwrap();
        assert_eq!(l.objects.len(), 1);
        assert_eq!(l.warnings.len(), 1);
    }
}

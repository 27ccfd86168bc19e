//! Pascal VOC annotations as labelImg writes them (`<annotation>` XML, corner coordinates in
//! pixels, class names).

use std::path::Path;

use lifebuoy_postprocess::BBox;

use crate::error::{LabelErrorKind, Location, Result};
use crate::labels::{
    ClassNames, ImageLabels, LabelConfig, LabelWarning, UnknownClass, check_size, fit_box,
    label_error, read_text,
};
use crate::types::GroundTruth;

/// A parsed labelImg Pascal VOC file.
#[derive(Debug, Clone, PartialEq)]
pub struct VocAnnotation {
    /// `<filename>`, if present.
    pub filename: Option<String>,
    /// The image width used (actual, else `<size><width>`).
    pub width: u32,
    /// The image height used.
    pub height: u32,
    /// The objects.
    pub labels: ImageLabels,
}

/// Line and column of byte offsets in one text, as `roxmltree::Document::text_pos_at` gives
/// them (1-based; the column counts characters), but resumed from the previous answer when
/// offsets come in document order: `text_pos_at` rescans from the start each time, which made
/// a file of 100k objects quadratic.
struct TextPositions<'t> {
    text: &'t str,
    /// Byte offset, line and column of the previous answer.
    last: core::cell::Cell<(usize, u32, u32)>,
}

impl<'t> TextPositions<'t> {
    fn new(text: &'t str) -> Self {
        Self {
            text,
            last: core::cell::Cell::new((0, 1, 1)),
        }
    }

    fn element(&self, node: roxmltree::Node<'_, '_>, name: &'static str) -> Location {
        let offset = node.range().start.min(self.text.len());
        let (from, mut line, mut column) = match self.last.get() {
            last @ (at, _, _) if at <= offset => last,
            _ => (0, 1, 1),
        };
        for c in self.text.get(from..offset).unwrap_or("").chars() {
            if c == '\n' {
                line = line.saturating_add(1);
                column = 1;
            } else {
                column = column.saturating_add(1);
            }
        }
        self.last.set((offset, line, column));
        Location::Element { name, line, column }
    }
}

fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
    node.children()
        .find(|c| c.is_element() && c.has_tag_name(name))
}

/// Parses a Pascal VOC annotation as labelImg writes it:
///
/// ```xml
/// <annotation>
///   <filename>x.jpg</filename>
///   <size><width>640</width><height>480</height><depth>3</depth></size>
///   <object>
///     <name>face</name><difficult>0</difficult>
///     <bndbox><xmin>10</xmin><ymin>20</ymin><xmax>110</xmax><ymax>220</ymax></bndbox>
///   </object>
/// </annotation>
/// ```
///
/// Class names are looked up in `classes`; `<difficult>` is optional (default 0; `0`/`1`, or
/// `true`/`false`); coordinates may be integers or decimals. `image_size` is the actual image
/// size when known (see the module docs). DTDs are refused (roxmltree's default), so entity
/// expansion cannot blow up.
pub fn parse_voc(
    text: &str,
    path: &Path,
    image_size: Option<(u32, u32)>,
    classes: &ClassNames,
    opts: &LabelConfig,
) -> Result<VocAnnotation> {
    let doc = roxmltree::Document::parse(text).map_err(|e| {
        label_error(
            path,
            Location::File,
            LabelErrorKind::Malformed(e.to_string()),
        )
    })?;
    let positions = TextPositions::new(text);
    let root = doc.root_element();
    let root_loc = positions.element(root, "annotation");
    if !root.has_tag_name("annotation") {
        return Err(label_error(
            path,
            root_loc,
            LabelErrorKind::Malformed(format!(
                "root element is <{}>, expected <annotation>",
                root.tag_name().name()
            )),
        ));
    }
    let text_of = |node: roxmltree::Node<'_, '_>| node.text().unwrap_or("").trim().to_string();
    let number = |parent: roxmltree::Node<'_, '_>,
                  name: &'static str,
                  parent_name: &'static str|
     -> Result<f64> {
        let node = child(parent, name).ok_or_else(|| {
            label_error(
                path,
                positions.element(parent, parent_name),
                LabelErrorKind::Missing(name),
            )
        })?;
        let s = text_of(node);
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                label_error(
                    path,
                    positions.element(node, name),
                    LabelErrorKind::BadNumber {
                        field: name,
                        value: s.clone(),
                        expected: "finite number",
                    },
                )
            })
    };
    let mut warnings = Vec::new();
    let declared = match child(root, "size") {
        Some(size) => {
            let dim = |name: &'static str| -> Result<u32> {
                let v = number(size, name, "size")?;
                if v >= 0.0 && v.fract() == 0.0 && v <= f64::from(u32::MAX) {
                    Ok(v as u32)
                } else {
                    let node = child(size, name).unwrap_or(size);
                    Err(label_error(
                        path,
                        positions.element(node, name),
                        LabelErrorKind::BadNumber {
                            field: name,
                            value: text_of(node),
                            expected: "non-negative integer",
                        },
                    ))
                }
            };
            Some((dim("width")?, dim("height")?))
        }
        None => None,
    };
    let size = match (image_size, declared) {
        (Some(actual), Some(declared)) => {
            if actual != declared && declared != (0, 0) {
                warnings.push(LabelWarning {
                    path: path.into(),
                    location: Location::File,
                    message: format!(
                        "<size> says {}x{}, the image is {}x{}: using the image's",
                        declared.0, declared.1, actual.0, actual.1
                    ),
                });
            }
            actual
        }
        (Some(actual), None) => actual,
        (None, Some(declared)) => declared,
        (None, None) => return Err(label_error(path, root_loc, LabelErrorKind::Missing("size"))),
    };
    check_size(path, size)?;
    let filename = child(root, "filename").map(text_of);
    let mut objects = Vec::new();
    for object in root
        .children()
        .filter(|c| c.is_element() && c.has_tag_name("object"))
    {
        let object_loc = positions.element(object, "object");
        let name_node = child(object, "name")
            .ok_or_else(|| label_error(path, object_loc, LabelErrorKind::Missing("name")))?;
        let name = text_of(name_node);
        let name_loc = positions.element(name_node, "name");
        let difficult = match child(object, "difficult") {
            None => false,
            Some(node) => match text_of(node).as_str() {
                "0" | "false" | "" => false,
                "1" | "true" => true,
                other => {
                    return Err(label_error(
                        path,
                        positions.element(node, "difficult"),
                        LabelErrorKind::BadNumber {
                            field: "difficult",
                            value: other.into(),
                            expected: "0 or 1",
                        },
                    ));
                }
            },
        };
        let bndbox = child(object, "bndbox")
            .ok_or_else(|| label_error(path, object_loc, LabelErrorKind::Missing("bndbox")))?;
        let bbox = BBox::new(
            number(bndbox, "xmin", "bndbox")?,
            number(bndbox, "ymin", "bndbox")?,
            number(bndbox, "xmax", "bndbox")?,
            number(bndbox, "ymax", "bndbox")?,
        );
        let Some(class_id) = classes.id_of(&name) else {
            let kind = LabelErrorKind::UnknownClass(name);
            match opts.unknown_class {
                UnknownClass::Error => return Err(label_error(path, name_loc, kind)),
                UnknownClass::Skip => {
                    warnings.push(LabelWarning {
                        path: path.into(),
                        location: name_loc,
                        message: format!("{kind}: object skipped"),
                    });
                    continue;
                }
            }
        };
        let bbox_loc = positions.element(bndbox, "bndbox");
        let bbox = fit_box(bbox, size, opts, path, bbox_loc, &mut warnings)?;
        objects.push(GroundTruth {
            class_id,
            bbox,
            difficult,
        });
    }
    Ok(VocAnnotation {
        filename,
        width: size.0,
        height: size.1,
        labels: ImageLabels { objects, warnings },
    })
}

/// Reads a Pascal VOC file (see [`parse_voc`]).
pub fn read_voc(
    path: impl AsRef<Path>,
    image_size: Option<(u32, u32)>,
    classes: &ClassNames,
    opts: &LabelConfig,
) -> Result<VocAnnotation> {
    let path = path.as_ref();
    parse_voc(&read_text(path)?, path, image_size, classes, opts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::EvalError;
    use crate::labels::OutOfImage;
    use crate::labels::fixtures::classes;

    const VOC: &str = r#"<annotation>
	<folder>imgs</folder>
	<filename>a.jpg</filename>
	<path>/data/imgs/a.jpg</path>
	<source><database>Unknown</database></source>
	<size>
		<width>640</width>
		<height>480</height>
		<depth>3</depth>
	</size>
	<segmented>0</segmented>
	<object>
		<name>face</name>
		<pose>Unspecified</pose>
		<truncated>0</truncated>
		<difficult>0</difficult>
		<bndbox>
			<xmin>10</xmin>
			<ymin>20</ymin>
			<xmax>110</xmax>
			<ymax>220</ymax>
		</bndbox>
	</object>
	<object>
		<name>lifejacket</name>
		<difficult>1</difficult>
		<bndbox><xmin>300.5</xmin><ymin>100</ymin><xmax>640</xmax><ymax>480</ymax></bndbox>
	</object>
</annotation>
"#;

    /// The resumable cursor answers what roxmltree's own `text_pos_at` answers, for elements
    /// visited in document order, backwards, and on lines with multi-byte characters.
    #[test]
    fn text_positions_match_roxmltree() {
        let text = "<annotation>\n  <é a=\"ü\"><b/>\n\n<c>ß<d/></c></é>\r\n<e/></annotation>";
        let doc = roxmltree::Document::parse(text).unwrap();
        let nodes: Vec<_> = doc.descendants().filter(|n| n.is_element()).collect();
        assert_eq!(nodes.len(), 6);
        let positions = TextPositions::new(text);
        for node in nodes.iter().chain(nodes.iter().rev()) {
            let expected = doc.text_pos_at(node.range().start);
            assert_eq!(
                positions.element(*node, "x"),
                Location::Element {
                    name: "x",
                    line: expected.row,
                    column: expected.col
                }
            );
        }
    }

    #[test]
    fn voc_labelimg_file() {
        let a = parse_voc(
            VOC,
            Path::new("a.xml"),
            None,
            &classes(),
            &LabelConfig::default(),
        )
        .unwrap();
        assert_eq!(a.filename.as_deref(), Some("a.jpg"));
        assert_eq!((a.width, a.height), (640, 480));
        assert!(a.labels.warnings.is_empty());
        assert_eq!(
            a.labels.objects,
            vec![
                GroundTruth::new(0, [10.0, 20.0, 110.0, 220.0]),
                GroundTruth {
                    class_id: 5,
                    bbox: BBox::new(300.5, 100.0, 640.0, 480.0),
                    difficult: true
                }
            ]
        );
        // The actual image size wins over <size>, with a warning; here it clips the jacket.
        let a = parse_voc(
            VOC,
            Path::new("a.xml"),
            Some((600, 480)),
            &classes(),
            &LabelConfig::default(),
        )
        .unwrap();
        assert_eq!(a.width, 600);
        assert_eq!(a.labels.objects[1].bbox.xmax, 600.0);
        assert_eq!(a.labels.warnings.len(), 2);
    }

    fn voc_err(text: &str) -> EvalError {
        parse_voc(
            text,
            Path::new("b.xml"),
            None,
            &classes(),
            &LabelConfig::default(),
        )
        .unwrap_err()
    }

    #[test]
    fn byte_order_mark_is_skipped() {
        let dir = std::env::temp_dir().join(format!("lifebuoy-eval-bom-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.xml");
        std::fs::write(&path, format!("\u{feff}{VOC}")).unwrap();
        let a = read_voc(&path, None, &classes(), &LabelConfig::default()).unwrap();
        assert_eq!(a.labels.objects.len(), 2);
        std::fs::write(&path, b"\xff\xfe<").unwrap();
        let e = read_voc(&path, None, &classes(), &LabelConfig::default()).unwrap_err();
        assert!(matches!(e.label_kind(), Some(LabelErrorKind::Malformed(_))));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn voc_malformed_files() {
        let e = voc_err("<annotation><size><width>10</width>");
        assert!(
            matches!(e.label_kind(), Some(LabelErrorKind::Malformed(_))),
            "{e}"
        );
        assert!(e.to_string().starts_with("b.xml: malformed file"), "{e}");
        let e = voc_err("<foo/>");
        assert!(
            matches!(e.label_kind(), Some(LabelErrorKind::Malformed(_))),
            "{e}"
        );
        let e = voc_err("<annotation><object><name>face</name></object></annotation>");
        assert_eq!(e.label_kind(), Some(&LabelErrorKind::Missing("size")));
        let size = "<size><width>100</width><height>50</height></size>";
        let e = voc_err(&format!(
            "<annotation>{size}<object><name>face</name></object></annotation>"
        ));
        assert_eq!(e.label_kind(), Some(&LabelErrorKind::Missing("bndbox")));
        let e = voc_err(&format!(
            "<annotation>{size}\n<object><name>face</name>\n<bndbox><xmin>1</xmin><ymin>a</ymin><xmax>5</xmax><ymax>5</ymax></bndbox></object></annotation>"
        ));
        match &e {
            EvalError::Label {
                location: Location::Element { name, line, .. },
                kind,
                ..
            } => {
                assert_eq!((*name, *line), ("ymin", 3));
                assert!(matches!(
                    kind,
                    LabelErrorKind::BadNumber { field: "ymin", .. }
                ));
            }
            other => panic!("{other}"),
        }
        assert!(e.to_string().starts_with("b.xml:3:"), "{e}");
        let e = voc_err(&format!(
            "<annotation>{size}<object><name>face</name><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>5</xmax></bndbox></object></annotation>"
        ));
        assert_eq!(e.label_kind(), Some(&LabelErrorKind::Missing("ymax")));
        let e = voc_err(&format!(
            "<annotation>{size}<object><name>face</name><difficult>2</difficult><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>5</xmax><ymax>5</ymax></bndbox></object></annotation>"
        ));
        assert!(matches!(
            e.label_kind(),
            Some(LabelErrorKind::BadNumber {
                field: "difficult",
                ..
            })
        ));
        let e =
            voc_err("<annotation><size><width>-3</width><height>5</height></size></annotation>");
        assert!(matches!(
            e.label_kind(),
            Some(LabelErrorKind::BadNumber { field: "width", .. })
        ));
        let e = voc_err("<!DOCTYPE a [<!ENTITY x \"y\">]><annotation/>");
        assert!(
            matches!(e.label_kind(), Some(LabelErrorKind::Malformed(_))),
            "{e}"
        );
    }

    #[test]
    fn voc_unknown_class_and_outside_boxes() {
        let size = "<size><width>100</width><height>50</height></size>";
        let obj = |name: &str, b: &str| {
            format!("<object><name>{name}</name><bndbox>{b}</bndbox></object>")
        };
        let inside = "<xmin>1</xmin><ymin>1</ymin><xmax>5</xmax><ymax>5</ymax>";
        let text = format!(
            "<annotation>{size}{}{}</annotation>",
            obj("leg", inside),
            obj("arm", inside)
        );
        let e = voc_err(&text);
        assert_eq!(
            e.label_kind(),
            Some(&LabelErrorKind::UnknownClass("leg".into()))
        );
        assert!(e.to_string().contains("<name>"), "{e}");
        let skip = LabelConfig {
            unknown_class: UnknownClass::Skip,
            ..LabelConfig::default()
        };
        let a = parse_voc(&text, Path::new("b.xml"), None, &classes(), &skip).unwrap();
        assert_eq!(a.labels.objects.len(), 1);
        assert_eq!(a.labels.objects[0].class_id, 2);
        assert_eq!(a.labels.warnings.len(), 1);

        let over = "<xmin>90</xmin><ymin>1</ymin><xmax>120</xmax><ymax>5</ymax>";
        let text = format!("<annotation>{size}{}</annotation>", obj("arm", over));
        let a = parse_voc(
            &text,
            Path::new("b.xml"),
            None,
            &classes(),
            &LabelConfig::default(),
        )
        .unwrap();
        assert_eq!(a.labels.objects[0].bbox, BBox::new(90.0, 1.0, 100.0, 5.0));
        assert_eq!(a.labels.warnings.len(), 1);
        let strict = LabelConfig {
            out_of_image: OutOfImage::Error,
            ..LabelConfig::default()
        };
        let e = parse_voc(&text, Path::new("b.xml"), None, &classes(), &strict).unwrap_err();
        assert!(matches!(
            e.label_kind(),
            Some(LabelErrorKind::OutsideImage { .. })
        ));
        let inverted = "<xmin>9</xmin><ymin>1</ymin><xmax>5</xmax><ymax>5</ymax>";
        let e = voc_err(&format!(
            "<annotation>{size}{}</annotation>",
            obj("arm", inverted)
        ));
        assert!(matches!(e.label_kind(), Some(LabelErrorKind::EmptyBox(_))));
        let gone = "<xmin>200</xmin><ymin>1</ymin><xmax>300</xmax><ymax>5</ymax>";
        let e = voc_err(&format!(
            "<annotation>{size}{}</annotation>",
            obj("arm", gone)
        ));
        assert!(matches!(
            e.label_kind(),
            Some(LabelErrorKind::OutsideImage { .. })
        ));
    }
}

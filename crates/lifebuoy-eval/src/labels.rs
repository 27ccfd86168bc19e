//! Label readers: darknet `.names`, YOLO `.txt` (darknet / labelImg "YOLO" output) and Pascal
//! VOC `.xml` (labelImg's "PascalVOC" output), and the pairing of images with label files.
//!
//! # Decisions
//! - **Coordinates.** Everything becomes `[xmin, ymin, xmax, ymax]` in continuous pixel
//!   coordinates. YOLO: `xmin = (cx - w/2) * W` etc. VOC: the `<bndbox>` values are taken as
//!   they are — labelImg writes its (truncated) corner coordinates, so they are continuous
//!   corners, not the VOC devkit's inclusive pixel indices; no `+1` is added anywhere (the
//!   devkit's `+1` and darknet's `voc_label.py` `-1` shift move a box by at most one pixel).
//! - **Boxes outside the image** are clipped to it by default ([`OutOfImage::Clip`]) and
//!   reported as a [`LabelWarning`] (rounding in YOLO files and labelImg's own clamping make
//!   small overshoots common); [`OutOfImage::Error`] rejects them. A box with no area left
//!   after clipping (wholly outside), or none to begin with, is always an error.
//! - **Unknown class names** (VOC) and class indices out of range (YOLO) are errors by
//!   default; [`UnknownClass::Skip`] drops those objects with a warning instead (to evaluate
//!   a model on a subset of a data set's classes).
//! - **Images without a label file** are background images with no objects, as darknet
//!   treats them; [`load_labels`] returns no objects and a warning, and [`Pairing`] lists
//!   label files without an image.
//! - **VOC `<size>`**: the actual image size, when the caller knows it, is what boxes are
//!   clipped to (a disagreeing `<size>` is a warning); otherwise `<size>` must be present and
//!   positive.

use std::path::{Path, PathBuf};

use crate::error::{EvalError, LabelErrorKind, Location, Result};
use crate::types::GroundTruth;

/// Class names, indexed by class id: a darknet `.names` file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ClassList {
    names: Vec<String>,
}

impl ClassList {
    /// Names from a list.
    pub fn new(names: Vec<String>) -> Self {
        Self { names }
    }

    /// Parses a `.names` file: one name per line, surrounding whitespace trimmed, blank
    /// trailing lines ignored (the rules of `lifebuoy::ClassNames::parse`).
    pub fn parse(text: &str) -> Self {
        let mut names: Vec<String> = text.lines().map(|l| l.trim().to_string()).collect();
        while names.last().is_some_and(|n| n.is_empty()) {
            names.pop();
        }
        Self { names }
    }

    /// Reads a `.names` file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        Ok(Self::parse(&read_text(path)?))
    }

    /// The number of classes.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no classes.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The name of `class_id`, if in range.
    pub fn name(&self, class_id: usize) -> Option<&str> {
        self.names.get(class_id).map(String::as_str)
    }

    /// The id of `name` (exact match after trimming; the first one if repeated).
    pub fn id_of(&self, name: &str) -> Option<usize> {
        let name = name.trim();
        self.names.iter().position(|n| n == name)
    }

    /// All names.
    pub fn names(&self) -> &[String] {
        &self.names
    }
}

/// What to do with a box that reaches outside the image.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum OutOfImage {
    /// Clip it to the image and report a warning (default).
    #[default]
    Clip,
    /// Reject the file.
    Error,
}

/// What to do with an object of an unknown class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum UnknownClass {
    /// Reject the file (default).
    #[default]
    Error,
    /// Drop the object and report a warning.
    Skip,
}

/// Reader settings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LabelOptions {
    /// Boxes outside the image.
    pub out_of_image: OutOfImage,
    /// Unknown class names or indices.
    pub unknown_class: UnknownClass,
}

/// Something a reader tolerated and reports.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelWarning {
    /// The label file (or the image, for a missing label file).
    pub path: PathBuf,
    /// Where in it.
    pub location: Location,
    /// What happened.
    pub message: String,
}

impl std::fmt::Display for LabelWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}{}: {}",
            self.path.display(),
            self.location,
            self.message
        )
    }
}

/// The objects of one image and what was tolerated reading them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImageLabels {
    /// The ground truths, in file order.
    pub objects: Vec<GroundTruth>,
    /// Warnings (clipped boxes, skipped classes, missing file).
    pub warnings: Vec<LabelWarning>,
}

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

fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|source| EvalError::Io {
        path: path.into(),
        source,
    })?;
    let text = String::from_utf8(bytes).map_err(|_| EvalError::Label {
        path: path.into(),
        location: Location::File,
        kind: LabelErrorKind::Malformed("not UTF-8 text".into()),
    })?;
    // A UTF-8 byte-order mark (some Windows editors write one) is not content.
    Ok(match text.strip_prefix('\u{feff}') {
        Some(rest) => rest.to_string(),
        None => text,
    })
}

fn label_error(path: &Path, location: Location, kind: LabelErrorKind) -> EvalError {
    EvalError::Label {
        path: path.into(),
        location,
        kind,
    }
}

/// Checks a box against the image; clips it or fails per `opts`.
fn fit_box(
    bbox: [f64; 4],
    (width, height): (u32, u32),
    opts: &LabelOptions,
    path: &Path,
    location: Location,
    warnings: &mut Vec<LabelWarning>,
) -> Result<[f64; 4]> {
    let err = |kind| label_error(path, location, kind);
    if !(bbox[2] > bbox[0] && bbox[3] > bbox[1]) {
        return Err(err(LabelErrorKind::EmptyBox(bbox)));
    }
    let (w, h) = (f64::from(width), f64::from(height));
    let clipped = [
        bbox[0].clamp(0.0, w),
        bbox[1].clamp(0.0, h),
        bbox[2].clamp(0.0, w),
        bbox[3].clamp(0.0, h),
    ];
    if clipped == bbox {
        return Ok(bbox);
    }
    let outside = LabelErrorKind::OutsideImage {
        bbox,
        width,
        height,
    };
    if opts.out_of_image == OutOfImage::Error
        || !(clipped[2] > clipped[0] && clipped[3] > clipped[1])
    {
        return Err(err(outside));
    }
    warnings.push(LabelWarning {
        path: path.into(),
        location,
        message: format!("box {bbox:?} clipped to the {width}x{height} image: {clipped:?}"),
    });
    Ok(clipped)
}

fn check_size(path: &Path, (width, height): (u32, u32)) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(label_error(
            path,
            Location::File,
            LabelErrorKind::BadImageSize { width, height },
        ));
    }
    Ok(())
}

/// Parses a YOLO label file's text: one object per line, `class cx cy w h`, the box centre
/// and size normalised by the `image_size` (`(width, height)`, px). Blank lines are skipped;
/// anything else must be exactly five whitespace-separated fields, an integer class below
/// `num_classes` and four finite numbers. `path` names the file in errors.
pub fn parse_yolo(
    text: &str,
    path: &Path,
    image_size: (u32, u32),
    num_classes: usize,
    opts: &LabelOptions,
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
        let bbox = [
            (cx - bw / 2.0) * w,
            (cy - bh / 2.0) * h,
            (cx + bw / 2.0) * w,
            (cy + bh / 2.0) * h,
        ];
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
    opts: &LabelOptions,
) -> Result<ImageLabels> {
    let path = path.as_ref();
    parse_yolo(&read_text(path)?, path, image_size, num_classes, opts)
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
    classes: &ClassList,
    opts: &LabelOptions,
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
        let bbox = [
            number(bndbox, "xmin", "bndbox")?,
            number(bndbox, "ymin", "bndbox")?,
            number(bndbox, "xmax", "bndbox")?,
            number(bndbox, "ymax", "bndbox")?,
        ];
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
    classes: &ClassList,
    opts: &LabelOptions,
) -> Result<VocAnnotation> {
    let path = path.as_ref();
    parse_voc(&read_text(path)?, path, image_size, classes, opts)
}

/// The label file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelFormat {
    /// `<stem>.txt`, `class cx cy w h` normalised.
    Yolo,
    /// `<stem>.xml`, Pascal VOC (labelImg).
    Voc,
}

impl LabelFormat {
    /// The label file extension (`txt` or `xml`).
    pub fn extension(self) -> &'static str {
        match self {
            Self::Yolo => "txt",
            Self::Voc => "xml",
        }
    }
}

impl std::str::FromStr for LabelFormat {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "yolo" => Ok(Self::Yolo),
            "voc" => Ok(Self::Voc),
            _ => Err(format!("unknown label format {s:?} (expected yolo or voc)")),
        }
    }
}

/// Image file extensions [`pair_by_stem`] picks up (case-insensitive): exactly the formats
/// lifebuoy's decoder accepts (`lifebuoy_core::IMAGE_EXTENSIONS`, checked by a test of the
/// `lifebuoy` crate), so a listed image never fails for its format.
pub const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg"];

/// An image and its label file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetItem {
    /// The image.
    pub image: PathBuf,
    /// `<labels dir>/<image stem>.<txt|xml>`, or `None` when there is none.
    pub label: Option<PathBuf>,
}

/// Images paired with label files by stem.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Pairing {
    /// Every image of the images directory, sorted by path.
    pub items: Vec<DatasetItem>,
    /// Label files whose stem matches no image, sorted.
    pub orphan_labels: Vec<PathBuf>,
}

impl Pairing {
    /// Images without a label file.
    pub fn unlabeled(&self) -> impl Iterator<Item = &Path> {
        self.items
            .iter()
            .filter(|i| i.label.is_none())
            .map(|i| i.image.as_path())
    }
}

fn list_dir(dir: &Path) -> Result<Vec<PathBuf>> {
    let io = |source| EvalError::Io {
        path: dir.into(),
        source,
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.is_file() {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

fn has_extension(path: &Path, exts: &[&str]) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| exts.iter().any(|x| x.eq_ignore_ascii_case(e)))
}

/// Pairs every image of `images_dir` ([`IMAGE_EXTENSIONS`]) with `<stem>.txt` (YOLO) or
/// `<stem>.xml` (VOC) in `labels_dir` (which may be the same directory). Not recursive. Two
/// images of one stem (`a.jpg`, `a.png`) share the label file `a.txt`.
pub fn pair_by_stem(images_dir: &Path, labels_dir: &Path, format: LabelFormat) -> Result<Pairing> {
    let ext = format.extension();
    let images: Vec<PathBuf> = list_dir(images_dir)?
        .into_iter()
        .filter(|p| has_extension(p, IMAGE_EXTENSIONS))
        .collect();
    let labels: Vec<PathBuf> = list_dir(labels_dir)?
        .into_iter()
        .filter(|p| has_extension(p, &[ext]))
        .collect();
    let stem = |p: &Path| p.file_stem().map(|s| s.to_os_string());
    let by_stem: std::collections::BTreeMap<_, PathBuf> = labels
        .iter()
        .filter_map(|l| stem(l).map(|s| (s, l.clone())))
        .collect();
    let image_stems: std::collections::BTreeSet<_> =
        images.iter().filter_map(|i| stem(i)).collect();
    let items: Vec<DatasetItem> = images
        .iter()
        .map(|image| DatasetItem {
            image: image.clone(),
            label: stem(image).and_then(|s| by_stem.get(&s).cloned()),
        })
        .collect();
    let orphan_labels = labels
        .into_iter()
        .filter(|l| stem(l).is_none_or(|s| !image_stems.contains(&s)))
        .collect();
    Ok(Pairing {
        items,
        orphan_labels,
    })
}

/// Reads the labels of one item: YOLO needs `num_classes` (from `classes`), VOC looks names
/// up in `classes`. `image_size` is the actual image size. An item without a label file has
/// no objects and a warning.
pub fn load_labels(
    item: &DatasetItem,
    format: LabelFormat,
    image_size: (u32, u32),
    classes: &ClassList,
    opts: &LabelOptions,
) -> Result<ImageLabels> {
    let Some(label) = &item.label else {
        return Ok(ImageLabels {
            objects: Vec::new(),
            warnings: vec![LabelWarning {
                path: item.image.clone(),
                location: Location::File,
                message: "no label file: treated as an image without objects".into(),
            }],
        });
    };
    match format {
        LabelFormat::Yolo => read_yolo(label, image_size, classes.len(), opts),
        LabelFormat::Voc => Ok(read_voc(label, Some(image_size), classes, opts)?.labels),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn classes() -> ClassList {
        ClassList::parse("face\nface_side\narm\nhand\nback\nlifejacket\n\n")
    }

    fn p() -> &'static Path {
        Path::new("x.txt")
    }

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
    fn names_parse_like_darknet() {
        let c = classes();
        assert_eq!(c.len(), 6);
        assert_eq!(c.id_of(" hand "), Some(3));
        assert_eq!(c.name(5), Some("lifejacket"));
        assert_eq!(c.id_of("leg"), None);
        assert!(ClassList::parse("").is_empty());
    }

    #[test]
    fn yolo_good_file() {
        let text = "0 0.5 0.5 0.2 0.4\n\n  3 0.1 0.2 0.1 0.2  \n";
        let l = parse_yolo(text, p(), (200, 100), 6, &LabelOptions::default()).unwrap();
        assert!(l.warnings.is_empty());
        assert_eq!(l.objects.len(), 2);
        let b = l.objects[0].bbox;
        let want = [80.0, 30.0, 120.0, 70.0];
        assert!(
            b.iter().zip(want).all(|(a, w)| (a - w).abs() < 1e-9),
            "{b:?}"
        );
        assert_eq!(l.objects[1].class_id, 3);
        assert!(!l.objects[1].difficult);
    }

    #[test]
    fn yolo_malformed_lines_name_the_line() {
        let opts = LabelOptions::default();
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
        let l = parse_yolo(text, p(), (100, 100), 6, &LabelOptions::default()).unwrap();
        let b = l.objects[0].bbox;
        assert!((b[0] - 85.0).abs() < 1e-9 && b[2] == 100.0);
        assert_eq!(l.warnings.len(), 1);
        assert_eq!(l.warnings[0].location, Location::Line(1));
        let strict = LabelOptions {
            out_of_image: OutOfImage::Error,
            ..LabelOptions::default()
        };
        let e = parse_yolo(text, p(), (100, 100), 6, &strict).unwrap_err();
        assert!(matches!(
            e.label_kind(),
            Some(LabelErrorKind::OutsideImage { .. })
        ));
        let outside = "2 1.5 0.5 0.2 0.2\n";
        let e = parse_yolo(outside, p(), (100, 100), 6, &LabelOptions::default()).unwrap_err();
        assert!(matches!(
            e.label_kind(),
            Some(LabelErrorKind::OutsideImage { .. })
        ));
    }

    #[test]
    fn yolo_skip_unknown_class() {
        let opts = LabelOptions {
            unknown_class: UnknownClass::Skip,
            ..LabelOptions::default()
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

    #[test]
    fn voc_labelimg_file() {
        let a = parse_voc(
            VOC,
            Path::new("a.xml"),
            None,
            &classes(),
            &LabelOptions::default(),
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
                    bbox: [300.5, 100.0, 640.0, 480.0],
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
            &LabelOptions::default(),
        )
        .unwrap();
        assert_eq!(a.width, 600);
        assert_eq!(a.labels.objects[1].bbox[2], 600.0);
        assert_eq!(a.labels.warnings.len(), 2);
    }

    fn voc_err(text: &str) -> EvalError {
        parse_voc(
            text,
            Path::new("b.xml"),
            None,
            &classes(),
            &LabelOptions::default(),
        )
        .unwrap_err()
    }

    #[test]
    fn byte_order_mark_is_skipped() {
        let dir = std::env::temp_dir().join(format!("lifebuoy-eval-bom-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.xml");
        std::fs::write(&path, format!("\u{feff}{VOC}")).unwrap();
        let a = read_voc(&path, None, &classes(), &LabelOptions::default()).unwrap();
        assert_eq!(a.labels.objects.len(), 2);
        std::fs::write(&path, b"\xff\xfe<").unwrap();
        let e = read_voc(&path, None, &classes(), &LabelOptions::default()).unwrap_err();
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
        let skip = LabelOptions {
            unknown_class: UnknownClass::Skip,
            ..LabelOptions::default()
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
            &LabelOptions::default(),
        )
        .unwrap();
        assert_eq!(a.labels.objects[0].bbox, [90.0, 1.0, 100.0, 5.0]);
        assert_eq!(a.labels.warnings.len(), 1);
        let strict = LabelOptions {
            out_of_image: OutOfImage::Error,
            ..LabelOptions::default()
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

    #[test]
    fn pairing_and_missing_labels() {
        let dir = std::env::temp_dir().join(format!("lifebuoy-eval-pair-{}", std::process::id()));
        let (images, labels) = (dir.join("images"), dir.join("labels"));
        std::fs::create_dir_all(&images).unwrap();
        std::fs::create_dir_all(&labels).unwrap();
        for f in ["a.jpg", "b.PNG", "c.png", "notes.md"] {
            std::fs::write(images.join(f), b"").unwrap();
        }
        std::fs::write(labels.join("a.txt"), "0 0.5 0.5 0.5 0.5\n").unwrap();
        std::fs::write(labels.join("b.txt"), "").unwrap();
        std::fs::write(labels.join("z.txt"), "").unwrap();
        std::fs::write(labels.join("c.xml"), "").unwrap();
        let pairing = pair_by_stem(&images, &labels, LabelFormat::Yolo).unwrap();
        let stems: Vec<_> = pairing
            .items
            .iter()
            .map(|i| (i.image.file_name().unwrap().to_owned(), i.label.is_some()))
            .collect();
        assert_eq!(
            stems,
            [
                ("a.jpg".into(), true),
                ("b.PNG".into(), true),
                ("c.png".into(), false)
            ]
        );
        assert_eq!(pairing.orphan_labels, [labels.join("z.txt")]);
        assert_eq!(pairing.unlabeled().count(), 1);
        let c = classes();
        let opts = LabelOptions::default();
        let l = load_labels(&pairing.items[0], LabelFormat::Yolo, (10, 10), &c, &opts).unwrap();
        assert_eq!(l.objects.len(), 1);
        let l = load_labels(&pairing.items[1], LabelFormat::Yolo, (10, 10), &c, &opts).unwrap();
        assert!(l.objects.is_empty() && l.warnings.is_empty());
        let l = load_labels(&pairing.items[2], LabelFormat::Yolo, (10, 10), &c, &opts).unwrap();
        assert!(l.objects.is_empty());
        assert_eq!(l.warnings.len(), 1);
        let voc = pair_by_stem(&images, &labels, LabelFormat::Voc).unwrap();
        assert_eq!(voc.items[2].label, Some(labels.join("c.xml")));
        let e = load_labels(&voc.items[2], LabelFormat::Voc, (10, 10), &c, &opts).unwrap_err();
        assert!(matches!(e.label_kind(), Some(LabelErrorKind::Malformed(_))));
        assert!(matches!(
            pair_by_stem(&dir.join("nope"), &labels, LabelFormat::Yolo),
            Err(EvalError::Io { .. })
        ));
        assert!("VOC".parse::<LabelFormat>().is_ok() && "coco".parse::<LabelFormat>().is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

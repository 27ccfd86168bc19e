//! Label readers, one module per format: YOLO `.txt` ([`yolo`]: darknet / labelImg "YOLO"
//! output) and Pascal VOC `.xml` ([`voc`]: labelImg's "PascalVOC" output), and the pairing of
//! images with label files ([`dataset`]). Class names come from a darknet `.names` file
//! ([`ClassNames`], the one parser of `lifebuoy-darknet`).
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

pub mod dataset;
pub mod voc;
pub mod yolo;

pub use dataset::{DatasetItem, IMAGE_EXTENSIONS, Pairing, pair_by_stem};
pub use lifebuoy_darknet::ClassNames;
pub use voc::{VocAnnotation, parse_voc, read_voc};
pub use yolo::{parse_yolo, read_yolo};

use std::path::{Path, PathBuf};

use lifebuoy_postprocess::BBox;

use crate::error::{EvalError, LabelErrorKind, Location, Result};
use crate::types::GroundTruth;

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
pub struct LabelConfig {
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

pub(crate) fn read_text(path: &Path) -> Result<String> {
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

pub(crate) fn label_error(path: &Path, location: Location, kind: LabelErrorKind) -> EvalError {
    EvalError::Label {
        path: path.into(),
        location,
        kind,
    }
}

/// Checks a box against the image; clips it or fails per `opts`.
pub(crate) fn fit_box(
    bbox: BBox<f64>,
    (width, height): (u32, u32),
    opts: &LabelConfig,
    path: &Path,
    location: Location,
    warnings: &mut Vec<LabelWarning>,
) -> Result<BBox<f64>> {
    let err = |kind| label_error(path, location, kind);
    if !(bbox.width() > 0.0 && bbox.height() > 0.0) {
        return Err(err(LabelErrorKind::EmptyBox(bbox)));
    }
    let (w, h) = (f64::from(width), f64::from(height));
    let clipped = BBox::new(
        bbox.xmin.clamp(0.0, w),
        bbox.ymin.clamp(0.0, h),
        bbox.xmax.clamp(0.0, w),
        bbox.ymax.clamp(0.0, h),
    );
    if clipped == bbox {
        return Ok(bbox);
    }
    let outside = LabelErrorKind::OutsideImage {
        bbox,
        width,
        height,
    };
    if opts.out_of_image == OutOfImage::Error || !(clipped.width() > 0.0 && clipped.height() > 0.0)
    {
        return Err(err(outside));
    }
    warnings.push(LabelWarning {
        path: path.into(),
        location,
        message: format!("box {bbox} clipped to the {width}x{height} image: {clipped}"),
    });
    Ok(clipped)
}

pub(crate) fn check_size(path: &Path, (width, height): (u32, u32)) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(label_error(
            path,
            Location::File,
            LabelErrorKind::BadImageSize { width, height },
        ));
    }
    Ok(())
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

/// Reads the labels of one item: YOLO needs `num_classes` (from `classes`), VOC looks names
/// up in `classes`. `image_size` is the actual image size. An item without a label file has
/// no objects and a warning.
pub fn load_labels(
    item: &DatasetItem,
    format: LabelFormat,
    image_size: (u32, u32),
    classes: &ClassNames,
    opts: &LabelConfig,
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
mod fixtures {
    use super::ClassNames;
    use std::path::Path;

    /// The paper's six labels, as a `.names` file with trailing blank lines.
    pub fn classes() -> ClassNames {
        ClassNames::parse("face\nface_side\narm\nhand\nback\nlifejacket\n\n")
    }

    /// A label path for error messages.
    pub fn p() -> &'static Path {
        Path::new("x.txt")
    }
}

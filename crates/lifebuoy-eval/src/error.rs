//! Typed errors of the readers, the metrics and the writers.

use std::fmt;
use std::path::PathBuf;

use lifebuoy_postprocess::BBox;

/// Result with [`EvalError`].
pub type Result<T, E = EvalError> = std::result::Result<T, E>;

/// Where in a label file a problem is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// The whole file.
    File,
    /// A 1-based line of a text file (YOLO `.txt`, `.names`).
    Line(usize),
    /// A 1-based line (and column) of an XML file, with the element's name.
    Element {
        /// Element name, e.g. `xmin`.
        name: &'static str,
        /// 1-based line of the element's start tag.
        line: u32,
        /// 1-based column of the element's start tag.
        column: u32,
    },
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File => Ok(()),
            Self::Line(line) => write!(f, ":{line}"),
            Self::Element { name, line, column } => write!(f, ":{line}:{column} <{name}>"),
        }
    }
}

/// What is wrong with a label file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LabelErrorKind {
    /// Not well-formed XML (as reported by `roxmltree`), or not UTF-8 text.
    #[error("malformed file: {0}")]
    Malformed(String),
    /// A required element or field is absent.
    #[error("missing <{0}>")]
    Missing(&'static str),
    /// A YOLO line without exactly five fields `class cx cy w h`.
    #[error("expected `class cx cy w h`, found {0} field(s)")]
    FieldCount(usize),
    /// A field that is not a number of the expected kind.
    #[error("{field}: {value:?} is not a valid {expected}")]
    BadNumber {
        /// The field (`class`, `cx`, `xmin`, `width`, ...).
        field: &'static str,
        /// The text found.
        value: String,
        /// What was expected (`integer`, `finite number`, `0 or 1`, ...).
        expected: &'static str,
    },
    /// A class name that is not in the class list.
    #[error("unknown class name {0:?}")]
    UnknownClass(String),
    /// A class index not below the number of classes.
    #[error("class {id} out of range for {classes} classes")]
    ClassOutOfRange {
        /// The index found.
        id: usize,
        /// Number of classes.
        classes: usize,
    },
    /// A box without area: `xmax <= xmin` or `ymax <= ymin` (a YOLO width or height <= 0).
    #[error("box {0} has no area (xmax <= xmin or ymax <= ymin)")]
    EmptyBox(BBox<f64>),
    /// A box that lies (partly, with [`crate::OutOfImage::Error`]; or wholly) outside the image.
    #[error("box {bbox} outside the {width}x{height} image")]
    OutsideImage {
        /// The box as read, px.
        bbox: BBox<f64>,
        /// Image width, px.
        width: u32,
        /// Image height, px.
        height: u32,
    },
    /// The image size is zero or unknown.
    #[error("image size {width}x{height} is not usable")]
    BadImageSize {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
}

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A label (`.txt`, `.xml`) or `.names` file is malformed or inconsistent.
    #[error("{path}{location}: {kind}")]
    Label {
        /// The file.
        path: PathBuf,
        /// Where in it.
        location: Location,
        /// What.
        kind: LabelErrorKind,
    },
    /// Metric input that cannot be evaluated (non-finite box or confidence, bad threshold).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A plot could not be drawn or encoded.
    #[error("plot {path}: {message}")]
    Plot {
        /// The PNG file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

impl EvalError {
    /// The [`LabelErrorKind`] of a [`EvalError::Label`], if it is one.
    pub fn label_kind(&self) -> Option<&LabelErrorKind> {
        match self {
            Self::Label { kind, .. } => Some(kind),
            _ => None,
        }
    }
}

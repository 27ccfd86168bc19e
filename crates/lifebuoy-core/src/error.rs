//! Typed errors. Every message names the file, line, layer or option it is about.

use std::path::PathBuf;

pub use lifebuoy_darknet::{CfgError, WeightsError};

/// An error about an input image or tensor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// A zero-sized image.
    #[error("the image is {width}x{height}: empty images cannot be detected on")]
    EmptyImage {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// The image could not be decoded.
    #[error("cannot decode image: {0}")]
    Decode(String),
    /// The bytes are not in an image format this build decodes.
    #[error("not a PNG or JPEG image")]
    UnknownFormat,
    /// The image header announces a size beyond
    /// [`ImageLimits`](crate::preprocess::ImageLimits)' `max_width` x `max_height`; nothing was
    /// decoded.
    #[error(
        "the image is {width}x{height}, larger than the {max_width}x{max_height} limit (see lifebuoy_core::preprocess::ImageLimits)"
    )]
    ImageTooLarge {
        /// Width in the header.
        width: u32,
        /// Height in the header.
        height: u32,
        /// The configured limit.
        max_width: u32,
        /// The configured limit.
        max_height: u32,
    },
    /// Decoding would need more memory than
    /// [`ImageLimits::max_alloc`](crate::preprocess::ImageLimits::max_alloc).
    #[error(
        "decoding the image needs more than the {max_alloc}-byte limit: {message} (see lifebuoy_core::preprocess::ImageLimits)"
    )]
    DecodeLimit {
        /// The configured limit in bytes.
        max_alloc: u64,
        /// What the decoder reported.
        message: String,
    },
    /// A tensor of the wrong shape was given to the network.
    #[error(
        "input tensor has shape {found:?}, the network expects [batch, {channels}, {height}, {width}]"
    )]
    Shape {
        /// Shape given.
        found: Vec<usize>,
        /// Expected channels.
        channels: usize,
        /// Expected height.
        height: usize,
        /// Expected width.
        width: usize,
    },
    /// A non-finite value in an input tensor.
    #[error("input contains NaN or infinity at flat index {index}")]
    NonFinite {
        /// First offending flat index.
        index: usize,
    },
}

impl From<lifebuoy_darknet::InputShapeError> for InputError {
    fn from(e: lifebuoy_darknet::InputShapeError) -> Self {
        InputError::Shape {
            found: e.found,
            channels: e.channels,
            height: e.height,
            width: e.width,
        }
    }
}

/// Any error of this crate, with the file it came from when there is one.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A bad cfg.
    #[error("{}: {source}", display_path(path))]
    Cfg {
        /// The cfg file, if it came from one.
        path: Option<PathBuf>,
        /// What is wrong.
        #[source]
        source: CfgError,
    },
    /// Bad weights.
    #[error("{}: {source}", display_path(path))]
    Weights {
        /// The weights file, if it came from one.
        path: Option<PathBuf>,
        /// What is wrong.
        #[source]
        source: WeightsError,
    },
    /// A bad image or input tensor.
    #[error("{}: {source}", display_path(path))]
    Input {
        /// The image file, if it came from one.
        path: Option<PathBuf>,
        /// What is wrong.
        #[source]
        source: InputError,
    },
    /// A bad configuration value given through the API.
    #[error("invalid configuration: {0}")]
    Config(String),
}

fn display_path(path: &Option<PathBuf>) -> String {
    match path {
        Some(p) => p.display().to_string(),
        None => "<memory>".to_string(),
    }
}

impl From<CfgError> for Error {
    fn from(source: CfgError) -> Self {
        Error::Cfg { path: None, source }
    }
}

impl From<WeightsError> for Error {
    fn from(source: WeightsError) -> Self {
        Error::Weights { path: None, source }
    }
}

impl From<InputError> for Error {
    fn from(source: InputError) -> Self {
        Error::Input { path: None, source }
    }
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

//! The facade's error type: every stage's typed error, plus the file it concerns.

use std::path::PathBuf;

/// Any error of the rescue pipeline.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Loading or running the detector (cfg, weights, image, input).
    #[error(transparent)]
    Core(#[from] lifebuoy_core::Error),
    /// Non-maximum suppression.
    #[error("NMS: {0}")]
    Nms(#[from] lifebuoy_postprocess::NmsError),
    /// Identification, bearing, distance, filtering, speed levels or calibration.
    #[error("ranging: {0}")]
    Ranging(#[from] lifebuoy_ranging::RangingError),
    /// Reading a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
    /// An image that cannot be opened or decoded.
    #[error("{path}: cannot read image: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// A `.names` file that cannot be read or does not fit the model.
    #[error(transparent)]
    Names(#[from] lifebuoy_darknet::NamesError),
    /// An invalid pipeline setting.
    #[error("invalid configuration: {0}")]
    Config(String),
}

impl From<lifebuoy_core::InputError> for Error {
    fn from(e: lifebuoy_core::InputError) -> Self {
        Error::Core(e.into())
    }
}

/// `Result` with the pipeline's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

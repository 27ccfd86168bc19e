//! Typed errors of the Darknet file formats. Every message names the line, layer, option or
//! byte offset it is about.

use std::path::PathBuf;

/// An error in a Darknet `.cfg` file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CfgError {
    /// The text is not a text file (NUL bytes or invalid UTF-8).
    #[error("line {line}: binary data, not a darknet cfg text file")]
    Binary {
        /// 1-based line where the bad bytes start.
        line: usize,
    },
    /// A line that is neither a comment, a `[section]` nor `key=value`.
    #[error("line {line}: {message}")]
    Syntax {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// No section at all.
    #[error("the cfg contains no [section]")]
    Empty,
    /// The first section is not `[net]`/`[network]`.
    #[error("line {line}: the first section must be [net], found [{found}]")]
    MissingNet {
        /// Line of the first section.
        line: usize,
        /// Its name.
        found: String,
    },
    /// A section type darknet does not have, or that this library cannot run.
    #[error("line {line}: unknown or unsupported section [{name}]")]
    UnknownSection {
        /// Line of the header.
        line: usize,
        /// Section name.
        name: String,
    },
    /// A value that cannot be parsed or is out of range.
    #[error("line {line}: [{section}] {key}={value}: {message}")]
    BadValue {
        /// Line of the option.
        line: usize,
        /// Section name.
        section: String,
        /// Option key.
        key: String,
        /// Option value as written.
        value: String,
        /// What is wrong with it.
        message: String,
    },
    /// A required option is missing.
    #[error("line {line}: [{section}] needs option `{key}`")]
    MissingOption {
        /// Line of the section header.
        line: usize,
        /// Section name.
        section: String,
        /// The missing key.
        key: String,
    },
    /// An option that would change inference and that this library does not implement.
    #[error(
        "line {line}: [{section}] {key}={value} changes inference and is not supported: {reason}"
    )]
    Unsupported {
        /// Line of the option.
        line: usize,
        /// Section name.
        section: String,
        /// Option key.
        key: String,
        /// Option value.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// The layers do not fit together (bad route index, shape mismatch, ...).
    #[error("layer {index} ([{section}] at line {line}): {message}")]
    Layer {
        /// Darknet layer index (0 = first section after `[net]`).
        index: usize,
        /// Section name.
        section: String,
        /// Line of the section header.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A resource limit ([`crate::Limits`]) would be exceeded.
    #[error("{what} = {value} exceeds the limit of {limit} (see lifebuoy_darknet::Limits)")]
    Limit {
        /// What is limited.
        what: String,
        /// The requested amount.
        value: u64,
        /// The configured limit.
        limit: u64,
    },
}

/// An error in a Darknet `.weights` file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsError {
    /// Fewer bytes than a header.
    #[error("{len} bytes is too short for a darknet weights header (needs at least {needed})")]
    ShortHeader {
        /// File length.
        len: u64,
        /// Bytes the header needs.
        needed: u64,
    },
    /// A header version darknet never wrote.
    #[error(
        "implausible header: version {major}.{minor}.{revision} (darknet writes 0.2.x or 0.1.x)"
    )]
    BadHeader {
        /// Major version.
        major: i32,
        /// Minor version.
        minor: i32,
        /// Revision.
        revision: i32,
    },
    /// The data ends inside a layer.
    #[error(
        "weights end inside layer {layer} ({kind}, cfg line {line}): it needs {needed} bytes from offset {offset}, only {available} remain (file {file_len} bytes, the cfg implies {expected_len})"
    )]
    Truncated {
        /// Darknet layer index.
        layer: usize,
        /// Layer kind (`conv`).
        kind: String,
        /// Cfg line of the layer.
        line: usize,
        /// Byte offset where the layer's data starts.
        offset: u64,
        /// Bytes the layer needs.
        needed: u64,
        /// Bytes left from `offset`.
        available: u64,
        /// File length.
        file_len: u64,
        /// File length the cfg implies.
        expected_len: u64,
    },
    /// More data than the cfg's layers use.
    #[error(
        "{excess} bytes ({excess_floats} floats) beyond what the cfg's layers use: file {file_len} bytes, the cfg implies {expected_len} (wrong cfg for these weights?)"
    )]
    TrailingBytes {
        /// Extra bytes.
        excess: u64,
        /// Extra bytes / 4.
        excess_floats: u64,
        /// File length.
        file_len: u64,
        /// File length the cfg implies.
        expected_len: u64,
    },
    /// NaN or infinity in the weights: rejected, as it would silently poison every output.
    #[error(
        "layer {layer} (cfg line {line}): {what}[{position}] is {value} (NaN/inf weights are rejected)"
    )]
    NonFinite {
        /// Darknet layer index.
        layer: usize,
        /// Cfg line.
        line: usize,
        /// Which array (`biases`, `scales`, `rolling_mean`, `rolling_variance`, `weights`).
        what: &'static str,
        /// Index within the array.
        position: usize,
        /// The value.
        value: f32,
    },
    /// The network being filled does not match the cfg the weights are read for.
    #[error("layer {layer}: {message}")]
    Mismatch {
        /// Darknet layer index.
        layer: usize,
        /// What differs.
        message: String,
    },
    /// A batch-norm variance that is negative (darknet would take the sqrt of a negative number).
    #[error("layer {layer} (cfg line {line}): rolling_variance[{position}] = {value} is negative")]
    NegativeVariance {
        /// Darknet layer index.
        layer: usize,
        /// Cfg line.
        line: usize,
        /// Channel.
        position: usize,
        /// The value.
        value: f32,
    },
}

/// A cfg that cannot be built while weights are matched to it (e.g. a generated cfg of the
/// typed YOLOv4) reads as a mismatch at layer 0.
impl From<CfgError> for WeightsError {
    fn from(e: CfgError) -> Self {
        WeightsError::Mismatch {
            layer: 0,
            message: e.to_string(),
        }
    }
}

/// A tensor of the wrong shape for a network's `[net]` input.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "input tensor has shape {found:?}, the network expects [batch, {channels}, {height}, {width}]"
)]
pub struct InputShapeError {
    /// Shape given.
    pub found: Vec<usize>,
    /// Expected channels.
    pub channels: usize,
    /// Expected height.
    pub height: usize,
    /// Expected width.
    pub width: usize,
}

/// An unreadable darknet `.names` file, or one that does not fit the model.
#[derive(Debug, thiserror::Error)]
pub enum NamesError {
    /// Reading the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not UTF-8 text.
    #[error("{path}: not UTF-8 text")]
    NotText {
        /// The file.
        path: PathBuf,
    },
    /// The file names another number of classes than the model has.
    #[error("{path}: {found} names for a model with {classes} classes")]
    Count {
        /// The file.
        path: PathBuf,
        /// Names in the file.
        found: usize,
        /// Classes of the model.
        classes: usize,
    },
}

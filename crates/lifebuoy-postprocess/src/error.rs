//! The crate's one error type.

use alloc::string::String;

use crate::bbox::{BBox, BoxDefect};

/// Everything [`nms`](crate::nms) and the configuration helpers can reject.
///
/// Validation happens once, on entry; the algorithms themselves cannot fail, panic or produce a
/// NaN once the input passed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NmsError {
    /// A candidate box is unusable (NaN/inf or out-of-range coordinates, or inverted corners).
    /// Returned under [`InvalidInput::Reject`](crate::InvalidInput::Reject), the default.
    #[error("candidate {index}: box {bbox:?} is invalid: {defect}")]
    InvalidBox {
        /// Index of the offending candidate in the input slice.
        index: usize,
        /// The box as given.
        bbox: BBox,
        /// What is wrong with it.
        defect: BoxDefect,
    },
    /// A candidate score is NaN or infinite.
    /// Returned under [`InvalidInput::Reject`](crate::InvalidInput::Reject), the default.
    #[error("candidate {index}: score {score} is not finite")]
    InvalidScore {
        /// Index of the offending candidate in the input slice.
        index: usize,
        /// The score as given.
        score: f32,
    },
    /// A configuration number is out of its documented range.
    #[error("{name} = {value} is out of range: expected {expected}")]
    InvalidParameter {
        /// The parameter's name (`"iou_threshold"`, `"sigma"`, ...).
        name: &'static str,
        /// The value given.
        value: f32,
        /// The accepted range, in words.
        expected: &'static str,
    },
    /// More candidates than the `u32` positions the algorithms index with.
    #[error("{count} candidates exceed the supported maximum of {max}")]
    TooManyCandidates {
        /// Number of candidates given.
        count: usize,
        /// The largest supported number (`u32::MAX`).
        max: usize,
    },
    /// A method name that is not one of the CLI names
    /// (`greedy|diou|darknet|soft-linear|soft-gaussian|weighted-diou`).
    #[error(
        "unknown NMS method {0:?}: expected one of greedy, diou, darknet, soft-linear, soft-gaussian, weighted-diou"
    )]
    UnknownMethod(String),
    /// The method name `darknet` was parsed where a concrete method is needed: it depends on the
    /// cfg's `nms_kind`, see [`NmsMethodName::resolve`](crate::NmsMethodName::resolve).
    #[error("NMS method \"darknet\" must be resolved from the cfg's nms_kind and beta_nms")]
    DarknetKindRequired,
    /// A darknet `nms_kind` value darknet's parser does not recognise.
    ///
    /// Darknet itself silently falls back to `DEFAULT_NMS` for such a value (see
    /// [`NmsMethod::from_darknet_nms_kind`](crate::NmsMethod::from_darknet_nms_kind)); this crate
    /// reports it instead so that a typo in a cfg is seen.
    #[error("unknown darknet nms_kind {0:?}: expected default, greedynms, diounms or cornersnms")]
    UnknownDarknetNmsKind(String),
}

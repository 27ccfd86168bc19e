//! The crate's one error type.
//!
//! Every fallible constructor (`try_new`, `validate`) and every per-frame call returns
//! [`RangingError`]. Configuration errors are found once, at construction; the per-frame
//! errors are about the input of that frame (a non-finite box, a bad time step) and name the
//! offending item.

use alloc::string::String;

/// What is wrong with one observation passed to [`FrameRanger::locate`](crate::FrameRanger::locate).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObservationIssue {
    /// A box coordinate is NaN or infinite.
    NonFiniteBox,
    /// `xmax <= xmin` or `ymax <= ymin`: the box has zero or negative width or height.
    NonPositiveSize,
    /// The confidence is NaN, negative or above 1.
    InvalidConfidence,
}

impl core::fmt::Display for ObservationIssue {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NonFiniteBox => "a box coordinate is NaN or infinite",
            Self::NonPositiveSize => "the box has zero or negative width or height",
            Self::InvalidConfidence => "the confidence is not a number in [0, 1]",
        })
    }
}

/// What is wrong with one data line of a calibration CSV file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CsvIssue {
    /// The first non-empty line is not `class,xmin,ymin,xmax,ymax,distance_m`.
    BadHeader,
    /// The file has a header but no data line.
    NoData,
    /// The line does not have exactly six comma-separated fields.
    FieldCount {
        /// How many fields the line had.
        found: usize,
    },
    /// A numeric field does not parse as a finite number.
    BadNumber {
        /// The column's name, from the header.
        column: &'static str,
    },
    /// The class is not in the real-size table (Table I and its extensions).
    UnknownClass {
        /// The class name as written in the file.
        class: String,
    },
    /// The box has zero or negative width or height.
    NonPositiveSize,
    /// The distance is zero or negative.
    NonPositiveDistance,
}

impl core::fmt::Display for CsvIssue {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BadHeader => {
                f.write_str("expected the header `class,xmin,ymin,xmax,ymax,distance_m`")
            }
            Self::NoData => f.write_str("no data line after the header"),
            Self::FieldCount { found } => {
                write!(f, "expected 6 comma-separated fields, found {found}")
            }
            Self::BadNumber { column } => write!(f, "column `{column}` is not a finite number"),
            Self::UnknownClass { class } => {
                write!(f, "class `{class}` is not in the real-size table")
            }
            Self::NonPositiveSize => f.write_str("the box has zero or negative width or height"),
            Self::NonPositiveDistance => f.write_str("distance_m must be positive"),
        }
    }
}

/// Everything that can go wrong in this crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RangingError {
    /// The horizontal field of view must lie strictly between 0 and 180 degrees.
    #[error("field of view {fov_deg} deg is outside (0, 180)")]
    InvalidFov {
        /// The rejected value.
        fov_deg: f64,
    },
    /// An image resolution has a zero side.
    #[error("resolution {width_px}x{height_px} px has a zero side")]
    InvalidResolution {
        /// Width in pixels.
        width_px: u32,
        /// Height in pixels.
        height_px: u32,
    },
    /// A real size W (Table I) is not a finite positive number of centimetres.
    #[error("real size of `{class}` is {real_size_cm} cm; it must be finite and positive")]
    InvalidRealSize {
        /// The class name.
        class: String,
        /// The rejected value.
        real_size_cm: f64,
    },
    /// A class name in the real-size table is empty.
    #[error("a class name in the real-size table is empty")]
    EmptyClassName,
    /// The Eq. 9 slope `a` must be finite and positive and `b` finite.
    #[error("calibration a = {a}, b = {b}: a must be finite and positive, b finite")]
    InvalidCalibration {
        /// Slope in m*px/cm.
        a: f64,
        /// Offset in metres.
        b: f64,
    },
    /// The weight lambda of Eq. 12 must lie in [0, 1].
    #[error("lambda {lambda} is outside [0, 1]")]
    InvalidLambda {
        /// The rejected value.
        lambda: f64,
    },
    /// A configuration value is out of its range; `expected` says the range.
    #[error("parameter `{name}` = {value}: expected {expected}")]
    InvalidParameter {
        /// The field's name.
        name: &'static str,
        /// The rejected value (counts are converted to f64).
        value: f64,
        /// The accepted range, in words.
        expected: &'static str,
    },
    /// One observation of a frame is unusable.
    #[error("observation {index}: {issue}")]
    InvalidObservation {
        /// Its index in the slice passed to `locate`.
        index: usize,
        /// What is wrong with it.
        issue: ObservationIssue,
    },
    /// The time step of a filter update must be finite and positive.
    #[error("time step {dt_s} s must be finite and positive")]
    InvalidTimeStep {
        /// The rejected value.
        dt_s: f64,
    },
    /// The lifebuoy's own speed must be finite.
    #[error("own speed {own_speed_mps} m/s is not finite")]
    InvalidSpeed {
        /// The rejected value.
        own_speed_mps: f64,
    },
    /// A distance passed to a filter or to the speed controller must be finite and >= 0.
    #[error("distance {distance_m} m must be finite and non-negative")]
    InvalidDistance {
        /// The rejected value.
        distance_m: f64,
    },
    /// A bearing passed to the speed controller must be finite.
    #[error("bearing {bearing_deg} deg is not finite")]
    InvalidBearing {
        /// The rejected value.
        bearing_deg: f64,
    },
    /// One calibration sample is unusable.
    #[error("calibration sample {index}: W/w and distance must be finite and positive")]
    InvalidSample {
        /// Its index in the sample slice.
        index: usize,
    },
    /// Least squares needs at least two distinct values of W/w.
    #[error(
        "calibration needs at least two distinct W/w values, got {distinct} in {samples} samples"
    )]
    DegenerateCalibration {
        /// How many distinct W/w values the set had (0 or 1).
        distinct: usize,
        /// How many samples the set had.
        samples: usize,
    },
    /// A sample so extreme (values near `f64::MAX`) that its Eq. 9 residual overflows.
    #[error(
        "calibration sample {index}: its Eq. 9 residual overflows (distance or W/w near the f64 range)"
    )]
    CalibrationOutOfRange {
        /// Its index in the sample slice.
        index: usize,
    },
    /// A calibration CSV line is malformed.
    #[error("calibration CSV line {line}: {issue}")]
    Csv {
        /// 1-based line number in the text.
        line: usize,
        /// What is wrong with it.
        issue: CsvIssue,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = core::result::Result<T, RangingError>;

/// Checks that `value` is finite and strictly positive, else names it.
pub(crate) fn require_positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(RangingError::InvalidParameter {
            name,
            value,
            expected: "a finite number > 0",
        })
    }
}

/// Checks that `value` is finite and not negative, else names it.
pub(crate) fn require_non_negative(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(RangingError::InvalidParameter {
            name,
            value,
            expected: "a finite number >= 0",
        })
    }
}

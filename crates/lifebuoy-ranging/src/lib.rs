#![no_std]
#![forbid(unsafe_code)]
// Library code returns typed errors instead of panicking; tests may unwrap.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]
#![warn(missing_docs)]
//! Position detection of a person in the water for an autonomous rescue lifebuoy: §V of
//! *Drowning Detection Algorithm for Intelligent Lifebuoy* (the paper), as plain `no_std`
//! arithmetic on the detector's boxes.
//!
//! Per frame, [`FrameRanger::locate`] takes the detections after NMS and does
//! - **identification** (Eq. 4): the sum of the body parts' confidences must exceed
//!   P_thresh = 0.8 ([`mod@identify`]);
//! - **bearing** (Eq. 5, or the exact pinhole angle) of every body part, the outlier
//!   [vote], and the confidence-weighted mean (Eq. 6) ([`bearing`]);
//! - **distance** from the box diagonal (Eq. 8) and the part's real size (Table I,
//!   [`RealSizeTable`]) by `D = a·W/w + b` (Eq. 9; a = 66.38, b = −2.71 from Eq. 13), the vote
//!   and the weighted mean (Eq. 10) ([`distance`]).
//!
//! Then, across frames, a [temporal] filter corrects the distance (Eq. 11-12, or a
//! [Kalman filter](kalman)), and the [speed controller](speed) turns it into the §V.C speed
//! levels. [`calibrate`] fits a and b to samples of known distance.
//!
//! # Several people
//! The paper fuses all parts of a frame into one person. For more than one person in the
//! water, [`FrameRanger::locate_persons`] first [groups](group) the parts into persons and
//! runs Eq. 4-10 per person; a [`PersonTracker`] follows them over frames
//! ([`track`]: constant-velocity bearing and range axes, the own speed as control, gated
//! Hungarian [assignment](assign), M-of-N confirmation), and a [`TargetSelector`] chooses
//! the one to steer to, with hysteresis ([`target`]). With one person this gives exactly the
//! single-person numbers.
//!
//! # Units and conventions
//! Distances in metres, real sizes W in centimetres, boxes and box diagonals in pixels,
//! angles in degrees, speeds in m/s, times in seconds; field names carry the unit.
//! Bearings: 0° straight ahead, **negative = left**, the image edges at ±ω/2.
//! Boxes are `xyxy` in pixels of the frame at the [`Camera`]'s resolution.
//!
//! # Resolution
//! Eq. 13 was fitted on **1920 × 1080** images (ω = 120°); that is the default
//! [`Calibration`]'s reference resolution. Box diagonals of frames at another resolution are
//! scaled by `reference_width_px / width_px` before Eq. 9; a different aspect ratio is
//! treated as a vertical crop or extension of the same horizontal field of view (square
//! pixels). See [`distance`] for the reasoning.
//!
//! # Example
//! ```
//! use lifebuoy_ranging::speed::{SpeedConfig, SpeedController, SpeedLevel};
//! use lifebuoy_ranging::temporal::{RangeFilter, TemporalConfig, TemporalFilter};
//! use lifebuoy_ranging::{BBox, FrameRanger, PartObservation, RangingConfig};
//!
//! # fn main() -> Result<(), lifebuoy_ranging::RangingError> {
//! let ranger = FrameRanger::try_new(RangingConfig::default())?; // the paper's setup
//! let mut filter = TemporalFilter::try_new(TemporalConfig::default())?; // Eq. 11-12
//! let mut speed = SpeedController::try_new(SpeedConfig::default())?;
//!
//! // One 1920 x 1080 frame: a face whose box diagonal is 200 px, left of centre.
//! let face = BBox::new(420.0, 300.0, 540.0, 460.0); // 120 x 160 px
//! let frame = ranger.locate(&[PartObservation::new("face", face, 0.9)])?;
//! assert!(frame.identified); // 0.9 > 0.8 (Eq. 4)
//! assert_eq!(frame.bearing_deg, Some(-30.0)); // centre x = 480 (Eq. 5)
//! let d_img = frame.distance_m.unwrap_or_default(); // 66.38 * 30 / 200 - 2.71 (Eq. 13)
//! assert!((d_img - 7.247).abs() < 1e-9);
//!
//! let distance_m = filter.update(frame.distance_m, 0.0, 0.04)?; // own speed, dt
//! let command = speed.update(distance_m, frame.bearing_deg)?;
//! assert_eq!((command.level, command.speed_mps), (SpeedLevel::Cruise, 2.0));
//! # Ok(())
//! # }
//! ```
//!
//! # Features
//! `std` (default) only adds `std` integration of the error type; the crate is always
//! `#![no_std]` with `alloc`, and all math goes through `libm`.
//!
//! `serde` (off by default, still `no_std`: serde with `alloc` only) derives `Serialize` and
//! `Deserialize` for every configuration type ([`RangingConfig`] and everything in it,
//! [`TemporalConfig`], [`SpeedConfig`]) and `Serialize` for the outputs ([`FrameMeasurement`],
//! [`SpeedCommand`], [`SpeedLevel`], [`Identification`], [`CalibrationFit`]). Keys are the
//! field names (they carry the units); a missing key takes its [`Default`] value, an unknown
//! key is an error, and a loaded configuration has passed its `validate`, so a value out of
//! range is an error naming its key. In TOML, the paper's setup with a wider camera:
//! ```toml
//! [camera]
//! fov_deg = 90.0
//!
//! [real_sizes]   # replaces Table I as a whole: list every body-part class, in cm
//! face = 30.0
//! hand = 20.0
//! ```

extern crate alloc;
#[cfg(any(test, feature = "std"))]
extern crate std;

pub mod assign;
pub mod bearing;
pub mod calibrate;
pub mod camera;
pub mod distance;
pub mod error;
pub mod group;
pub mod identify;
pub mod kalman;
pub mod observation;
pub mod ranger;
pub mod real_size;
#[cfg(feature = "serde")]
mod serde_support;
pub mod speed;
pub mod target;
pub mod temporal;
pub mod track;
pub mod vote;

pub use assign::min_cost_assignment;
pub use bearing::{BearingMapper, BearingModel};
pub use calibrate::{
    CalibrationFit, CalibrationSample, fit_calibration, fit_calibration_csv, parse_calibration_csv,
    rmse_m,
};
pub use camera::Camera;
pub use distance::{Calibration, DistanceModel};
pub use error::{CsvIssue, ObservationIssue, RangingError};
pub use group::{GroupingConfig, PartGeometry, group_parts};
pub use identify::{Identification, PAPER_IDENTIFICATION_THRESHOLD, identify};
pub use kalman::{KalmanConfig, KalmanFilter};
pub use lifebuoy_postprocess::BBox;
pub use observation::PartObservation;
pub use ranger::{
    FrameMeasurement, FramePersons, FrameRanger, ObservationRange, PersonMeasurement, RangingConfig,
};
pub use real_size::{PERSON_REAL_SIZE_CM, RealSize, RealSizeTable, TABLE_I_CM};
pub use speed::{SpeedCommand, SpeedConfig, SpeedController, SpeedLevel};
pub use target::{TargetConfig, TargetPolicy, TargetSelector};
pub use temporal::{
    BlendConfig, BlendFilter, Passthrough, RangeFilter, TemporalConfig, TemporalFilter,
};
pub use track::{PersonTracker, Track, TrackerConfig};
pub use vote::{Ballot, Tolerance, VoteConfig, vote_weighted_mean};

#![no_std]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]
//! placeholder

extern crate alloc;
#[cfg(any(test, feature = "std"))]
extern crate std;

pub mod bearing;
pub mod calibrate;
pub mod camera;
pub mod distance;
pub mod error;
pub mod identify;
pub mod kalman;
pub mod observation;
pub mod ranger;
pub mod real_size;
pub mod speed;
pub mod temporal;
pub mod vote;

pub use bearing::{BearingMapper, BearingModel};
pub use camera::Camera;
pub use distance::{Calibration, DistanceModel};
pub use error::{CsvIssue, ObservationIssue, RangingError};
pub use identify::{Identification, identify};
pub use observation::{BoxXyxy, PartObservation};
pub use ranger::{FrameMeasurement, FrameRanger, ObservationRange, RangingConfig};
pub use real_size::{RealSize, RealSizeTable};
pub use vote::{Ballot, Tolerance, VoteConfig, vote_weighted_mean};

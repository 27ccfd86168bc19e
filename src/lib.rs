//! lifebuoy: drowning detection for an autonomous rescue lifebuoy.
pub use lifebuoy_core as core;
pub use lifebuoy_postprocess as postprocess;
pub use lifebuoy_ranging as ranging;

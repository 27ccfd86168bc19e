//! Speed levels (§V.C): full speed far out, about 2 m/s between 10 m and 3 m, and at least
//! 1 m/s below 3 m, coasting in; with hysteresis so that the command does not chatter when
//! the distance estimate hovers at a boundary.
//!
//! # Hysteresis
//! Slowing down happens exactly at the paper's thresholds; speeding up again only once the
//! distance exceeds a threshold by `hysteresis_m`. Erring on the slow side is the safe side
//! near a person in the water. From [`SpeedLevel::Search`] (no target) the level is taken
//! from the thresholds alone.

use crate::error::{RangingError, Result, require_non_negative};

/// The speed level of a command.
///
/// With the `serde` feature it serializes as its name in snake case (`"full"`, `"cruise"`,
/// `"coast"`, `"search"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(rename_all = "snake_case")
)]
pub enum SpeedLevel {
    /// Beyond the far threshold (paper: > 10 m): the highest speed.
    Full,
    /// Between the thresholds (paper: 3-10 m): about 2 m/s.
    Cruise,
    /// Inside the near threshold (paper: < 3 m): not less than 1 m/s, coasting in.
    Coast,
    /// No target: stop (or the mission's search speed) until a person is identified.
    Search,
}

impl SpeedLevel {
    /// Order from near to far; `None` for Search.
    fn rank(self) -> Option<u8> {
        match self {
            Self::Coast => Some(0),
            Self::Cruise => Some(1),
            Self::Full => Some(2),
            Self::Search => None,
        }
    }

    /// The farther of two levels.
    fn max_rank(self, other: Self) -> Self {
        if self.rank() >= other.rank() {
            self
        } else {
            other
        }
    }
}

/// Thresholds and speeds of the levels. `Default` is §V.C.
///
/// With the `serde` feature, a table of its fields; missing keys take the defaults and the
/// result is [validated](Self::validate) (so the thresholds and speeds must still be ordered
/// after the missing keys are filled in).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct SpeedConfig {
    /// Full speed beyond this distance, m (paper: 10).
    pub full_above_m: f64,
    /// Coast below this distance, m (paper: 3).
    pub coast_below_m: f64,
    /// Speed up again only this far beyond a threshold, m (default 0.5; not from the paper).
    pub hysteresis_m: f64,
    /// Full speed, m/s (paper: "up to 5 m/s", §I).
    pub full_speed_mps: f64,
    /// Cruise speed, m/s (paper: "about 2 m/s").
    pub cruise_speed_mps: f64,
    /// Coasting speed, m/s (paper: "not less than 1 m/s").
    pub coast_speed_mps: f64,
    /// Speed without a target, m/s (default 0: hold, the mission decides how to search).
    pub search_speed_mps: f64,
}

impl Default for SpeedConfig {
    fn default() -> Self {
        Self {
            full_above_m: 10.0,
            coast_below_m: 3.0,
            hysteresis_m: 0.5,
            full_speed_mps: 5.0,
            cruise_speed_mps: 2.0,
            coast_speed_mps: 1.0,
            search_speed_mps: 0.0,
        }
    }
}

impl SpeedConfig {
    /// Checks `0 < coast_below_m < full_above_m`, `0 <= hysteresis_m < full − coast`, and
    /// finite speeds with `full >= cruise >= coast >= 0`, `search >= 0`.
    pub fn validate(&self) -> Result<()> {
        let invalid = |name, value, expected| RangingError::InvalidParameter {
            name,
            value,
            expected,
        };
        if !(self.coast_below_m > 0.0 && self.coast_below_m.is_finite()) {
            return Err(invalid(
                "speed.coast_below_m",
                self.coast_below_m,
                "a finite number > 0",
            ));
        }
        if !(self.full_above_m > self.coast_below_m && self.full_above_m.is_finite()) {
            return Err(invalid(
                "speed.full_above_m",
                self.full_above_m,
                "finite, > coast_below_m",
            ));
        }
        let band = self.full_above_m - self.coast_below_m;
        if !(self.hysteresis_m >= 0.0 && self.hysteresis_m < band) {
            return Err(invalid(
                "speed.hysteresis_m",
                self.hysteresis_m,
                ">= 0 and < full_above_m - coast_below_m",
            ));
        }
        require_non_negative("speed.coast_speed_mps", self.coast_speed_mps)?;
        require_non_negative("speed.search_speed_mps", self.search_speed_mps)?;
        if !(self.cruise_speed_mps >= self.coast_speed_mps && self.cruise_speed_mps.is_finite()) {
            return Err(invalid(
                "speed.cruise_speed_mps",
                self.cruise_speed_mps,
                "finite, >= coast",
            ));
        }
        if !(self.full_speed_mps >= self.cruise_speed_mps && self.full_speed_mps.is_finite()) {
            return Err(invalid(
                "speed.full_speed_mps",
                self.full_speed_mps,
                "finite, >= cruise",
            ));
        }
        Ok(())
    }

    /// The speed of a level, m/s.
    pub fn speed_mps(&self, level: SpeedLevel) -> f64 {
        match level {
            SpeedLevel::Full => self.full_speed_mps,
            SpeedLevel::Cruise => self.cruise_speed_mps,
            SpeedLevel::Coast => self.coast_speed_mps,
            SpeedLevel::Search => self.search_speed_mps,
        }
    }

    /// The level from the thresholds alone (§V.C): > full_above → Full, < coast_below →
    /// Coast, else Cruise (both boundaries belong to Cruise).
    pub fn level_without_hysteresis(&self, distance_m: f64) -> SpeedLevel {
        if distance_m > self.full_above_m {
            SpeedLevel::Full
        } else if distance_m < self.coast_below_m {
            SpeedLevel::Coast
        } else {
            SpeedLevel::Cruise
        }
    }

    /// The next level from the current one (see the [module documentation](self)).
    fn next_level(&self, current: SpeedLevel, distance_m: f64) -> SpeedLevel {
        let raw = self.level_without_hysteresis(distance_m);
        match (current.rank(), raw.rank()) {
            (Some(now), Some(new)) if new > now => {
                // Speeding up: the thresholds moved out by the hysteresis.
                self.level_without_hysteresis(distance_m - self.hysteresis_m)
                    .max_rank(current)
            }
            _ => raw,
        }
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(SpeedConfig as "SpeedConfig" via SpeedConfigFields {
    full_above_m: f64,
    coast_below_m: f64,
    hysteresis_m: f64,
    full_speed_mps: f64,
    cruise_speed_mps: f64,
    coast_speed_mps: f64,
    search_speed_mps: f64,
});

/// What the lifebuoy should do this frame (with the `serde` feature, `Serialize` only).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct SpeedCommand {
    /// The level.
    pub level: SpeedLevel,
    /// Commanded speed, m/s.
    pub speed_mps: f64,
    /// Relative heading to steer to, degrees, negative = left (the fused bearing, Eq. 6), in
    /// a frame that measured one; `None` = hold the current course: without a target, and
    /// while the distance is only predicted. (A relative heading repeated from an earlier
    /// frame would turn the lifebuoy by it again at every frame; having turned towards the
    /// person, holding the course keeps closing on them.)
    pub heading_deg: Option<f64>,
}

/// The stateful speed-level controller (§V.C).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedController {
    config: SpeedConfig,
    level: SpeedLevel,
    heading_deg: Option<f64>,
}

impl SpeedController {
    /// Validates the configuration; starts in [`SpeedLevel::Search`].
    pub fn try_new(config: SpeedConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            level: SpeedLevel::Search,
            heading_deg: None,
        })
    }

    /// The current level.
    pub fn level(&self) -> SpeedLevel {
        self.level
    }

    /// One frame: `distance_m` is the filtered distance (`None` = no target), `bearing_deg`
    /// the frame's fused bearing if any. Errors on a non-finite or negative distance or a
    /// non-finite bearing, leaving the controller unchanged.
    pub fn update(
        &mut self,
        distance_m: Option<f64>,
        bearing_deg: Option<f64>,
    ) -> Result<SpeedCommand> {
        if let Some(d) = distance_m.filter(|d| !(d.is_finite() && *d >= 0.0)) {
            return Err(RangingError::InvalidDistance { distance_m: d });
        }
        if let Some(b) = bearing_deg.filter(|b| !b.is_finite()) {
            return Err(RangingError::InvalidBearing { bearing_deg: b });
        }
        match distance_m {
            None => {
                self.level = SpeedLevel::Search;
                self.heading_deg = None;
            }
            Some(d) => {
                self.level = self.config.next_level(self.level, d);
                self.heading_deg = bearing_deg;
            }
        }
        Ok(SpeedCommand {
            level: self.level,
            speed_mps: self.config.speed_mps(self.level),
            heading_deg: self.heading_deg,
        })
    }

    /// Back to [`SpeedLevel::Search`], forgetting the heading.
    pub fn reset(&mut self) {
        self.level = SpeedLevel::Search;
        self.heading_deg = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec::Vec;

    fn controller() -> SpeedController {
        SpeedController::try_new(SpeedConfig::default()).unwrap()
    }

    fn levels(distances: &[f64]) -> Vec<SpeedLevel> {
        let mut c = controller();
        distances
            .iter()
            .map(|&d| c.update(Some(d), Some(0.0)).unwrap().level)
            .collect()
    }

    #[test]
    fn paper_levels_and_speeds() {
        use SpeedLevel::*;
        assert_eq!(levels(&[12.0]), [Full]);
        assert_eq!(levels(&[7.52]), [Cruise]);
        assert_eq!(levels(&[10.0]), [Cruise]);
        assert_eq!(levels(&[3.0]), [Cruise]);
        assert_eq!(levels(&[2.0]), [Coast]);
        let c = SpeedConfig::default();
        assert_eq!(
            [Full, Cruise, Coast, Search].map(|l| c.speed_mps(l)),
            [5.0, 2.0, 1.0, 0.0]
        );
    }

    #[test]
    fn approach_slows_at_the_thresholds() {
        use SpeedLevel::*;
        assert_eq!(
            levels(&[20.0, 10.01, 9.99, 3.01, 2.99, 0.5]),
            [Full, Full, Cruise, Cruise, Coast, Coast]
        );
    }

    #[test]
    fn jitter_at_a_boundary_does_not_chatter() {
        use SpeedLevel::*;
        // Hovering around 10 m within the 0.5 m band: stays at Cruise once slowed.
        assert_eq!(levels(&[9.9, 10.2, 9.8, 10.4, 10.49]), [Cruise; 5]);
        assert_eq!(levels(&[9.9, 10.51]), [Cruise, Full]);
        // Around 3 m: Coast until beyond 3.5 m; far beyond the far band goes straight to Full.
        assert_eq!(
            levels(&[2.9, 3.2, 3.49, 3.6]),
            [Coast, Coast, Coast, Cruise]
        );
        assert_eq!(levels(&[2.0, 10.4, 10.6]), [Coast, Cruise, Full]);
    }

    #[test]
    fn lost_target_searches_and_the_course_is_held_while_predicting() {
        let mut c = controller();
        let cmd = c.update(Some(7.0), Some(-39.6)).unwrap();
        assert_eq!(cmd.heading_deg, Some(-39.6));
        // Predicted only: the level follows the distance, the course is held (not turned
        // by -39.6 deg once more).
        let cmd = c.update(Some(6.8), None).unwrap();
        assert_eq!((cmd.level, cmd.heading_deg), (SpeedLevel::Cruise, None));
        let cmd = c.update(None, None).unwrap();
        assert_eq!(
            cmd,
            SpeedCommand {
                level: SpeedLevel::Search,
                speed_mps: 0.0,
                heading_deg: None
            }
        );
        // From Search the thresholds alone decide, with no hysteresis.
        assert_eq!(
            c.update(Some(10.2), Some(1.0)).unwrap().level,
            SpeedLevel::Full
        );
    }

    #[test]
    fn bad_inputs_and_configs_are_typed() {
        let mut c = controller();
        assert!(matches!(
            c.update(Some(f64::NAN), None),
            Err(RangingError::InvalidDistance { .. })
        ));
        assert!(matches!(
            c.update(Some(-1.0), None),
            Err(RangingError::InvalidDistance { .. })
        ));
        assert!(matches!(
            c.update(Some(1.0), Some(f64::NAN)),
            Err(RangingError::InvalidBearing { .. })
        ));
        assert_eq!(c.level(), SpeedLevel::Search);
        let bad = [
            SpeedConfig {
                coast_below_m: 0.0,
                ..SpeedConfig::default()
            },
            SpeedConfig {
                full_above_m: 2.0,
                ..SpeedConfig::default()
            },
            SpeedConfig {
                hysteresis_m: 7.0,
                ..SpeedConfig::default()
            },
            SpeedConfig {
                hysteresis_m: f64::NAN,
                ..SpeedConfig::default()
            },
            SpeedConfig {
                cruise_speed_mps: 0.5,
                ..SpeedConfig::default()
            },
            SpeedConfig {
                full_speed_mps: 1.5,
                ..SpeedConfig::default()
            },
            SpeedConfig {
                search_speed_mps: -1.0,
                ..SpeedConfig::default()
            },
        ];
        for config in bad {
            assert!(SpeedController::try_new(config).is_err(), "{config:?}");
        }
    }

    proptest::proptest! {
        #[test]
        fn jitter_within_the_band_switches_at_most_once(
            threshold_is_far in proptest::bool::ANY,
            jitter in proptest::collection::vec(-0.49f64..0.49, 1..100),
        ) {
            // Distances hovering within ±h of a threshold (h = 0.5 m): one switch at most.
            let c = SpeedConfig::default();
            let threshold = if threshold_is_far { c.full_above_m } else { c.coast_below_m };
            let mut controller = controller();
            let mut switches = 0;
            let mut last = None;
            for j in jitter {
                let level = controller.update(Some(threshold + j), None).unwrap().level;
                if last.is_some_and(|l| l != level) {
                    switches += 1;
                }
                last = Some(level);
            }
            proptest::prop_assert!(switches <= 1, "{switches} switches");
        }
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn default_round_trips() {
            assert_round_trips(&SpeedConfig::default());
        }

        #[test]
        fn missing_keys_take_the_defaults() {
            let c: SpeedConfig = toml::from_str("full_speed_mps = 4.0").unwrap();
            let expected = SpeedConfig {
                full_speed_mps: 4.0,
                ..SpeedConfig::default()
            };
            assert_eq!(c, expected);
        }

        #[test]
        fn unknown_key_is_named() {
            let e = toml_error::<SpeedConfig>("full_speed = 4.0");
            assert!(e.contains("unknown field `full_speed`"), "{e}");
        }

        #[test]
        fn out_of_range_values_are_named() {
            let e = toml_error::<SpeedConfig>("coast_speed_mps = -1.0");
            assert_eq!(
                e,
                "parameter `speed.coast_speed_mps` = -1: expected a finite number >= 0"
            );
            // Ordered against the defaults of the missing keys: cruise 2 m/s > full 1.5 m/s.
            let e = toml_error::<SpeedConfig>("full_speed_mps = 1.5");
            assert!(e.contains("`speed.full_speed_mps` = 1.5"), "{e}");
            let e = json_error::<SpeedConfig>(r#"{"coast_below_m": 12.0}"#);
            assert!(e.contains("`speed.full_above_m` = 10"), "{e}");
        }

        #[test]
        fn commands_serialize_with_level_names() {
            let mut c = SpeedController::try_new(SpeedConfig::default()).unwrap();
            let command = c.update(Some(7.0), Some(-12.5)).unwrap();
            assert_eq!(
                serde_json::to_string(&command).unwrap(),
                r#"{"level":"cruise","speed_mps":2.0,"heading_deg":-12.5}"#
            );
            let command = c.update(None, None).unwrap();
            assert_eq!(
                serde_json::to_string(&command).unwrap(),
                r#"{"level":"search","speed_mps":0.0,"heading_deg":null}"#
            );
        }
    }
}

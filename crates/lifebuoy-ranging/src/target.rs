//! Which person to steer to, and holding on to them.
//!
//! Only confirmed tracks ([`crate::track`]) are candidates. A [`TargetPolicy`] ranks them;
//! hysteresis keeps the choice: the target changes only when
//! - it has not been seen for more than [`TargetConfig::switch_after_lost_s`] (or its track
//!   was deleted) and another confirmed person was seen within that time, or
//! - with [`TargetPolicy::Nearest`], another confirmed person seen in this frame is nearer
//!   than the target by more than [`TargetConfig::nearer_margin_m`].
//!
//! Without hysteresis, two people at similar ranges would make the lifebuoy turn back and
//! forth between them with the noise of the ranging, reaching neither. Ties are broken by the
//! lower track ID (the person seen first).

use crate::error::{Result, require_non_negative};
use crate::track::Track;

/// How the target is chosen among the confirmed tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum TargetPolicy {
    /// The nearest (by the track's estimated range): the first one a lifebuoy can reach.
    #[default]
    Nearest,
    /// The highest accumulated Eq. 4 confidence: the most certainly a person.
    MostConfident,
    /// The one seen first (the lowest track ID).
    FirstSeen,
}

/// Parameters of the [`TargetSelector`].
///
/// With the `serde` feature, a table of its fields, e.g.
/// `target = { policy = "nearest", switch_after_lost_s = 1.0, nearer_margin_m = 2.0 }`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct TargetConfig {
    /// The ranking (default [`TargetPolicy::Nearest`]).
    pub policy: TargetPolicy,
    /// The target may change once it has not been seen for longer than this, s (default 1).
    pub switch_after_lost_s: f64,
    /// [`TargetPolicy::Nearest`] only: another person must be nearer by more than this to
    /// take over, m (default 2).
    pub nearer_margin_m: f64,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            policy: TargetPolicy::default(),
            switch_after_lost_s: 1.0,
            nearer_margin_m: 2.0,
        }
    }
}

impl TargetConfig {
    /// Checks that both values are finite and ≥ 0.
    pub fn validate(&self) -> Result<()> {
        require_non_negative("target.switch_after_lost_s", self.switch_after_lost_s)?;
        require_non_negative("target.nearer_margin_m", self.nearer_margin_m)
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(TargetConfig as "TargetConfig" via TargetConfigFields {
    policy: TargetPolicy,
    switch_after_lost_s: f64,
    nearer_margin_m: f64,
});

/// Chooses the target frame by frame (see the [module documentation](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct TargetSelector {
    config: TargetConfig,
    current: Option<u64>,
}

impl TargetSelector {
    /// Validates the configuration.
    pub fn try_new(config: TargetConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            current: None,
        })
    }

    /// The current target's track ID.
    pub fn current(&self) -> Option<u64> {
        self.current
    }

    /// Forgets the target.
    pub fn reset(&mut self) {
        self.current = None;
    }

    /// Updates and returns the target among `tracks` (after this frame's
    /// [`PersonTracker::update`](crate::PersonTracker::update)).
    pub fn choose(&mut self, tracks: &[Track]) -> Option<u64> {
        let config = self.config;
        let current = self
            .current
            .and_then(|id| tracks.iter().find(|t| t.id() == id && t.confirmed()));
        let recent = |t: &&Track| t.confirmed() && t.since_seen_s() <= config.switch_after_lost_s;
        self.current = match current {
            Some(cur) if cur.since_seen_s() <= config.switch_after_lost_s => {
                let nearer = (config.policy == TargetPolicy::Nearest)
                    .then(|| {
                        tracks
                            .iter()
                            .filter(|t| {
                                t.confirmed() && t.since_seen_s() == 0.0 && t.id() != cur.id()
                            })
                            .filter(|t| t.range_m() < cur.range_m() - config.nearer_margin_m)
                            .min_by(|a, b| self.rank(a, b))
                    })
                    .flatten();
                Some(nearer.unwrap_or(cur).id())
            }
            // Lost (or gone): the best recently seen person, else keep the coasting target.
            _ => tracks
                .iter()
                .filter(recent)
                .min_by(|a, b| self.rank(a, b))
                .or(current)
                .map(Track::id),
        };
        self.current
    }

    /// The policy's order: `Less` = better.
    fn rank(&self, a: &Track, b: &Track) -> core::cmp::Ordering {
        let by_policy = match self.config.policy {
            TargetPolicy::Nearest => a.range_m().total_cmp(&b.range_m()),
            TargetPolicy::MostConfident => b.confidence_total().total_cmp(&a.confidence_total()),
            TargetPolicy::FirstSeen => core::cmp::Ordering::Equal,
        };
        by_policy.then(a.id().cmp(&b.id()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ranger::PersonMeasurement;
    use crate::track::tests::{person, tracker};

    const DT: f64 = 0.1;

    fn selector(policy: TargetPolicy) -> TargetSelector {
        TargetSelector::try_new(TargetConfig {
            policy,
            ..TargetConfig::default()
        })
        .unwrap()
    }

    #[test]
    fn nearest_with_hysteresis() {
        let mut t = tracker(1);
        let mut s = selector(TargetPolicy::Nearest);
        assert_eq!(s.choose(t.tracks()), None);
        // Track 1 at 10 m, track 2 at 12 m: 1 is nearest.
        t.update(&[person(-20.0, 10.0), person(20.0, 12.0)], 0.0, DT)
            .unwrap();
        assert_eq!(s.choose(t.tracks()), Some(1));
        // Track 2 comes to 8.5 m: nearer, but by less than the 2 m margin: no switch.
        for d in [11.0, 10.0, 9.0, 8.5] {
            t.update(&[person(-20.0, 10.0), person(20.0, d)], 0.0, DT)
                .unwrap();
            assert_eq!(s.choose(t.tracks()), Some(1), "{d}");
        }
        // Well inside the margin for several frames: switch.
        for _ in 0..30 {
            t.update(&[person(-20.0, 10.0), person(20.0, 7.0)], 0.0, DT)
                .unwrap();
            s.choose(t.tracks());
        }
        assert_eq!(s.current(), Some(2));
    }

    #[test]
    fn a_lost_target_is_held_for_a_while_then_replaced() {
        let mut t = tracker(1);
        let mut s = selector(TargetPolicy::Nearest);
        t.update(&[person(0.0, 6.0), person(30.0, 15.0)], 0.0, DT)
            .unwrap();
        assert_eq!(s.choose(t.tracks()), Some(1));
        // Track 1 hidden: held for switch_after_lost_s = 1 s, then track 2 takes over.
        for frame in 1..=12 {
            t.update(&[person(30.0, 15.0)], 0.0, DT).unwrap();
            let expected = if frame as f64 * DT <= 1.0 + 1e-9 {
                1
            } else {
                2
            };
            assert_eq!(s.choose(t.tracks()), Some(expected), "frame {frame}");
        }
        // Track 1 back, nearer by 9 m: it takes over again (nearer by the margin).
        t.update(&[person(0.0, 6.0), person(30.0, 15.0)], 0.0, DT)
            .unwrap();
        assert_eq!(s.choose(t.tracks()), Some(1));
        // The last person coasting with nobody else: kept.
        t.update(&[], 0.0, DT).unwrap();
        assert_eq!(t.tracks().len(), 2);
        for _ in 0..12 {
            t.update(&[], 0.0, DT).unwrap();
        }
        assert_eq!(s.choose(t.tracks()), Some(1));
    }

    #[test]
    fn other_policies_and_tentative_tracks() {
        let mut t = tracker(1);
        let mut first = selector(TargetPolicy::FirstSeen);
        let mut confident = selector(TargetPolicy::MostConfident);
        let far_sure = PersonMeasurement {
            confidence_sum: 2.5,
            ..person(10.0, 20.0)
        };
        t.update(&[person(0.0, 5.0), far_sure], 0.0, DT).unwrap();
        assert_eq!(first.choose(t.tracks()), Some(1));
        assert_eq!(confident.choose(t.tracks()), Some(2));
        // Tentative tracks are never chosen.
        let mut t3 = tracker(3);
        t3.update(&[person(0.0, 5.0)], 0.0, DT).unwrap();
        assert_eq!(selector(TargetPolicy::Nearest).choose(t3.tracks()), None);
        let bad = TargetConfig {
            nearer_margin_m: -1.0,
            ..TargetConfig::default()
        };
        assert!(TargetSelector::try_new(bad).is_err());
    }
}

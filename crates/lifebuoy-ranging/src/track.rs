//! Person tracks across frames, so that each person in the water keeps one identity while
//! the lifebuoy moves, waves hide them and other people cross their bearing.
//!
//! # Model
//! A track follows one person in the lifebuoy's own polar frame, two independent
//! constant-velocity axes of the [Kalman model](crate::kalman):
//! - **bearing** θ (degrees) and its rate, with no control input: the lifebuoy turning, the
//!   person drifting across the view, all go into the rate and its process noise
//!   [`TrackerConfig::bearing_accel_std_dps2`];
//! - **range** r (metres) and the rate not explained by the lifebuoy's own motion, with the
//!   own speed along the line of sight, `v·cos θ`, as control input (the paper's Eq. 11,
//!   per track and projected: a person abeam is not closed on by going ahead).
//!
//! The measurements are a person's Eq. 6 bearing and Eq. 10 distance
//! ([`FrameRanger::locate_persons`](crate::FrameRanger::locate_persons)); only *identified*
//! persons (Eq. 4) are tracked, as the paper locates only identified persons. Each track also
//! runs the configured [temporal filter](crate::temporal) (Eq. 11-12 as the paper writes it,
//! or the Kalman filter) on its own distances: that is the `distance_filtered_m` a rescue
//! report gives, exactly what a single-person pipeline gives for one person.
//!
//! # Association
//! Per frame, every track is predicted, then tracks and measured persons are matched by a
//! minimum-cost assignment ([`min_cost_assignment`]) on the normalised distance
//! `d² = Δθ² / S_θ + Δr² / S_r` (the squared Mahalanobis distance with the diagonal
//! innovation covariance, `S = P + R`), gated at [`TrackerConfig::gate_chi2`] (a χ² with 2
//! degrees of freedom; default 11.83, the 3σ probability 99.73 %). A person that no track
//! takes starts a new, *tentative* track.
//!
//! # Life cycle
//! A track is **confirmed** once it was matched in [`TrackerConfig::confirm_hits`] of the
//! last [`TrackerConfig::confirm_window`] frames (M of N). A tentative track that did not
//! make it within its first N frames is deleted, and so is any track not matched for more
//! than [`TrackerConfig::drop_after_s`]. Until then an unmatched track coasts on its
//! prediction, so a person hidden by a wave for a second keeps their ID. IDs count up from 1
//! and are never reused.

use alloc::vec::Vec;

use crate::assign::min_cost_assignment;
use crate::error::{RangingError, Result, require_positive};
use crate::kalman::{cv_correct, cv_predict, growing_variance};
use crate::ranger::PersonMeasurement;
use crate::temporal::{RangeFilter, TemporalConfig, TemporalFilter, check_update};

/// Parameters of the [`PersonTracker`] (engineering choices; the paper has no tracker).
///
/// With the `serde` feature, a table of its fields (missing keys take the defaults; the
/// result is [validated](Self::validate)).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct TrackerConfig {
    /// Fixed part of the standard deviation of a person's measured bearing, degrees
    /// (default 2: box-centre noise).
    pub bearing_std_deg: f64,
    /// The part of a person's bearing span ([`PersonMeasurement::extent_deg`]) added to the
    /// bearing's standard deviation (default 0.25): a person's Eq. 6 bearing moves sideways
    /// as arms and hands are found or missed, by a fraction of their image width, so the
    /// bearing's standard deviation is `bearing_std_deg + fraction × extent_deg`, wide up
    /// close.
    pub part_spread_fraction: f64,
    /// Unmodelled bearing acceleration, deg/s² (default 100: the replay input has no yaw
    /// rate, and the lifebuoy turning towards its target changes every bearing by tens of
    /// degrees per second within a frame or two).
    pub bearing_accel_std_dps2: f64,
    /// Initial standard deviation of the bearing rate, deg/s (default 10).
    pub initial_bearing_rate_std_dps: f64,
    /// Fixed part of the range measurement's standard deviation, m (default 0.3).
    pub range_std_floor_m: f64,
    /// Part of the range standard deviation proportional to the range (default 0.15).
    pub range_std_fraction: f64,
    /// Unmodelled range acceleration, m/s² (default 0.5).
    pub range_accel_std_mps2: f64,
    /// Initial standard deviation of the unexplained range rate, m/s (default 1).
    pub initial_range_rate_std_mps: f64,
    /// Association gate on `d²` (default 11.83; must be > 0).
    pub gate_chi2: f64,
    /// M: matches needed within the window to confirm a track (1 to `confirm_window`).
    /// Default 1, confirmed at once: the paper acts on every identified frame, and so does a
    /// one-person mission with the defaults, exactly. At 10 frames/s or more, 3 (of 5) keeps
    /// a false identification that lasts one or two frames from ever becoming a target, at
    /// the cost of two frames' delay; at a frame every second or two, that delay is seconds.
    pub confirm_hits: u32,
    /// N: the window, frames (default 5; 1 to 32).
    pub confirm_window: u32,
    /// A track not matched for longer than this is deleted, s (default 2).
    pub drop_after_s: f64,
    /// At most this many tracks at once (default 16, 1 or more): per frame, only the
    /// `max_tracks` most confident identified persons are matched, and new tracks start only
    /// while there is room. It bounds the work of a frame on which a broken detector finds
    /// hundreds of people (the assignment is cubic in the count).
    pub max_tracks: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            bearing_std_deg: 2.0,
            part_spread_fraction: 0.25,
            bearing_accel_std_dps2: 100.0,
            initial_bearing_rate_std_dps: 10.0,
            range_std_floor_m: 0.3,
            range_std_fraction: 0.15,
            range_accel_std_mps2: 0.5,
            initial_range_rate_std_mps: 1.0,
            gate_chi2: 11.83,
            confirm_hits: 1,
            confirm_window: 5,
            drop_after_s: 2.0,
            max_tracks: 16,
        }
    }
}

impl TrackerConfig {
    /// Checks every parameter (standard deviations and times finite and > 0, the fraction
    /// ≥ 0, `1 <= confirm_hits <= confirm_window <= 32`).
    pub fn validate(&self) -> Result<()> {
        require_positive("tracking.bearing_std_deg", self.bearing_std_deg)?;
        crate::error::require_non_negative(
            "tracking.part_spread_fraction",
            self.part_spread_fraction,
        )?;
        require_positive(
            "tracking.bearing_accel_std_dps2",
            self.bearing_accel_std_dps2,
        )?;
        require_positive(
            "tracking.initial_bearing_rate_std_dps",
            self.initial_bearing_rate_std_dps,
        )?;
        require_positive("tracking.range_std_floor_m", self.range_std_floor_m)?;
        crate::error::require_non_negative("tracking.range_std_fraction", self.range_std_fraction)?;
        require_positive("tracking.range_accel_std_mps2", self.range_accel_std_mps2)?;
        require_positive(
            "tracking.initial_range_rate_std_mps",
            self.initial_range_rate_std_mps,
        )?;
        require_positive("tracking.gate_chi2", self.gate_chi2)?;
        require_positive("tracking.drop_after_s", self.drop_after_s)?;
        if self.max_tracks == 0 {
            return Err(RangingError::InvalidParameter {
                name: "tracking.max_tracks",
                value: 0.0,
                expected: "at least 1",
            });
        }
        if !(1..=32).contains(&self.confirm_window) {
            return Err(RangingError::InvalidParameter {
                name: "tracking.confirm_window",
                value: f64::from(self.confirm_window),
                expected: "1 to 32 frames",
            });
        }
        if !(1..=self.confirm_window).contains(&self.confirm_hits) {
            return Err(RangingError::InvalidParameter {
                name: "tracking.confirm_hits",
                value: f64::from(self.confirm_hits),
                expected: "1 to confirm_window",
            });
        }
        Ok(())
    }

    /// Bearing measurement variance of a person whose bearing span is `extent_deg`, deg².
    fn bearing_variance(&self, extent_deg: f64) -> f64 {
        growing_variance(self.bearing_std_deg, self.part_spread_fraction, extent_deg)
    }

    /// Range measurement variance at range `range_m`, m².
    fn range_variance(&self, range_m: f64) -> f64 {
        growing_variance(self.range_std_floor_m, self.range_std_fraction, range_m)
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(TrackerConfig as "TrackerConfig" via TrackerConfigFields {
    bearing_std_deg: f64,
    part_spread_fraction: f64,
    bearing_accel_std_dps2: f64,
    initial_bearing_rate_std_dps: f64,
    range_std_floor_m: f64,
    range_std_fraction: f64,
    range_accel_std_mps2: f64,
    initial_range_rate_std_mps: f64,
    gate_chi2: f64,
    confirm_hits: u32,
    confirm_window: u32,
    drop_after_s: f64,
    max_tracks: usize,
});

/// One constant-velocity axis: value, rate, covariance `[P_vv, P_vr, P_rr]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    value: f64,
    rate: f64,
    covariance: [f64; 3],
}

impl Axis {
    fn new(value: f64, value_var: f64, rate_std: f64) -> Self {
        Self {
            value,
            rate: 0.0,
            covariance: [value_var, 0.0, rate_std * rate_std],
        }
    }

    fn predict(&mut self, drift: f64, dt_s: f64, accel_std: f64) {
        cv_predict(
            &mut self.value,
            self.rate,
            &mut self.covariance,
            drift,
            dt_s,
            accel_std,
        );
    }

    fn correct(&mut self, measurement: f64, r_var: f64) {
        let innovation = measurement - self.value;
        cv_correct(
            &mut self.value,
            &mut self.rate,
            &mut self.covariance,
            innovation,
            r_var,
        );
    }

    /// `Δ² / S` of a measurement against the prediction.
    fn normalised_sq(&self, measurement: f64, r_var: f64) -> f64 {
        let d = measurement - self.value;
        d * d / (self.covariance[0] + r_var)
    }

    fn is_finite(&self) -> bool {
        self.value.is_finite()
            && self.rate.is_finite()
            && self.covariance.iter().all(|p| p.is_finite())
    }
}

/// One person followed over time.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    id: u64,
    bearing: Axis,
    range: Axis,
    range_filter: TemporalFilter,
    distance_filtered_m: Option<f64>,
    /// Bit k set: matched k frames ago (bit 0 = this frame).
    hits: u32,
    frames: u32,
    confirmed: bool,
    since_seen_s: f64,
    age_s: f64,
    confidence_total: f64,
    person: Option<usize>,
}

impl Track {
    /// The track's ID (from 1, never reused).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Whether it has been confirmed (M of N).
    pub fn confirmed(&self) -> bool {
        self.confirmed
    }

    /// Estimated bearing, degrees, negative = left.
    pub fn bearing_deg(&self) -> f64 {
        self.bearing.value
    }

    /// Estimated range of the association filter, m (≥ 0).
    pub fn range_m(&self) -> f64 {
        self.range.value.max(0.0)
    }

    /// The configured temporal filter's distance for this person, m (`None` once that
    /// filter has dropped its own track).
    pub fn distance_filtered_m(&self) -> Option<f64> {
        self.distance_filtered_m
    }

    /// Time since the track was last matched, s (0 in a frame that matched it).
    pub fn since_seen_s(&self) -> f64 {
        self.since_seen_s
    }

    /// Time since the track started, s.
    pub fn age_s(&self) -> f64 {
        self.age_s
    }

    /// Σ of Eq. 4 sums over the frames that matched it.
    pub fn confidence_total(&self) -> f64 {
        self.confidence_total
    }

    /// The index of the person it was matched with in the last update, if any.
    pub fn person(&self) -> Option<usize> {
        self.person
    }
}

/// Follows the persons of successive frames (see the [module documentation](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct PersonTracker {
    config: TrackerConfig,
    range_filter: TemporalConfig,
    tracks: Vec<Track>,
    next_id: u64,
}

impl PersonTracker {
    /// Validates both configurations; `range_filter` is the filter each track runs on its
    /// distances.
    pub fn try_new(config: TrackerConfig, range_filter: TemporalConfig) -> Result<Self> {
        config.validate()?;
        TemporalFilter::try_new(range_filter)?;
        Ok(Self {
            config,
            range_filter,
            tracks: Vec::new(),
            next_id: 1,
        })
    }

    /// The settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The live tracks, oldest first.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// The track with this ID, if it is alive.
    pub fn track(&self, id: u64) -> Option<&Track> {
        self.tracks.iter().find(|t| t.id == id)
    }

    /// Forgets every track (IDs keep counting up).
    pub fn reset(&mut self) {
        self.tracks.clear();
    }

    /// One frame: predicts every track over `dt_s` with the lifebuoy's own speed
    /// `own_speed_mps`, matches the identified `persons`, starts tracks for the unmatched
    /// ones and deletes stale ones. Returns the track ID given to each person (`None` for
    /// the persons not identified). Pass an empty slice for a frame without a measurement.
    ///
    /// Errors, leaving the tracker unchanged: those of
    /// [`RangeFilter::update`] for `dt_s` and `own_speed_mps`, and
    /// [`RangingError::InvalidDistance`] / [`RangingError::InvalidBearing`] for an
    /// identified person whose distance is not finite and ≥ 0 or whose bearing is not finite.
    pub fn update(
        &mut self,
        persons: &[PersonMeasurement],
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<Vec<Option<u64>>> {
        check_update(None, own_speed_mps, dt_s)?;
        let mut measured: Vec<(usize, f64, f64)> = Vec::new();
        for (index, p) in persons.iter().enumerate() {
            if let (true, Some(bearing_deg), Some(distance_m)) =
                (p.identified, p.bearing_deg, p.distance_m)
            {
                if !bearing_deg.is_finite() {
                    return Err(RangingError::InvalidBearing { bearing_deg });
                }
                check_update(Some(distance_m), own_speed_mps, dt_s)?;
                measured.push((index, bearing_deg, distance_m));
            }
        }
        if measured.len() > self.config.max_tracks {
            // The most confident persons (ties: the earlier one); the rest get no track.
            measured.sort_by(|a, b| {
                persons[b.0]
                    .confidence_sum
                    .total_cmp(&persons[a.0].confidence_sum)
                    .then(a.0.cmp(&b.0))
            });
            measured.truncate(self.config.max_tracks);
            measured.sort_by_key(|m| m.0);
        }
        let config = self.config;
        // Predict.
        for t in &mut self.tracks {
            let closing_mps = own_speed_mps * libm::cos(t.bearing.value.to_radians());
            t.bearing.predict(0.0, dt_s, config.bearing_accel_std_dps2);
            t.range
                .predict(-closing_mps, dt_s, config.range_accel_std_mps2);
            t.hits <<= 1;
            t.frames = t.frames.saturating_add(1);
            t.since_seen_s += dt_s;
            t.age_s += dt_s;
            t.person = None;
        }
        // Associate.
        let (rows, cols) = (self.tracks.len(), measured.len());
        let mut costs = Vec::with_capacity(rows * cols);
        for t in &self.tracks {
            for &(index, bearing_deg, distance_m) in &measured {
                let bearing_var = config.bearing_variance(persons[index].extent_deg);
                let d2 = t.bearing.normalised_sq(bearing_deg, bearing_var)
                    + t.range
                        .normalised_sq(distance_m, config.range_variance(t.range.value));
                // Out-of-gate pairs cost one constant above the gate (and finite), so that
                // the assignment prefers gated pairs and is never fed NaN or infinity.
                costs.push(if d2 <= config.gate_chi2 {
                    d2
                } else {
                    config.gate_chi2 + 1.0
                });
            }
        }
        let assignment = min_cost_assignment(&costs, rows, cols)?;
        let mut ids = alloc::vec![None; persons.len()];
        let mut taken = alloc::vec![false; cols];
        for (row, (t, column)) in self.tracks.iter_mut().zip(&assignment).enumerate() {
            let Some(c) = *column else { continue };
            if costs[row * cols + c] > config.gate_chi2 {
                continue;
            }
            let (index, bearing_deg, distance_m) = measured[c];
            taken[c] = true;
            t.bearing.correct(
                bearing_deg,
                config.bearing_variance(persons[index].extent_deg),
            );
            let r_var = config.range_variance(t.range.value);
            t.range.correct(distance_m, r_var);
            t.matched(index, persons[index].confidence_sum, &config);
            ids[index] = Some(t.id);
        }
        // Feed every existing track's distance filter, then start new tracks.
        for t in &mut self.tracks {
            let z = t.person.and_then(|i| persons[i].distance_m);
            t.distance_filtered_m = t.range_filter.update(z, own_speed_mps, dt_s)?;
        }
        for (c, &(index, bearing_deg, distance_m)) in measured.iter().enumerate() {
            if taken[c] || self.tracks.len() >= config.max_tracks {
                continue;
            }
            let mut range_filter = TemporalFilter::try_new(self.range_filter)?;
            let distance_filtered_m = range_filter.update(Some(distance_m), own_speed_mps, dt_s)?;
            let mut track = Track {
                id: self.next_id,
                bearing: Axis::new(
                    bearing_deg,
                    config.bearing_variance(persons[index].extent_deg),
                    config.initial_bearing_rate_std_dps,
                ),
                range: Axis::new(
                    distance_m,
                    config.range_variance(distance_m),
                    config.initial_range_rate_std_mps,
                ),
                range_filter,
                distance_filtered_m,
                hits: 0,
                frames: 0,
                confirmed: false,
                since_seen_s: 0.0,
                age_s: 0.0,
                confidence_total: 0.0,
                person: None,
            };
            track.matched(index, persons[index].confidence_sum, &config);
            self.next_id += 1;
            ids[index] = Some(track.id);
            self.tracks.push(track);
        }
        // Delete: stale tracks, tentative ones past their window, and any whose filter
        // overflowed (an extreme time step).
        self.tracks.retain(|t| {
            let stale = t.since_seen_s > config.drop_after_s;
            // `frames + 1` frames since its first: the whole window.
            let expired = !t.confirmed && t.frames + 1 >= config.confirm_window;
            !stale && !expired && t.bearing.is_finite() && t.range.is_finite()
        });
        Ok(ids)
    }
}

impl Track {
    fn matched(&mut self, person: usize, confidence_sum: f64, config: &TrackerConfig) {
        self.hits |= 1;
        self.since_seen_s = 0.0;
        self.confidence_total += confidence_sum;
        self.person = Some(person);
        let window = if config.confirm_window >= 32 {
            u32::MAX
        } else {
            (1u32 << config.confirm_window) - 1
        };
        if (self.hits & window).count_ones() >= config.confirm_hits {
            self.confirmed = true;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use alloc::vec;
    use alloc::vec::Vec;

    /// An identified person at a bearing and distance.
    pub(crate) fn person(bearing_deg: f64, distance_m: f64) -> PersonMeasurement {
        PersonMeasurement {
            identified: true,
            confidence_sum: 0.9,
            bearing_deg: Some(bearing_deg),
            distance_m: Some(distance_m),
            extent_deg: 0.0,
            parts: vec![0],
        }
    }

    pub(crate) fn tracker(confirm_hits: u32) -> PersonTracker {
        let config = TrackerConfig {
            confirm_hits,
            ..TrackerConfig::default()
        };
        PersonTracker::try_new(config, TemporalConfig::default()).unwrap()
    }

    const DT: f64 = 0.1;

    #[test]
    fn one_person_is_confirmed_after_m_of_n_and_keeps_its_id_through_a_wave() {
        let mut t = tracker(3);
        for frame in 0..3 {
            let ids = t
                .update(&[person(-10.0, 12.0 - 0.2 * frame as f64)], 2.0, DT)
                .unwrap();
            assert_eq!(ids, vec![Some(1)]);
            assert_eq!(t.tracks()[0].confirmed(), frame == 2, "frame {frame}");
        }
        // Hidden for 1.5 s: the track coasts, closing at 2 m/s * cos(10 deg).
        for _ in 0..15 {
            assert_eq!(t.update(&[], 2.0, DT).unwrap(), Vec::<Option<u64>>::new());
        }
        let coast = &t.tracks()[0];
        assert!((coast.since_seen_s() - 1.5).abs() < 1e-9);
        assert!((coast.range_m() - (11.6 - 1.5 * 2.0 * 10f64.to_radians().cos())).abs() < 0.3);
        let ids = t.update(&[person(-10.0, 8.6)], 2.0, DT).unwrap();
        assert_eq!(ids, vec![Some(1)], "same person after the wave");
        // Gone for longer than drop_after_s: deleted, and the next sighting is a new ID.
        for _ in 0..21 {
            t.update(&[], 0.0, DT).unwrap();
        }
        assert!(t.tracks().is_empty());
        assert_eq!(
            t.update(&[person(-10.0, 8.6)], 0.0, DT).unwrap(),
            vec![Some(2)]
        );
    }

    #[test]
    fn a_one_frame_false_positive_never_confirms_and_is_deleted() {
        let mut t = tracker(3);
        t.update(&[person(30.0, 5.0)], 0.0, DT).unwrap();
        for _ in 0..4 {
            t.update(&[], 0.0, DT).unwrap();
        }
        assert!(t.tracks().is_empty(), "tentative past its window");
        // Unidentified persons start nothing.
        let weak = PersonMeasurement {
            identified: false,
            bearing_deg: None,
            distance_m: None,
            ..person(0.0, 1.0)
        };
        assert_eq!(t.update(&[weak], 0.0, DT).unwrap(), vec![None]);
        assert!(t.tracks().is_empty());
    }

    #[test]
    fn two_people_crossing_in_bearing_keep_their_ids() {
        // A at 8 m moving left to right at 20 deg/s, B at 14 m right to left; they cross
        // at frame 20, in the order B, A in the slice (the order must not matter).
        let mut t = tracker(3);
        for frame in 0..40 {
            let time = frame as f64 * DT;
            let a = person(-40.0 + 20.0 * time, 8.0);
            let b = person(40.0 - 20.0 * time, 14.0);
            let ids = t.update(&[b, a], 0.0, DT).unwrap();
            assert_eq!(ids, vec![Some(1), Some(2)], "frame {frame}");
        }
        assert_eq!(t.tracks().len(), 2);
    }

    #[test]
    fn bad_input_is_named_and_changes_nothing() {
        let mut t = tracker(1);
        t.update(&[person(0.0, 5.0)], 0.0, DT).unwrap();
        let before = t.clone();
        assert!(matches!(
            t.update(&[], 0.0, 0.0),
            Err(RangingError::InvalidTimeStep { .. })
        ));
        assert!(matches!(
            t.update(&[], f64::NAN, DT),
            Err(RangingError::InvalidSpeed { .. })
        ));
        assert!(matches!(
            t.update(&[person(f64::INFINITY, 5.0)], 0.0, DT),
            Err(RangingError::InvalidBearing { .. })
        ));
        assert!(matches!(
            t.update(&[person(0.0, -1.0)], 0.0, DT),
            Err(RangingError::InvalidDistance { .. })
        ));
        assert_eq!(t, before);
        let bad = TrackerConfig {
            confirm_hits: 6,
            ..TrackerConfig::default()
        };
        assert!(matches!(
            PersonTracker::try_new(bad, TemporalConfig::default()),
            Err(RangingError::InvalidParameter {
                name: "tracking.confirm_hits",
                ..
            })
        ));
        let bad = TrackerConfig {
            gate_chi2: 0.0,
            ..TrackerConfig::default()
        };
        assert!(PersonTracker::try_new(bad, TemporalConfig::default()).is_err());
    }

    proptest::proptest! {
        /// Any finite input, however extreme (time steps from 1 ns to 30 years, bearings and
        /// distances up to 1e300), gives one ID per person, finite estimates and no panic.
        #[test]
        fn extreme_but_valid_input_never_breaks_the_tracker(
            frames in proptest::collection::vec(
                (
                    proptest::collection::vec(
                        (-1e300..1e300f64, 0.0..1e300f64, proptest::bool::ANY),
                        0..5,
                    ),
                    -1e300..1e300f64,
                    1e-9..1e9f64,
                ),
                1..12,
            ),
        ) {
            let mut t = tracker(2);
            for (persons, speed, dt) in frames {
                let persons: Vec<PersonMeasurement> = persons
                    .into_iter()
                    .map(|(b, d, identified)| PersonMeasurement {
                        identified,
                        extent_deg: d.min(1e6),
                        ..person(b, d)
                    })
                    .collect();
                let ids = t.update(&persons, speed, dt).unwrap();
                proptest::prop_assert_eq!(ids.len(), persons.len());
                for (p, id) in persons.iter().zip(&ids) {
                    proptest::prop_assert_eq!(id.is_some(), p.identified);
                }
                for track in t.tracks() {
                    proptest::prop_assert!(track.bearing_deg().is_finite());
                    proptest::prop_assert!(track.range_m().is_finite() && track.range_m() >= 0.0);
                    let d = track.distance_filtered_m();
                    proptest::prop_assert!(d.is_none_or(|d| d.is_finite() && d >= 0.0), "{:?}", d);
                }
            }
        }
    }

    #[test]
    fn a_frame_of_hundreds_of_people_is_bounded_by_max_tracks() {
        // 500 identified "persons" at once (a broken detector): the 16 most confident get
        // tracks, the rest none, and every later such frame stays as cheap.
        let mut t = tracker(1);
        let crowd: Vec<PersonMeasurement> = (0..500)
            .map(|i| PersonMeasurement {
                confidence_sum: 1.0 + f64::from(i % 37) / 37.0,
                ..person(-60.0 + 0.24 * f64::from(i), 3.0 + 0.05 * f64::from(i))
            })
            .collect();
        for _ in 0..3 {
            let ids = t.update(&crowd, 0.0, DT).unwrap();
            assert_eq!(ids.iter().flatten().count(), 16);
            assert_eq!(t.tracks().len(), 16);
            for (p, id) in crowd.iter().zip(&ids) {
                if id.is_some() {
                    assert!(p.confidence_sum > 1.8, "{}", p.confidence_sum);
                }
            }
        }
    }

    #[test]
    fn a_tracks_filtered_distance_is_the_single_person_filter() {
        // One person, confirmed at once: the track's temporal filter sees exactly what the
        // single-person pipeline's filter sees, so the numbers are equal bit for bit.
        let mut t = tracker(1);
        let mut alone = TemporalFilter::try_new(TemporalConfig::default()).unwrap();
        let distances = [9.0, 8.7, f64::NAN, 8.1, 7.9, f64::NAN, f64::NAN, 7.0];
        for (frame, &d) in distances.iter().enumerate() {
            let persons = if d.is_nan() {
                vec![]
            } else {
                vec![person(5.0, d)]
            };
            t.update(&persons, 1.5, 0.2).unwrap();
            let expected = alone.update((!d.is_nan()).then_some(d), 1.5, 0.2).unwrap();
            assert_eq!(
                t.tracks()[0].distance_filtered_m(),
                expected,
                "frame {frame}"
            );
        }
    }
}

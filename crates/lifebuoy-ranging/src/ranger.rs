//! The per-frame entry point: identification (Eq. 4), bearings (Eq. 5-6) and distances
//! (Eq. 8-10) of one frame's detections, with the vote.

use alloc::vec::Vec;

use crate::bearing::{BearingMapper, BearingModel};
use crate::camera::Camera;
use crate::distance::{Calibration, DistanceModel};
use crate::error::{RangingError, Result};
use crate::group::{GroupingConfig, PartGeometry, group_parts};
use crate::identify::{Identification, PAPER_IDENTIFICATION_THRESHOLD, identify};
use crate::observation::PartObservation;
use crate::real_size::RealSizeTable;
use crate::vote::{Ballot, Tolerance, VoteConfig, vote_weighted_mean};

/// Everything [`FrameRanger`] needs. `Default` is the paper's setup.
///
/// # Serde
/// With the `serde` feature, a table of its fields whose sub-tables are those of [`Camera`],
/// [`RealSizeTable`] (a map from class name to cm, replacing Table I as a whole),
/// [`VoteConfig`] and [`Calibration`]; `bearing_model` is `"linear"` or `"pinhole"`. Every
/// missing key takes the paper's value, an unknown key is an error, and the result is
/// [validated](Self::validate). The paper's setup with a pinhole bearing and a `person` class:
/// ```toml
/// bearing_model = "pinhole"
///
/// [real_sizes]
/// face = 30.0
/// face_side = 30.0
/// arm = 50.0
/// hand = 20.0
/// back = 70.0
/// lifejacket = 70.0
/// person = 180.0
/// ```
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct RangingConfig {
    /// The camera whose frames are ranged (paper: ω = 120°, 1920 × 1080).
    pub camera: Camera,
    /// P_thresh of Eq. 4 (paper: 0.8; finite, ≥ 0).
    pub identification_threshold: f64,
    /// Real sizes W (Table I); also decides which classes are body parts.
    pub real_sizes: RealSizeTable,
    /// Eq. 5 (linear, paper) or the exact pinhole angle.
    pub bearing_model: BearingModel,
    /// The outlier vote before Eq. 6 and Eq. 10.
    pub vote: VoteConfig,
    /// Eq. 9 coefficients and the resolution they were fitted at (paper: Eq. 13).
    pub calibration: Calibration,
    /// How [`FrameRanger::locate_persons`] groups parts into persons (not used by
    /// [`FrameRanger::locate`]).
    pub grouping: GroupingConfig,
}

impl Default for RangingConfig {
    fn default() -> Self {
        Self {
            camera: Camera::default(),
            identification_threshold: PAPER_IDENTIFICATION_THRESHOLD,
            real_sizes: RealSizeTable::default(),
            bearing_model: BearingModel::default(),
            vote: VoteConfig::default(),
            calibration: Calibration::default(),
            grouping: GroupingConfig::default(),
        }
    }
}

impl RangingConfig {
    /// Checks every part of the configuration.
    pub fn validate(&self) -> Result<()> {
        self.camera.validate()?;
        crate::error::require_non_negative(
            "identification_threshold",
            self.identification_threshold,
        )?;
        self.vote.validate()?;
        self.calibration.validate()?;
        self.grouping.validate()
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(RangingConfig as "RangingConfig" via RangingConfigFields {
    camera: Camera,
    identification_threshold: f64,
    real_sizes: RealSizeTable,
    bearing_model: BearingModel,
    vote: VoteConfig,
    calibration: Calibration,
    grouping: GroupingConfig,
});

/// What the ranging made of one observation; same index as in the input slice.
/// (With the `serde` feature, `Serialize` only.)
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct ObservationRange {
    /// Real size W in cm if the class is a body part (in the real-size table), else `None`:
    /// such observations take no further part.
    pub real_size_cm: Option<f64>,
    /// Eq. 5 bearing of this box in degrees (negative = left); `None` if not a body part.
    pub bearing_deg: Option<f64>,
    /// Eq. 9 distance of this box in metres; `None` if not a body part.
    pub distance_m: Option<f64>,
    /// Whether the bearing vote kept this box (false if not a body part or not identified).
    pub bearing_kept: bool,
    /// Whether the distance vote kept this box (false if not a body part or not identified).
    pub distance_kept: bool,
}

impl ObservationRange {
    const NOT_A_PART: Self = Self {
        real_size_cm: None,
        bearing_deg: None,
        distance_m: None,
        bearing_kept: false,
        distance_kept: false,
    };
}

/// The ranging result of one frame.
///
/// `bearing_deg` and `distance_m` are `Some` exactly when the frame `identified` a person
/// (Eq. 4): the paper computes the position only after identification. (The one exception:
/// a per-box distance is +∞ for a box so small (diagonal below ~1e-306 px) that W / w
/// overflows, and non-finite
/// values never take part in the vote, so a frame made only of such boxes has no distance.)
/// The per-observation values are filled for every body part regardless, for display and
/// logging. (With the `serde` feature, `Serialize` only.)
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct FrameMeasurement {
    /// IR of Eq. 4.
    pub identified: bool,
    /// Σ P over the body-part observations (Eq. 4).
    pub confidence_sum: f64,
    /// Fused bearing θ of Eq. 6 after the vote, degrees, negative = left.
    pub bearing_deg: Option<f64>,
    /// Fused distance D_img of Eq. 10 after the vote, metres (≥ 0).
    pub distance_m: Option<f64>,
    /// One entry per input observation, in input order.
    pub observations: Vec<ObservationRange>,
}

/// One person hypothesis of a frame: a group of body parts (see [`crate::group`]) with Eq. 4,
/// Eq. 6 and Eq. 10 computed over its parts alone. (With the `serde` feature, `Serialize`
/// only.)
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct PersonMeasurement {
    /// IR of Eq. 4 over this person's parts.
    pub identified: bool,
    /// Σ P over this person's parts.
    pub confidence_sum: f64,
    /// Eq. 6 over this person's parts after the vote, degrees; `None` unless identified.
    pub bearing_deg: Option<f64>,
    /// Eq. 10 over this person's parts after the vote, m; `None` unless identified.
    pub distance_m: Option<f64>,
    /// The bearing span, degrees, of one body extent ([`GroupingConfig::body_extent_cm`])
    /// at this person's scale (the mean `w / W` of the parts) around their parts' mean
    /// centre: how far the person's bearing can move as parts are found or missed. 0 from
    /// [`FrameRanger::locate`].
    pub extent_deg: f64,
    /// Indices of this person's parts in the frame's observations, ascending.
    pub parts: Vec<usize>,
}

/// The persons of one frame ([`FrameRanger::locate_persons`]). (With the `serde` feature,
/// `Serialize` only.)
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct FramePersons {
    /// One entry per group of body parts, in the order of each group's first part.
    pub persons: Vec<PersonMeasurement>,
    /// One entry per input observation, in input order.
    pub observations: Vec<ObservationRange>,
}

/// Ranges the detections of one frame. Build once with [`FrameRanger::try_new`], then call
/// [`locate`](Self::locate) for every frame; it keeps no state between frames.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRanger {
    config: RangingConfig,
    bearing: BearingMapper,
    distance: DistanceModel,
}

impl FrameRanger {
    /// Validates `config` and precomputes the camera constants.
    pub fn try_new(config: RangingConfig) -> Result<Self> {
        config.validate()?;
        let bearing = BearingMapper::try_new(&config.camera, config.bearing_model)?;
        let distance = DistanceModel::try_new(&config.camera, config.calibration)?;
        Ok(Self {
            config,
            bearing,
            distance,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &RangingConfig {
        &self.config
    }

    /// Identification, bearing and distance of one frame.
    ///
    /// `observations` are the frame's detections after NMS, with boxes in pixels of the
    /// configured [`Camera`]'s resolution. Classes not in the real-size table are ignored.
    /// Then:
    /// 1. Eq. 4 over the body parts' confidences;
    /// 2. per body part, the bearing (Eq. 5) of its box centre and the distance (Eq. 8, 9) of
    ///    its box diagonal scaled to the calibration resolution;
    /// 3. if identified, the [vote](crate::vote) and confidence-weighted means of bearings
    ///    (Eq. 6) and distances (Eq. 10), each voted on independently: a part whose apparent
    ///    size misleads (an arm pointing at the camera) still gives a good direction.
    ///
    /// An empty slice, or one without body parts, gives `identified == false`, a zero sum and
    /// no position. Errors: [`RangingError::InvalidObservation`] naming the first observation
    /// with a non-finite box, zero or negative width or height, or a confidence outside
    /// [0, 1] — body part or not, since such a box means the stage before is broken.
    pub fn locate(&self, observations: &[PartObservation<'_>]) -> Result<FrameMeasurement> {
        let mut ranges = self.range_all(observations)?;
        let all_parts: Vec<usize> = (0..ranges.len())
            .filter(|&i| ranges[i].real_size_cm.is_some())
            .collect();
        let person = self.fuse(observations, &mut ranges, all_parts);
        Ok(FrameMeasurement {
            identified: person.identified,
            confidence_sum: person.confidence_sum,
            bearing_deg: person.bearing_deg,
            distance_m: person.distance_m,
            observations: ranges,
        })
    }

    /// Like [`locate`](Self::locate), but first groups the body parts into persons by the
    /// configured [rule](crate::group), then runs Eq. 4, the vote, Eq. 6 and Eq. 10 inside
    /// each group. A frame whose parts form one group gives exactly `locate`'s numbers (the
    /// same arithmetic on the same values in the same order). The per-observation
    /// `bearing_kept`/`distance_kept` flags are those of the vote inside the part's group.
    /// Errors as `locate`.
    pub fn locate_persons(&self, observations: &[PartObservation<'_>]) -> Result<FramePersons> {
        let mut ranges = self.range_all(observations)?;
        let mut geometry: Vec<Option<PartGeometry>> = observations
            .iter()
            .zip(&ranges)
            .map(|(o, r)| {
                let (x, y) = o.bbox.center();
                Some(PartGeometry {
                    centre_px: [x, y],
                    box_diagonal_px: o.bbox.diagonal(),
                    real_size_cm: r.real_size_cm?,
                    distance_m: r.distance_m?,
                })
            })
            .collect();
        let max_parts = self.config.grouping.max_parts;
        let mut parts: Vec<usize> = (0..geometry.len())
            .filter(|&i| geometry[i].is_some())
            .collect();
        if parts.len() > max_parts {
            // The most confident parts (ties: the earlier one); the rest join no person.
            parts.sort_by(|&a, &b| {
                observations[b]
                    .confidence
                    .total_cmp(&observations[a].confidence)
                    .then(a.cmp(&b))
            });
            for &i in &parts[max_parts..] {
                geometry[i] = None;
            }
        }
        let labels = group_parts(&geometry, &self.config.grouping);
        let groups = labels.iter().flatten().max().map_or(0, |g| g + 1);
        let mut members: Vec<Vec<usize>> = alloc::vec![Vec::new(); groups];
        for (index, label) in labels.iter().enumerate() {
            if let Some(g) = label {
                members[*g].push(index);
            }
        }
        let persons = members
            .into_iter()
            .map(|parts| {
                let extent_deg = self.extent_deg(&geometry, &parts);
                PersonMeasurement {
                    extent_deg,
                    ..self.fuse(observations, &mut ranges, parts)
                }
            })
            .collect();
        Ok(FramePersons {
            persons,
            observations: ranges,
        })
    }

    /// [`PersonMeasurement::extent_deg`] of a group of body parts.
    fn extent_deg(&self, geometry: &[Option<PartGeometry>], parts: &[usize]) -> f64 {
        let (mut n, mut x, mut scale) = (0.0, 0.0, 0.0);
        for g in parts.iter().filter_map(|&i| geometry[i]) {
            n += 1.0;
            x += g.centre_px[0];
            scale += g.box_diagonal_px / g.real_size_cm;
        }
        if n == 0.0 {
            return 0.0;
        }
        let half_px = self.config.grouping.body_extent_cm * scale / n / 2.0;
        let centre = x / n;
        let span =
            self.bearing.bearing_deg(centre + half_px) - self.bearing.bearing_deg(centre - half_px);
        if span.is_finite() { span } else { 0.0 }
    }

    /// Checks every observation and ranges each one (Eq. 5, Eq. 8-9).
    fn range_all(&self, observations: &[PartObservation<'_>]) -> Result<Vec<ObservationRange>> {
        let mut ranges = Vec::with_capacity(observations.len());
        for (index, observation) in observations.iter().enumerate() {
            observation
                .check()
                .map_err(|issue| RangingError::InvalidObservation { index, issue })?;
            ranges.push(self.range_one(observation));
        }
        Ok(ranges)
    }

    /// Eq. 4 over the body parts `parts` (indices in ascending order) and, if identified,
    /// the votes and weighted means of Eq. 6 and Eq. 10, each voted on independently: a part
    /// whose apparent size misleads (an arm pointing at the camera) still gives a good
    /// direction. Sets the parts' `kept` flags.
    fn fuse(
        &self,
        observations: &[PartObservation<'_>],
        ranges: &mut [ObservationRange],
        parts: Vec<usize>,
    ) -> PersonMeasurement {
        let Identification {
            confidence_sum,
            identified,
        } = identify(
            parts.iter().map(|&i| observations[i].confidence),
            self.config.identification_threshold,
        );
        let mut person = PersonMeasurement {
            identified,
            confidence_sum,
            bearing_deg: None,
            distance_m: None,
            extent_deg: 0.0,
            parts,
        };
        if identified {
            let ballots = |value: fn(&ObservationRange) -> Option<f64>| -> Vec<Ballot> {
                person
                    .parts
                    .iter()
                    .filter_map(|&i| {
                        value(&ranges[i]).map(|v| Ballot::new(v, observations[i].confidence))
                    })
                    .collect()
            };
            let mut bearings = ballots(|r| r.bearing_deg);
            let mut distances = ballots(|r| r.distance_m);
            person.bearing_deg = self.vote(&mut bearings, self.config.vote.bearing_tolerance);
            person.distance_m = self.vote(&mut distances, self.config.vote.distance_tolerance);
            // Every body part has both values, so both ballot lists line up with the parts.
            for ((&i, b), d) in person.parts.iter().zip(&bearings).zip(&distances) {
                ranges[i].bearing_kept = b.kept;
                ranges[i].distance_kept = d.kept;
            }
        }
        person
    }

    /// The one vote + weighted-mean routine shared by Eq. 6 and Eq. 10.
    fn vote(&self, ballots: &mut [Ballot], tolerance: Tolerance) -> Option<f64> {
        vote_weighted_mean(ballots, tolerance, &self.config.vote)
    }

    /// Eq. 5 and Eq. 8-9 for one checked observation.
    fn range_one(&self, observation: &PartObservation<'_>) -> ObservationRange {
        match self.config.real_sizes.get(observation.class_name) {
            None => ObservationRange::NOT_A_PART,
            Some(real_size_cm) => ObservationRange {
                real_size_cm: Some(real_size_cm),
                bearing_deg: Some(self.bearing.bearing_deg(observation.bbox.center().0)),
                distance_m: Some(
                    self.distance
                        .distance_m(real_size_cm, observation.bbox.diagonal()),
                ),
                bearing_kept: false,
                distance_kept: false,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ObservationIssue;
    use alloc::vec;
    use lifebuoy_postprocess::BBox;

    fn ranger() -> FrameRanger {
        match FrameRanger::try_new(RangingConfig::default()) {
            Ok(r) => r,
            Err(e) => panic!("{e}"),
        }
    }

    /// A box centred at `centre_x_px` whose diagonal is `diagonal_px` (3-4-5 shape).
    fn box_at(centre_x_px: f64, diagonal_px: f64) -> BBox<f64> {
        let (w, h) = (0.6 * diagonal_px, 0.8 * diagonal_px);
        BBox::new(
            centre_x_px - w / 2.0,
            300.0,
            centre_x_px + w / 2.0,
            300.0 + h,
        )
    }

    #[test]
    fn one_face_gives_eq_13_distance_and_eq_5_bearing() {
        let obs = [PartObservation::new("face", box_at(960.0, 200.0), 0.9)];
        let m = ranger().locate(&obs).unwrap_or_default();
        assert!(m.identified);
        assert_eq!(m.confidence_sum, 0.9);
        assert_eq!(m.bearing_deg, Some(0.0));
        let d = m.distance_m.unwrap_or(f64::NAN);
        assert!((d - 7.247).abs() < 1e-9, "{d}");
        assert!(m.observations[0].bearing_kept && m.observations[0].distance_kept);
    }

    #[test]
    fn below_threshold_ranges_parts_but_reports_no_position() {
        let obs = [PartObservation::new("hand", box_at(0.0, 100.0), 0.5)];
        let m = ranger().locate(&obs).unwrap_or_default();
        assert!(!m.identified);
        assert_eq!((m.bearing_deg, m.distance_m), (None, None));
        assert_eq!(m.observations[0].bearing_deg, Some(-60.0));
        assert!(!m.observations[0].bearing_kept);
    }

    #[test]
    fn unknown_classes_neither_count_nor_range() {
        let obs = [
            PartObservation::new("boat", box_at(100.0, 500.0), 1.0),
            PartObservation::new("face", box_at(960.0, 200.0), 0.7),
        ];
        let m = ranger().locate(&obs).unwrap_or_default();
        assert_eq!(m.confidence_sum, 0.7);
        assert!(
            !m.identified,
            "the boat's confidence must not count towards Eq. 4"
        );
        assert_eq!(m.observations[0], ObservationRange::NOT_A_PART);
    }

    #[test]
    fn empty_frame_is_a_documented_empty_result() {
        let m = ranger().locate(&[]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            m,
            FrameMeasurement {
                identified: false,
                confidence_sum: 0.0,
                bearing_deg: None,
                distance_m: None,
                observations: Vec::new(),
            }
        );
    }

    #[test]
    fn bad_observations_are_named_by_index() {
        let good = PartObservation::new("face", box_at(960.0, 200.0), 0.9);
        let cases = [
            (
                BBox::new(10.0, 10.0, 10.0, 50.0),
                0.9,
                ObservationIssue::NonPositiveSize,
            ),
            (
                BBox::new(10.0, 10.0, 5.0, 50.0),
                0.9,
                ObservationIssue::NonPositiveSize,
            ),
            (
                BBox::new(10.0, f64::NAN, 50.0, 50.0),
                0.9,
                ObservationIssue::NonFiniteBox,
            ),
            (
                box_at(100.0, 100.0),
                f64::NAN,
                ObservationIssue::InvalidConfidence,
            ),
        ];
        for (bbox, confidence, issue) in cases {
            let obs = [good, PartObservation::new("arm", bbox, confidence)];
            assert_eq!(
                ranger().locate(&obs),
                Err(RangingError::InvalidObservation { index: 1, issue })
            );
        }
    }

    #[test]
    fn one_person_gives_exactly_the_frame_wide_numbers() {
        // Five parts of one person around 8 m, 20 deg left, and a far false "arm" that the
        // vote drops from the frame-wide bearing but that groups on its own.
        let obs = [
            PartObservation::new("face", box_at(640.0, 186.0), 0.9),
            PartObservation::new("boat", box_at(100.0, 500.0), 0.9),
            PartObservation::new("arm", box_at(700.0, 300.0), 0.6),
            PartObservation::new("hand", box_at(560.0, 125.0), 0.4),
            PartObservation::new("back", box_at(650.0, 420.0), 0.7),
        ];
        let ranger = ranger();
        let frame = ranger.locate(&obs).unwrap();
        let persons = ranger.locate_persons(&obs).unwrap();
        assert_eq!(persons.persons.len(), 1);
        let p = &persons.persons[0];
        assert_eq!(p.parts, vec![0, 2, 3, 4]);
        assert_eq!(
            (p.identified, p.confidence_sum, p.bearing_deg, p.distance_m),
            (
                frame.identified,
                frame.confidence_sum,
                frame.bearing_deg,
                frame.distance_m
            )
        );
        assert_eq!(persons.observations, frame.observations);
    }

    #[test]
    fn two_people_are_located_apart_not_between() {
        // Two faces at 8 m, 40 deg left and 40 deg right (Eq. 5: x = 960 -+ 640).
        let obs = [
            PartObservation::new("face", box_at(320.0, 186.0), 0.9),
            PartObservation::new("face", box_at(1600.0, 186.0), 0.85),
            PartObservation::new("hand", box_at(1640.0, 124.0), 0.5),
        ];
        let ranger = ranger();
        // The paper's fusion: with the two faces alone (too few values to vote) it steers
        // into the gap; with the hand too the vote drops one person and keeps the other.
        let between = ranger.locate(&obs[..2]).unwrap().bearing_deg.unwrap();
        assert!(between.abs() < 2.0, "{between}");
        let one_side = ranger.locate(&obs).unwrap().bearing_deg.unwrap();
        assert!(one_side > 40.0, "{one_side}");
        let persons = ranger.locate_persons(&obs).unwrap().persons;
        assert_eq!(persons.len(), 2);
        assert_eq!(
            (persons[0].parts.clone(), persons[1].parts.clone()),
            (vec![0], vec![1, 2])
        );
        assert_eq!(persons[0].bearing_deg, Some(-40.0));
        let right = persons[1].bearing_deg.unwrap();
        assert!((40.0..42.0).contains(&right), "{right}");
        assert!(persons.iter().all(|p| p.identified));
        // Eq. 4 per person: a lone weak hand far away is a person hypothesis, not identified.
        let weak = [
            PartObservation::new("hand", box_at(1800.0, 60.0), 0.5),
            obs[0],
        ];
        let persons = ranger.locate_persons(&weak).unwrap().persons;
        assert_eq!(persons.len(), 2);
        assert!(!persons[0].identified && persons[0].bearing_deg.is_none());
        assert!(persons[1].identified);
        assert_eq!(
            ranger.locate_persons(&[obs[0], PartObservation::new("arm", box_at(0.0, 0.0), 0.5)]),
            Err(RangingError::InvalidObservation {
                index: 1,
                issue: ObservationIssue::NonPositiveSize
            })
        );
    }

    #[test]
    fn a_flood_of_parts_groups_only_the_most_confident() {
        // 300 faces over the frame (a detector gone wrong): only the 128 most confident are
        // grouped; the others belong to no person.
        let obs: Vec<PartObservation<'_>> = (0..300)
            .map(|i| {
                let x = 20.0 + 6.0 * f64::from(i);
                PartObservation::new(
                    "face",
                    box_at(x, 40.0 + f64::from(i % 7)),
                    0.3 + 0.002 * f64::from(i),
                )
            })
            .collect();
        let persons = ranger().locate_persons(&obs).unwrap().persons;
        let grouped: Vec<usize> = persons
            .iter()
            .flat_map(|p| p.parts.iter().copied())
            .collect();
        assert_eq!(grouped.len(), 128);
        assert!(
            grouped.iter().all(|&i| i >= 300 - 128),
            "the most confident are the last ones"
        );
    }

    #[test]
    fn invalid_config_is_rejected_once() {
        let config = RangingConfig {
            identification_threshold: -1.0,
            ..RangingConfig::default()
        };
        assert!(matches!(
            FrameRanger::try_new(config),
            Err(RangingError::InvalidParameter {
                name: "identification_threshold",
                ..
            })
        ));
        let config = RangingConfig {
            camera: Camera {
                fov_deg: 0.0,
                ..Camera::default()
            },
            ..RangingConfig::default()
        };
        assert_eq!(
            FrameRanger::try_new(config),
            Err(RangingError::InvalidFov { fov_deg: 0.0 })
        );
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn default_round_trips() {
            assert_round_trips(&RangingConfig::default());
            let custom = RangingConfig {
                real_sizes: RealSizeTable::with_person(),
                bearing_model: BearingModel::Pinhole,
                vote: VoteConfig {
                    min_values: 1000,
                    ..VoteConfig::default()
                },
                ..RangingConfig::default()
            };
            assert_round_trips(&custom);
        }

        #[test]
        fn partial_document_fills_defaults() {
            let text = "bearing_model = \"pinhole\"\n[camera]\nfov_deg = 90.0\n\n[real_sizes]\nface = 30.0\nperson = 180.0\n";
            let config: RangingConfig = toml::from_str(text).unwrap();
            let expected = RangingConfig {
                camera: Camera {
                    fov_deg: 90.0,
                    ..Camera::default()
                },
                real_sizes: RealSizeTable::empty()
                    .with("face", 30.0)
                    .and_then(|t| t.with("person", 180.0))
                    .unwrap(),
                bearing_model: BearingModel::Pinhole,
                ..RangingConfig::default()
            };
            assert_eq!(config, expected);
            let empty: RangingConfig = toml::from_str("").unwrap();
            assert_eq!(empty, RangingConfig::default());
        }

        #[test]
        fn unknown_keys_are_named() {
            let e = toml_error::<RangingConfig>("identification_treshold = 0.5");
            assert!(e.contains("unknown field `identification_treshold`"), "{e}");
            let e = toml_error::<RangingConfig>("[camera]\nfov_dg = 90.0");
            assert!(e.contains("unknown field `fov_dg`"), "{e}");
            let e = toml_error::<RangingConfig>("bearing_model = \"fisheye\"");
            assert!(e.contains("unknown variant `fisheye`"), "{e}");
        }

        #[test]
        fn out_of_range_values_are_named() {
            let e = toml_error::<RangingConfig>("[camera]\nfov_deg = 200");
            assert_eq!(e, "fov_deg: field of view 200 deg is outside (0, 180)");
            let e = toml_error::<RangingConfig>("identification_threshold = -0.8");
            assert!(e.contains("`identification_threshold` = -0.8"), "{e}");
            let e = toml_error::<RangingConfig>("[real_sizes]\nface = -30.0");
            assert!(e.contains("real size of `face` is -30 cm"), "{e}");
            let e = toml_error::<RangingConfig>("[calibration]\na = 0");
            assert!(e.starts_with("a: "), "{e}");
        }

        #[test]
        fn measurements_serialize() {
            let ranger = FrameRanger::try_new(RangingConfig::default()).unwrap();
            let face = crate::BBox::new(420.0, 300.0, 540.0, 460.0);
            let m = ranger
                .locate(&[PartObservation::new("face", face, 0.9)])
                .unwrap();
            let json: serde_json::Value = serde_json::to_value(&m).unwrap();
            assert_eq!(json["identified"], true);
            assert_eq!(json["bearing_deg"], -30.0);
            assert_eq!(json["observations"][0]["distance_kept"], true);
            assert_eq!(json["observations"][0]["real_size_cm"], 30.0);
        }
    }
}

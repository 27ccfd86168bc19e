//! The vote that drops outliers before the confidence-weighted means of Eq. 6 and Eq. 10.
//!
//! The paper says only that "a vote will be done to eliminate the significant deviation
//! data" (§V.B). The rule chosen here is a weighted median / MAD test:
//!
//! 1. `m` = the confidence-weighted median of the values;
//! 2. `MAD` = the confidence-weighted median of `|v_i - m|`;
//! 3. a value is kept iff `|v_i - m| <= max(k * 1.4826 * MAD, floor)`, where
//!    `floor = tolerance.absolute + tolerance.relative * |m|`;
//! 4. the result is the confidence-weighted mean of the kept values (Eq. 6 / Eq. 10).
//!
//! Why this rule: the median and the MAD have a 50 % breakdown point, so one false detection
//! (the paper's Fig. 10: a yellow lifebuoy taken for an arm) cannot drag the centre or the
//! spread towards itself, as it would a mean / standard-deviation test. The factor 1.4826
//! makes `1.4826 * MAD` the standard deviation for Gaussian scatter, so `k = 3` is the usual
//! three-sigma rule. The floor stops the rule from rejecting ordinary scatter when the
//! inliers happen to agree very closely (MAD ≈ 0); for distances it grows with the median,
//! because monocular ranging errors grow with the range. With fewer than
//! [`VoteConfig::min_values`] values nothing is rejected: with two values there is no
//! majority to tell which one is wrong.
//!
//! Guarantees (tested): at least half of the total weight is always kept (because
//! `k * 1.4826 >= 1`), so the result exists whenever the total weight is positive; and the
//! result lies within the range of the input values (it is clamped into the range of the
//! kept values against rounding). The median is the mean of the lower and upper weighted
//! medians, so the vote is exactly antisymmetric: negating every value negates the result.

use alloc::vec::Vec;

use crate::error::{RangingError, Result, require_non_negative};

/// Consistency constant: `1.4826 * MAD` estimates the standard deviation of Gaussian data.
pub const MAD_TO_SIGMA: f64 = 1.4826;

/// The smallest acceptance radius of the vote: `absolute + relative * |median|`.
///
/// With the `serde` feature, a table `{ absolute = 0.5, relative = 0.2 }` in which **both
/// keys are required**: the two tolerances of a [`VoteConfig`] have different defaults, so a
/// half-written one would be ambiguous. Both must be finite and ≥ 0.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Tolerance {
    /// Fixed part, in the unit of the voted quantity (degrees or metres).
    pub absolute: f64,
    /// Part proportional to the magnitude of the median (dimensionless).
    pub relative: f64,
}

impl Tolerance {
    /// Checks that both parts are finite and ≥ 0; `names` are those of `absolute` and
    /// `relative` in the error.
    pub(crate) fn validate(&self, names: [&'static str; 2]) -> Result<()> {
        require_non_negative(names[0], self.absolute)?;
        require_non_negative(names[1], self.relative)
    }
}

/// The keys of a [`Tolerance`], both required (the mirror its `Deserialize` goes through).
#[cfg(feature = "serde")]
#[derive(serde::Deserialize)]
#[serde(rename = "Tolerance", deny_unknown_fields)]
pub(crate) struct ToleranceFields {
    absolute: f64,
    relative: f64,
}

#[cfg(feature = "serde")]
impl From<ToleranceFields> for Tolerance {
    fn from(ToleranceFields { absolute, relative }: ToleranceFields) -> Self {
        Self { absolute, relative }
    }
}

#[cfg(feature = "serde")]
impl From<Tolerance> for ToleranceFields {
    fn from(Tolerance { absolute, relative }: Tolerance) -> Self {
        Self { absolute, relative }
    }
}

#[cfg(feature = "serde")]
impl<'de> serde::Deserialize<'de> for Tolerance {
    fn deserialize<D: serde::Deserializer<'de>>(
        deserializer: D,
    ) -> core::result::Result<Self, D::Error> {
        let tolerance = Self::from(ToleranceFields::deserialize(deserializer)?);
        tolerance
            .validate(["absolute", "relative"])
            .map_err(|e| crate::serde_support::invalid(e, ["width_px", "height_px"]))?;
        Ok(tolerance)
    }
}

/// Parameters of the vote (see the [module documentation](self) for the rule).
///
/// With the `serde` feature, a table of its fields (missing keys take the defaults, each
/// tolerance is a whole [`Tolerance`] table); the result is [validated](Self::validate):
/// ```toml
/// mad_multiplier = 3.0
/// min_values = 3
///
/// [bearing_tolerance]
/// absolute = 5.0
/// relative = 0.0
///
/// [distance_tolerance]
/// absolute = 0.5
/// relative = 0.2
/// ```
/// TOML integers stop at `i64::MAX`, so [`VoteConfig::disabled`]'s `usize::MAX` cannot be
/// written in TOML (serializing it fails); any count larger than a frame's detections, say
/// `min_values = 1000`, disables the vote as well. JSON has no such limit.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct VoteConfig {
    /// k: a value farther than `k * 1.4826 * MAD` from the weighted median is dropped
    /// (default 3, the three-sigma rule; must be >= 1).
    pub mad_multiplier: f64,
    /// With fewer values than this nothing is dropped (default 3; `usize::MAX` disables the
    /// vote).
    pub min_values: usize,
    /// Floor of the acceptance radius for bearings (default 5° absolute: the parts of one
    /// person a few metres away spread over several degrees).
    pub bearing_tolerance: Tolerance,
    /// Floor of the acceptance radius for distances (default 0.5 m + 20 % of the median:
    /// the parts of one person differ in pose, hence in apparent size).
    pub distance_tolerance: Tolerance,
}

impl Default for VoteConfig {
    /// k = 3, at least 3 values, floors 5° and 0.5 m + 20 %. Not from the paper, which leaves
    /// the vote undefined.
    fn default() -> Self {
        Self {
            mad_multiplier: 3.0,
            min_values: 3,
            bearing_tolerance: Tolerance {
                absolute: 5.0,
                relative: 0.0,
            },
            distance_tolerance: Tolerance {
                absolute: 0.5,
                relative: 0.2,
            },
        }
    }
}

impl VoteConfig {
    /// A configuration that never drops anything: plain weighted means.
    pub fn disabled() -> Self {
        Self {
            min_values: usize::MAX,
            ..Self::default()
        }
    }

    /// Checks `k >= 1` (finite) and non-negative finite tolerances.
    pub fn validate(&self) -> Result<()> {
        if !(self.mad_multiplier.is_finite() && self.mad_multiplier >= 1.0) {
            return Err(RangingError::InvalidParameter {
                name: "vote.mad_multiplier",
                value: self.mad_multiplier,
                expected: "a finite number >= 1",
            });
        }
        self.bearing_tolerance.validate([
            "vote.bearing_tolerance.absolute",
            "vote.bearing_tolerance.relative",
        ])?;
        self.distance_tolerance.validate([
            "vote.distance_tolerance.absolute",
            "vote.distance_tolerance.relative",
        ])
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(VoteConfig as "VoteConfig" via VoteConfigFields {
    mad_multiplier: f64,
    min_values: usize,
    bearing_tolerance: ToleranceFields,
    distance_tolerance: ToleranceFields,
});

/// One value taking part in a vote, with its weight and, after the vote, whether it was kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ballot {
    /// The value (a bearing in degrees or a distance in metres). Must be finite.
    pub value: f64,
    /// Its weight, the detection confidence P (>= 0, finite).
    pub weight: f64,
    /// Output: whether the vote kept the value.
    pub kept: bool,
}

impl Ballot {
    /// A ballot not yet counted.
    pub const fn new(value: f64, weight: f64) -> Self {
        Self {
            value,
            weight,
            kept: false,
        }
    }
}

/// Runs the vote over `ballots` (setting each `kept`) and returns the confidence-weighted mean
/// of the kept values (Eq. 6 for bearings, Eq. 10 for distances).
///
/// A ballot with a non-finite value or a weight that is negative or not finite is never kept
/// and does not count. Returns `None`, with nothing kept, when no ballot counts or their total
/// weight is zero (the weighted mean is undefined); it never returns NaN.
pub fn vote_weighted_mean(
    ballots: &mut [Ballot],
    tolerance: Tolerance,
    config: &VoteConfig,
) -> Option<f64> {
    let counts = |b: &Ballot| b.value.is_finite() && b.weight.is_finite() && b.weight >= 0.0;
    let mut scratch: Vec<(f64, f64)> = ballots
        .iter()
        .filter(|b| counts(b))
        .map(|b| (b.value, b.weight))
        .collect();
    let total_weight: f64 = scratch.iter().map(|p| p.1).sum();
    if !(total_weight > 0.0 && total_weight.is_finite()) {
        ballots.iter_mut().for_each(|b| b.kept = false);
        return None;
    }
    if scratch.len() < config.min_values {
        ballots.iter_mut().for_each(|b| b.kept = counts(b));
    } else {
        let median = weighted_median(&mut scratch, total_weight);
        scratch
            .iter_mut()
            .for_each(|p| p.0 = libm::fabs(p.0 - median));
        let mad = weighted_median(&mut scratch, total_weight);
        let floor = tolerance.absolute + tolerance.relative * libm::fabs(median);
        let radius = (config.mad_multiplier * MAD_TO_SIGMA * mad).max(floor);
        for ballot in ballots.iter_mut() {
            ballot.kept = counts(ballot) && libm::fabs(ballot.value - median) <= radius;
        }
    }
    weighted_mean_of_kept(ballots)
}

/// Σ P·v / Σ P over the kept ballots, clamped into their range; `None` if no kept weight.
fn weighted_mean_of_kept(ballots: &[Ballot]) -> Option<f64> {
    let (mut weight, mut weighted_sum) = (0.0, 0.0);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for b in ballots.iter().filter(|b| b.kept) {
        weight += b.weight;
        weighted_sum += b.weight * b.value;
        lo = lo.min(b.value);
        hi = hi.max(b.value);
    }
    (weight > 0.0).then(|| (weighted_sum / weight).max(lo).min(hi))
}

/// The weighted median of `(value, weight)` pairs whose weights add up to `total_weight > 0`:
/// the mean of the lower weighted median (smallest value whose cumulative weight from below
/// reaches half the total) and the upper one (the same from above). Sorts `pairs`.
fn weighted_median(pairs: &mut [(f64, f64)], total_weight: f64) -> f64 {
    pairs.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
    let half = total_weight / 2.0;
    let reach_half = |acc: &mut f64, &(_, w): &(f64, f64)| {
        *acc += w;
        Some(*acc >= half)
    };
    let lower = pairs
        .iter()
        .scan(0.0, reach_half)
        .position(|reached| reached)
        .and_then(|i| pairs.get(i));
    let upper = pairs
        .iter()
        .rev()
        .scan(0.0, reach_half)
        .position(|reached| reached)
        .and_then(|i| pairs.iter().rev().nth(i));
    match (lower, upper) {
        (Some(l), Some(u)) => (l.0 + u.0) / 2.0,
        // Unreachable with a positive total; fall back to the middle element.
        _ => pairs.get(pairs.len() / 2).map_or(0.0, |p| p.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;
    use proptest::prelude::*;

    fn ballots(values_weights: &[(f64, f64)]) -> Vec<Ballot> {
        values_weights
            .iter()
            .map(|&(v, w)| Ballot::new(v, w))
            .collect()
    }

    const NO_FLOOR: Tolerance = Tolerance {
        absolute: 0.0,
        relative: 0.0,
    };

    #[test]
    fn weighted_median_takes_weights_and_ties_into_account() {
        let mut p = vec![(1.0, 1.0), (2.0, 1.0), (10.0, 1.0)];
        assert_eq!(weighted_median(&mut p, 3.0), 2.0);
        // Even split: the midpoint of the two middle values.
        let mut p = vec![(4.0, 0.5), (1.0, 0.5)];
        assert_eq!(weighted_median(&mut p, 1.0), 2.5);
        // A heavy value pulls the median onto itself.
        let mut p = vec![(1.0, 0.1), (2.0, 0.1), (10.0, 0.9)];
        assert_eq!(weighted_median(&mut p, 1.1), 10.0);
    }

    #[test]
    fn far_value_is_dropped_then_eq_6_weighted_mean() {
        // Three bearings of one person and a false detection far to the right.
        let mut b = ballots(&[(-20.0, 0.9), (-21.0, 0.6), (-19.0, 0.8), (15.0, 0.7)]);
        let mean = vote_weighted_mean(&mut b, NO_FLOOR, &VoteConfig::default());
        let kept: Vec<bool> = b.iter().map(|b| b.kept).collect();
        assert_eq!(kept, vec![true, true, true, false]);
        let expected = (-20.0 * 0.9 + -21.0 * 0.6 + -19.0 * 0.8) / (0.9 + 0.6 + 0.8);
        assert_eq!(mean, Some(expected));
    }

    #[test]
    fn fewer_than_min_values_keeps_everything() {
        let mut b = ballots(&[(1.0, 1.0), (100.0, 1.0)]);
        assert_eq!(
            vote_weighted_mean(&mut b, NO_FLOOR, &VoteConfig::default()),
            Some(50.5)
        );
        assert!(b.iter().all(|b| b.kept));
    }

    #[test]
    fn floor_keeps_close_values_when_mad_is_zero() {
        // Three identical values: MAD = 0, so without a floor 5.2 would be dropped.
        let mut b = ballots(&[(5.0, 1.0), (5.0, 1.0), (5.0, 1.0), (5.2, 1.0)]);
        let mean = vote_weighted_mean(&mut b, NO_FLOOR, &VoteConfig::default());
        assert_eq!(mean, Some(5.0));
        let floor = Tolerance {
            absolute: 0.0,
            relative: 0.1,
        };
        let mean = vote_weighted_mean(&mut b, floor, &VoteConfig::default());
        assert!(b.iter().all(|b| b.kept));
        assert!((mean.unwrap_or(f64::NAN) - 5.05).abs() < 1e-12);
    }

    #[test]
    fn disabled_vote_is_the_plain_weighted_mean() {
        let mut b = ballots(&[(0.0, 1.0), (0.0, 1.0), (0.0, 1.0), (40.0, 1.0)]);
        assert_eq!(
            vote_weighted_mean(&mut b, NO_FLOOR, &VoteConfig::disabled()),
            Some(10.0)
        );
    }

    #[test]
    fn empty_or_weightless_gives_none() {
        assert_eq!(
            vote_weighted_mean(&mut [], NO_FLOOR, &VoteConfig::default()),
            None
        );
        let mut b = ballots(&[(3.0, 0.0), (4.0, 0.0)]);
        assert_eq!(
            vote_weighted_mean(&mut b, NO_FLOOR, &VoteConfig::default()),
            None
        );
        assert!(b.iter().all(|b| !b.kept));
    }

    #[test]
    fn non_finite_ballots_never_count() {
        let mut b = ballots(&[
            (f64::NAN, 1.0),
            (2.0, f64::INFINITY),
            (3.0, -1.0),
            (4.0, 0.5),
        ]);
        assert_eq!(
            vote_weighted_mean(&mut b, NO_FLOOR, &VoteConfig::default()),
            Some(4.0)
        );
        let kept: Vec<bool> = b.iter().map(|b| b.kept).collect();
        assert_eq!(kept, vec![false, false, false, true]);
        let mut b = ballots(&[(f64::NAN, 1.0)]);
        assert_eq!(
            vote_weighted_mean(&mut b, NO_FLOOR, &VoteConfig::default()),
            None
        );
    }

    #[test]
    fn invalid_config_is_typed() {
        let c = VoteConfig {
            mad_multiplier: 0.5,
            ..VoteConfig::default()
        };
        assert!(matches!(
            c.validate(),
            Err(RangingError::InvalidParameter { .. })
        ));
        let c = VoteConfig {
            distance_tolerance: Tolerance {
                absolute: f64::NAN,
                relative: 0.0,
            },
            ..VoteConfig::default()
        };
        assert!(matches!(
            c.validate(),
            Err(RangingError::InvalidParameter {
                name: "vote.distance_tolerance.absolute",
                ..
            })
        ));
        assert_eq!(VoteConfig::default().validate(), Ok(()));
    }

    fn value_weight() -> impl Strategy<Value = (f64, f64)> {
        (-1000.0f64..1000.0, 0.01f64..1.0)
    }

    proptest! {
        #[test]
        fn vote_never_leaves_the_input_range(
            pairs in prop::collection::vec(value_weight(), 1..30),
            k in 1.0f64..5.0,
            absolute in 0.0f64..10.0,
        ) {
            let config = VoteConfig { mad_multiplier: k, ..VoteConfig::default() };
            let mut b = ballots(&pairs);
            let mean = vote_weighted_mean(&mut b, Tolerance { absolute, relative: 0.0 }, &config);
            let lo = pairs.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
            let hi = pairs.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
            let mean = mean.ok_or_else(|| TestCaseError::fail("no mean"))?;
            prop_assert!(lo <= mean && mean <= hi, "{lo} <= {mean} <= {hi}");
            let total: f64 = pairs.iter().map(|p| p.1).sum();
            let kept: f64 = b.iter().filter(|b| b.kept).map(|b| b.weight).sum();
            prop_assert!(kept >= total / 2.0 - 1e-9, "kept {kept} of {total}");
        }

        #[test]
        fn vote_is_antisymmetric(pairs in prop::collection::vec(value_weight(), 1..30)) {
            let config = VoteConfig::default();
            let mirrored: Vec<(f64, f64)> = pairs.iter().map(|&(v, w)| (-v, w)).collect();
            let tol = config.bearing_tolerance;
            let a = vote_weighted_mean(&mut ballots(&pairs), tol, &config);
            let b = vote_weighted_mean(&mut ballots(&mirrored), tol, &config);
            prop_assert_eq!(a.map(|v| -v), b);
        }
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn default_round_trips() {
            assert_round_trips(&VoteConfig::default());
            assert_round_trips(&Tolerance {
                absolute: 1.5,
                relative: 0.0,
            });
            // usize::MAX has no TOML integer, but JSON carries it.
            let json = serde_json::to_string(&VoteConfig::disabled()).unwrap();
            let back: VoteConfig = serde_json::from_str(&json).unwrap();
            assert_eq!(back, VoteConfig::disabled());
        }

        #[test]
        fn missing_keys_take_the_defaults() {
            let text = "min_values = 4\n[distance_tolerance]\nabsolute = 1.0\nrelative = 0.1\n";
            let vote: VoteConfig = toml::from_str(text).unwrap();
            let expected = VoteConfig {
                min_values: 4,
                distance_tolerance: Tolerance {
                    absolute: 1.0,
                    relative: 0.1,
                },
                ..VoteConfig::default()
            };
            assert_eq!(vote, expected);
            // A tolerance is all or nothing.
            let e = toml_error::<VoteConfig>("[bearing_tolerance]\nabsolute = 1.0");
            assert!(e.contains("missing field `relative`"), "{e}");
        }

        #[test]
        fn unknown_keys_are_named() {
            let e = toml_error::<VoteConfig>("mad_multiplyer = 2.0");
            assert!(e.contains("unknown field `mad_multiplyer`"), "{e}");
            let e = toml_error::<VoteConfig>(
                "[bearing_tolerance]\nabsolute = 1.0\nrelative = 0.0\nfloor = 1",
            );
            assert!(e.contains("unknown field `floor`"), "{e}");
        }

        #[test]
        fn out_of_range_values_are_named() {
            let e = toml_error::<VoteConfig>("mad_multiplier = 0.5");
            assert!(e.contains("`vote.mad_multiplier` = 0.5"), "{e}");
            let e =
                toml_error::<VoteConfig>("[distance_tolerance]\nabsolute = -0.5\nrelative = 0.2");
            assert!(
                e.contains("`vote.distance_tolerance.absolute` = -0.5"),
                "{e}"
            );
            let e = json_error::<Tolerance>(r#"{"absolute": 1.0, "relative": -0.1}"#);
            assert!(e.contains("`relative` = -0.1"), "{e}");
            let e = toml_error::<VoteConfig>("min_values = -1");
            assert!(e.contains("-1"), "{e}");
        }
    }
}

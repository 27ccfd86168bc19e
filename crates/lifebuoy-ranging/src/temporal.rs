//! Temporal correction of the per-frame distance (§V.C, third step; Eq. 11-12), behind one
//! trait so that the pipeline can choose none, the paper's blend, or a
//! [Kalman filter](crate::kalman).
//!
//! Every filter is fed once per frame with the frame's fused distance D_img (`None` when the
//! frame gave none: no detection, or not identified), the lifebuoy's own forward speed over
//! the interval since the previous call, and that interval. The first measurement
//! initialises the filter; calls without a measurement predict only. A filter that has
//! predicted for longer than its `max_prediction_s` without a measurement drops the track and
//! returns `None` until the next measurement, so that a lost target makes the speed
//! controller search instead of "arriving" at a dead-reckoned point; a measurement that comes
//! after such a gap starts a new track. Predicted distances are clamped at 0 m.

use crate::error::{RangingError, Result};
use crate::kalman::{KalmanConfig, KalmanFilter};

/// A distance filter updated once per frame.
pub trait RangeFilter {
    /// Feeds one frame and returns the corrected distance in metres (≥ 0), or `None` when
    /// there is no track (nothing measured yet, or the track was lost).
    ///
    /// `measurement_m` is the frame's D_img (Eq. 10) or `None`; `own_speed_mps` is the
    /// lifebuoy's speed towards the target over the last `dt_s` seconds (the paper's v of
    /// Eq. 11; negative when backing off). Errors, leaving the filter unchanged:
    /// [`RangingError::InvalidTimeStep`] unless `dt_s` is finite and > 0,
    /// [`RangingError::InvalidSpeed`] unless `own_speed_mps` is finite,
    /// [`RangingError::InvalidDistance`] unless the measurement is finite and ≥ 0.
    fn update(
        &mut self,
        measurement_m: Option<f64>,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<Option<f64>>;

    /// The current distance estimate in metres, if there is a track.
    fn estimate_m(&self) -> Option<f64>;

    /// Forgets the track.
    fn reset(&mut self);
}

/// Checks the inputs of [`RangeFilter::update`].
pub(crate) fn check_update(
    measurement_m: Option<f64>,
    own_speed_mps: f64,
    dt_s: f64,
) -> Result<()> {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return Err(RangingError::InvalidTimeStep { dt_s });
    }
    if !own_speed_mps.is_finite() {
        return Err(RangingError::InvalidSpeed { own_speed_mps });
    }
    match measurement_m {
        Some(distance_m) if !(distance_m.is_finite() && distance_m >= 0.0) => {
            Err(RangingError::InvalidDistance { distance_m })
        }
        _ => Ok(()),
    }
}

/// Checks a `max_prediction_s`: positive, `f64::INFINITY` allowed (never drop the track).
pub(crate) fn check_max_prediction(max_prediction_s: f64) -> Result<()> {
    if max_prediction_s > 0.0 {
        Ok(())
    } else {
        Err(RangingError::InvalidParameter {
            name: "max_prediction_s",
            value: max_prediction_s,
            expected: "a number > 0 (infinity allowed)",
        })
    }
}

/// Time since the last accepted measurement, shared by the filters that predict.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct TrackClock {
    since_measurement_s: f64,
}

impl TrackClock {
    /// A measurement was used.
    pub(crate) fn measured(&mut self) {
        self.since_measurement_s = 0.0;
    }

    /// Another `dt_s` has passed; false once the time since the last measurement, this
    /// interval included, exceeds `max_s` (the track is stale and must not be predicted on).
    pub(crate) fn advance(&mut self, dt_s: f64, max_s: f64) -> bool {
        self.since_measurement_s += dt_s;
        self.since_measurement_s <= max_s
    }
}

/// Eq. 11: `D_pre = D_last − v × t`, in metres (not clamped).
pub fn predict_distance_m(last_m: f64, own_speed_mps: f64, dt_s: f64) -> f64 {
    last_m - own_speed_mps * dt_s
}

/// Eq. 12 (first line): `D_now = λ × D_pre + (1 − λ) × D_img`, in metres.
///
/// The paper's second line, `D_pre + λ × (D_pre − D_img)`, is a misprint; the first line
/// equals `D_img + λ × (D_pre − D_img)` (tested).
pub fn blend_distance_m(predicted_m: f64, image_m: f64, lambda: f64) -> f64 {
    lambda * predicted_m + (1.0 - lambda) * image_m
}

/// No temporal correction: returns each frame's measurement as it is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Passthrough {
    last_m: Option<f64>,
}

impl RangeFilter for Passthrough {
    fn update(
        &mut self,
        measurement_m: Option<f64>,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<Option<f64>> {
        check_update(measurement_m, own_speed_mps, dt_s)?;
        self.last_m = measurement_m;
        Ok(measurement_m)
    }

    fn estimate_m(&self) -> Option<f64> {
        self.last_m
    }

    fn reset(&mut self) {
        self.last_m = None;
    }
}

/// Parameters of the paper's blend (Eq. 11-12).
///
/// With the `serde` feature, a table of its fields; missing keys take the defaults and the
/// result is [validated](Self::validate). `max_prediction_s = inf` (never drop the track) can
/// be written in TOML but not in JSON, which has no infinity (serde_json writes `null`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct BlendConfig {
    /// λ of Eq. 12, the weight of the prediction, in [0, 1]. The paper gives no value; the
    /// default 0.5 trusts prediction and image equally.
    pub lambda: f64,
    /// Drop the track after this long without a measurement, in seconds (default 2 s).
    pub max_prediction_s: f64,
}

impl Default for BlendConfig {
    fn default() -> Self {
        Self {
            lambda: 0.5,
            max_prediction_s: 2.0,
        }
    }
}

impl BlendConfig {
    /// Checks λ ∈ [0, 1] and `max_prediction_s > 0`.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.lambda) {
            return Err(RangingError::InvalidLambda {
                lambda: self.lambda,
            });
        }
        check_max_prediction(self.max_prediction_s)
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(BlendConfig as "BlendConfig" via BlendConfigFields {
    lambda: f64,
    max_prediction_s: f64,
});

/// The paper's temporal correction: predict with Eq. 11 from the previous output, blend
/// with the frame's distance by Eq. 12.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlendFilter {
    config: BlendConfig,
    last_m: Option<f64>,
    clock: TrackClock,
}

impl BlendFilter {
    /// Validates the configuration.
    pub fn try_new(config: BlendConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            last_m: None,
            clock: TrackClock::default(),
        })
    }
}

impl RangeFilter for BlendFilter {
    fn update(
        &mut self,
        measurement_m: Option<f64>,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<Option<f64>> {
        check_update(measurement_m, own_speed_mps, dt_s)?;
        let fresh = self.clock.advance(dt_s, self.config.max_prediction_s);
        let predicted = self
            .last_m
            .map(|last| predict_distance_m(last, own_speed_mps, dt_s).max(0.0))
            .filter(|predicted| fresh && predicted.is_finite());
        // No usable prediction (first frame, stale or overflowing track): the image decides.
        let now = match (predicted, measurement_m) {
            (Some(pre), Some(image_m)) => Some(blend_distance_m(pre, image_m, self.config.lambda)),
            (Some(pre), None) => Some(pre),
            (None, measured) => measured,
        };
        if measurement_m.is_some() {
            self.clock.measured();
        }
        self.last_m = now;
        Ok(now)
    }

    fn estimate_m(&self) -> Option<f64> {
        self.last_m
    }

    fn reset(&mut self) {
        self.last_m = None;
        self.clock = TrackClock::default();
    }
}

/// Which temporal filter to use. `Default` is the paper's blend.
///
/// # Serde
/// With the `serde` feature, an internally tagged table: `kind` is `"none"`, `"blend"` or
/// `"kalman"`, and the other keys are those of the variant's [`BlendConfig`] or
/// [`KalmanConfig`] (missing ones take their defaults; `"none"` takes no other key). In a
/// pipeline file:
/// ```toml
/// [temporal]
/// kind = "kalman"
/// gate_sigma = 2.5
/// ```
/// or `temporal = { kind = "blend", lambda = 0.3 }`, or `temporal = { kind = "none" }`. The
/// `kind` key is required.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(tag = "kind", rename_all = "snake_case")
)]
pub enum TemporalConfig {
    /// No correction ([`Passthrough`]).
    None,
    /// Eq. 11-12 ([`BlendFilter`]).
    Blend(BlendConfig),
    /// Range / range-rate Kalman filter ([`KalmanFilter`]).
    Kalman(KalmanConfig),
}

impl Default for TemporalConfig {
    fn default() -> Self {
        Self::Blend(BlendConfig::default())
    }
}

/// The mirror [`TemporalConfig`]'s `Deserialize` goes through: `None` as an empty struct, so
/// that a key next to `kind = "none"` is an error rather than ignored.
#[cfg(feature = "serde")]
#[derive(serde::Deserialize)]
#[serde(rename = "TemporalConfig", tag = "kind", rename_all = "snake_case")]
enum TemporalConfigFields {
    None(NoParameters),
    Blend(BlendConfig),
    Kalman(KalmanConfig),
}

/// The (absent) keys of `kind = "none"`.
#[cfg(feature = "serde")]
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct NoParameters {}

#[cfg(feature = "serde")]
impl<'de> serde::Deserialize<'de> for TemporalConfig {
    fn deserialize<D: serde::Deserializer<'de>>(
        deserializer: D,
    ) -> core::result::Result<Self, D::Error> {
        // The variants' configurations validate themselves.
        Ok(match TemporalConfigFields::deserialize(deserializer)? {
            TemporalConfigFields::None(NoParameters {}) => Self::None,
            TemporalConfigFields::Blend(c) => Self::Blend(c),
            TemporalConfigFields::Kalman(c) => Self::Kalman(c),
        })
    }
}

/// One of the filters, chosen at run time from a [`TemporalConfig`].
#[derive(Debug, Clone, PartialEq)]
pub enum TemporalFilter {
    /// No correction.
    Passthrough(Passthrough),
    /// Eq. 11-12.
    Blend(BlendFilter),
    /// Kalman filter.
    Kalman(KalmanFilter),
}

impl TemporalFilter {
    /// Validates the configuration and builds the filter.
    pub fn try_new(config: TemporalConfig) -> Result<Self> {
        Ok(match config {
            TemporalConfig::None => Self::Passthrough(Passthrough::default()),
            TemporalConfig::Blend(c) => Self::Blend(BlendFilter::try_new(c)?),
            TemporalConfig::Kalman(c) => Self::Kalman(KalmanFilter::try_new(c)?),
        })
    }

    fn inner(&self) -> &dyn RangeFilter {
        match self {
            Self::Passthrough(f) => f,
            Self::Blend(f) => f,
            Self::Kalman(f) => f,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn RangeFilter {
        match self {
            Self::Passthrough(f) => f,
            Self::Blend(f) => f,
            Self::Kalman(f) => f,
        }
    }
}

impl RangeFilter for TemporalFilter {
    fn update(
        &mut self,
        measurement_m: Option<f64>,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<Option<f64>> {
        self.inner_mut().update(measurement_m, own_speed_mps, dt_s)
    }

    fn estimate_m(&self) -> Option<f64> {
        self.inner().estimate_m()
    }

    fn reset(&mut self) {
        self.inner_mut().reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn blend(lambda: f64) -> BlendFilter {
        BlendFilter::try_new(BlendConfig {
            lambda,
            max_prediction_s: 1.0,
        })
        .unwrap()
    }

    #[test]
    fn eq_11_prediction() {
        // 12 m, closing at 2 m/s for 0.5 s: 11 m.
        assert_eq!(predict_distance_m(12.0, 2.0, 0.5), 11.0);
    }

    #[test]
    fn eq_12_hand_computed() {
        // λ = 0.25: 0.25 × 11 + 0.75 × 9 = 2.75 + 6.75 = 9.5 m.
        assert_eq!(blend_distance_m(11.0, 9.0, 0.25), 9.5);
    }

    proptest! {
        #[test]
        fn eq_12_corrected_second_line(pre in 0.0f64..100.0, img in 0.0f64..100.0, lambda in 0.0f64..=1.0) {
            let first_line = blend_distance_m(pre, img, lambda);
            let corrected = img + lambda * (pre - img);
            prop_assert!((first_line - corrected).abs() <= 1e-12 * (1.0 + pre + img));
            // The paper's printed second line is a different function unless pre == img.
            let printed = pre + lambda * (pre - img);
            if lambda > 0.01 && (pre - img).abs() > 0.1 {
                prop_assert!((first_line - printed).abs() > 1e-6);
            }
        }
    }

    #[test]
    fn blend_initialises_blends_predicts_and_drops() {
        let mut f = blend(0.25);
        assert_eq!(f.update(None, 2.0, 0.5), Ok(None));
        assert_eq!(f.update(Some(12.0), 2.0, 0.5), Ok(Some(12.0)));
        assert_eq!(f.update(Some(9.0), 2.0, 0.5), Ok(Some(9.5)));
        // Prediction only: 9.5 − 2 × 0.5 = 8.5, then 7.5; after 1 s without data, lost.
        assert_eq!(f.update(None, 2.0, 0.5), Ok(Some(8.5)));
        assert_eq!(f.update(None, 2.0, 0.5), Ok(Some(7.5)));
        assert_eq!(f.update(None, 2.0, 0.5), Ok(None));
        assert_eq!(f.estimate_m(), None);
        assert_eq!(f.update(Some(4.0), 2.0, 0.5), Ok(Some(4.0)));
    }

    #[test]
    fn prediction_is_clamped_at_zero() {
        let mut f = blend(1.0);
        assert_eq!(f.update(Some(0.5), 0.0, 0.1), Ok(Some(0.5)));
        assert_eq!(f.update(None, 5.0, 0.5), Ok(Some(0.0)));
    }

    #[test]
    fn lambda_bounds_are_the_pure_cases() {
        let mut image_only = blend(0.0);
        let mut prediction_only = blend(1.0);
        for f in [&mut image_only, &mut prediction_only] {
            f.update(Some(10.0), 1.0, 1.0).unwrap();
        }
        assert_eq!(image_only.update(Some(7.0), 1.0, 1.0), Ok(Some(7.0)));
        assert_eq!(prediction_only.update(Some(7.0), 1.0, 1.0), Ok(Some(9.0)));
    }

    #[test]
    fn bad_inputs_are_typed_and_leave_the_filter_unchanged() {
        let mut f = TemporalFilter::try_new(TemporalConfig::default()).unwrap();
        f.update(Some(10.0), 1.0, 0.1).unwrap();
        for dt_s in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                f.update(Some(9.0), 1.0, dt_s),
                Err(RangingError::InvalidTimeStep { .. })
            ));
        }
        assert!(matches!(
            f.update(None, f64::NAN, 0.1),
            Err(RangingError::InvalidSpeed { .. })
        ));
        for m in [-1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                f.update(Some(m), 1.0, 0.1),
                Err(RangingError::InvalidDistance { .. })
            ));
        }
        assert_eq!(f.estimate_m(), Some(10.0));
    }

    #[test]
    fn bad_configs_are_typed() {
        for lambda in [-0.1, 1.1, f64::NAN] {
            let c = TemporalConfig::Blend(BlendConfig {
                lambda,
                ..BlendConfig::default()
            });
            assert!(matches!(
                TemporalFilter::try_new(c),
                Err(RangingError::InvalidLambda { .. })
            ));
        }
        let c = BlendConfig {
            max_prediction_s: 0.0,
            ..BlendConfig::default()
        };
        assert!(matches!(
            c.validate(),
            Err(RangingError::InvalidParameter {
                name: "max_prediction_s",
                ..
            })
        ));
        let c = BlendConfig {
            max_prediction_s: f64::INFINITY,
            ..BlendConfig::default()
        };
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn passthrough_returns_the_measurement() {
        let mut f = TemporalFilter::try_new(TemporalConfig::None).unwrap();
        assert_eq!(f.update(Some(3.0), 1.0, 0.1), Ok(Some(3.0)));
        assert_eq!(f.update(None, 1.0, 0.1), Ok(None));
        f.update(Some(3.0), 1.0, 0.1).unwrap();
        f.reset();
        assert_eq!(f.estimate_m(), None);
    }

    fn any_config() -> impl Strategy<Value = TemporalConfig> {
        prop_oneof![
            Just(TemporalConfig::None),
            (0.0f64..=1.0, prop_oneof![Just(f64::INFINITY), 0.01f64..5.0]).prop_map(
                |(lambda, max_prediction_s)| TemporalConfig::Blend(BlendConfig {
                    lambda,
                    max_prediction_s
                })
            ),
            prop_oneof![Just(f64::INFINITY), 0.01f64..5.0].prop_map(|max_prediction_s| {
                TemporalConfig::Kalman(KalmanConfig {
                    max_prediction_s,
                    ..KalmanConfig::default()
                })
            }),
        ]
    }

    fn any_magnitude() -> impl Strategy<Value = f64> {
        prop_oneof![
            0.0f64..100.0,
            0.0f64..1e6,
            (0i32..300).prop_map(|e| 10f64.powi(e))
        ]
    }

    proptest! {
        #[test]
        fn outputs_are_never_nan_or_negative(
            config in any_config(),
            steps in prop::collection::vec(
                (prop::option::of(any_magnitude()), any_magnitude(), any::<bool>(), any_magnitude()),
                1..60,
            ),
        ) {
            let mut f = TemporalFilter::try_new(config).unwrap();
            for (measurement_m, speed, backwards, dt) in steps {
                let own_speed_mps = if backwards { -speed } else { speed };
                let dt_s = dt.max(1e-6);
                let out = f.update(measurement_m, own_speed_mps, dt_s).unwrap();
                if let Some(d) = out {
                    prop_assert!(d >= 0.0 && d.is_finite(), "{d} from {config:?}");
                }
                prop_assert_eq!(out, f.estimate_m());
            }
        }
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn every_kind_round_trips() {
            assert_round_trips(&TemporalConfig::default());
            assert_round_trips(&TemporalConfig::None);
            assert_round_trips(&TemporalConfig::Kalman(KalmanConfig::default()));
            assert_round_trips(&BlendConfig::default());
            assert_eq!(
                to_toml(&TemporalConfig::default()),
                "kind = \"blend\"\nlambda = 0.5\nmax_prediction_s = 2.0\n"
            );
            assert_eq!(to_toml(&TemporalConfig::None), "kind = \"none\"\n");
            // Infinity: TOML has it.
            let forever = BlendConfig {
                max_prediction_s: f64::INFINITY,
                ..BlendConfig::default()
            };
            assert_eq!(
                toml::from_str::<BlendConfig>(&to_toml(&forever)).unwrap(),
                forever
            );
        }

        #[test]
        fn missing_keys_take_the_defaults() {
            let t: TemporalConfig = toml::from_str("kind = \"blend\"\nlambda = 0.3").unwrap();
            let expected = BlendConfig {
                lambda: 0.3,
                ..BlendConfig::default()
            };
            assert_eq!(t, TemporalConfig::Blend(expected));
            let t: TemporalConfig = toml::from_str("kind = \"kalman\"\ngate_sigma = 2").unwrap();
            let expected = KalmanConfig {
                gate_sigma: 2.0,
                ..KalmanConfig::default()
            };
            assert_eq!(t, TemporalConfig::Kalman(expected));
            let t: TemporalConfig = serde_json::from_str(r#"{"kind": "none"}"#).unwrap();
            assert_eq!(t, TemporalConfig::None);
        }

        #[test]
        fn unknown_keys_and_kinds_are_named() {
            let e = toml_error::<TemporalConfig>("kind = \"blend\"\nlamda = 0.3");
            assert!(e.contains("unknown field `lamda`"), "{e}");
            // The Kalman keys do not belong to the blend.
            let e = toml_error::<TemporalConfig>("kind = \"blend\"\ngate_sigma = 3.0");
            assert!(e.contains("unknown field `gate_sigma`"), "{e}");
            let e = toml_error::<TemporalConfig>("kind = \"none\"\nlambda = 0.3");
            assert!(e.contains("unknown field `lambda`"), "{e}");
            let e = toml_error::<TemporalConfig>("kind = \"ekf\"");
            assert!(e.contains("unknown variant `ekf`"), "{e}");
            let e = toml_error::<TemporalConfig>("lambda = 0.3");
            assert!(e.contains("missing field `kind`"), "{e}");
        }

        #[test]
        fn out_of_range_values_are_named() {
            let e = toml_error::<TemporalConfig>("kind = \"blend\"\nlambda = 1.5");
            assert_eq!(e, "lambda: lambda 1.5 is outside [0, 1]");
            let e = toml_error::<BlendConfig>("max_prediction_s = 0.0");
            assert!(e.contains("`max_prediction_s` = 0"), "{e}");
            let e =
                toml_error::<TemporalConfig>("kind = \"kalman\"\nmax_consecutive_rejections = 0");
            assert!(e.contains("`kalman.max_consecutive_rejections` = 0"), "{e}");
        }
    }
}

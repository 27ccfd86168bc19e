//! A Kalman filter for the range to the person (the alternative to Eq. 11-12 that §V.C
//! mentions but does not describe).
//!
//! # Model
//! State `x = [r, u]`: the range `r` in metres and `u`, the part of the range rate **not**
//! explained by the lifebuoy's own speed, in m/s (the person drifting, a current, a bias of
//! the speed log; positive = opening). The own speed `v` is the control input:
//!
//! ```text
//! r' = r + (u − v)·dt        u' = u          (Eq. 11 is the case u = 0)
//! ```
//!
//! so `F = [[1, dt], [0, 1]]`, `B·v = [−v·dt, 0]`. Process noise: a piecewise-constant white
//! acceleration of standard deviation σ_a, `Q = σ_a²·[[dt⁴/4, dt³/2], [dt³/2, dt²]]`.
//! The measurement is D_img (Eq. 10), `H = [1, 0]`, with a standard deviation that grows with
//! the range, `σ_z = floor + fraction × r⁻` (monocular ranging errors are proportional to
//! range; r⁻ is the predicted range, not the measurement, so that an outlier cannot widen
//! its own acceptance). The covariance update uses the Joseph form, which stays symmetric and
//! positive semi-definite.
//!
//! # Gate
//! A measurement is rejected when its normalised innovation `y² / S` exceeds `gate_sigma²`
//! (default 3σ: a χ²(1) tail probability of 0.27 % for a consistent filter). A rejected
//! measurement makes the step prediction-only. After `max_consecutive_rejections` rejections
//! in a row the filter re-initialises on the latest measurement: the track itself was wrong
//! (initialised on a false detection, or the person is elsewhere).
//!
//! # Start and loss
//! The first measurement initialises `r = z`, `u = 0`, with variances `σ_z(z)²` and
//! `initial_rate_std_mps²`. After more than `max_prediction_s` without an accepted
//! measurement the track is dropped (see [`temporal`](crate::temporal)).

use crate::error::{RangingError, Result, require_non_negative, require_positive};
use crate::temporal::{RangeFilter, TrackClock, check_max_prediction, check_update};

/// Parameters of [`KalmanFilter`]. Defaults are engineering choices, not from the paper.
///
/// With the `serde` feature, a table of its fields; missing keys take the defaults and the
/// result is [validated](Self::validate). As for [`BlendConfig`](crate::BlendConfig),
/// `max_prediction_s = inf` has a TOML form but no JSON one.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct KalmanConfig {
    /// σ_a, standard deviation of the unmodelled acceleration of the range, m/s² (default
    /// 0.5: waves, the person's drift, speed changes of the lifebuoy).
    pub accel_std_mps2: f64,
    /// Fixed part of the measurement standard deviation, m (default 0.3).
    pub measurement_std_floor_m: f64,
    /// Part of the measurement standard deviation proportional to the range (default 0.15).
    pub measurement_std_fraction: f64,
    /// Initial standard deviation of the unexplained range rate u, m/s (default 1).
    pub initial_rate_std_mps: f64,
    /// Innovation gate in standard deviations (default 3; must be > 0).
    pub gate_sigma: f64,
    /// Re-initialise after this many consecutive gated-out measurements (default 3; ≥ 1).
    pub max_consecutive_rejections: u32,
    /// Drop the track after this long without an accepted measurement, s (default 2).
    pub max_prediction_s: f64,
}

impl Default for KalmanConfig {
    fn default() -> Self {
        Self {
            accel_std_mps2: 0.5,
            measurement_std_floor_m: 0.3,
            measurement_std_fraction: 0.15,
            initial_rate_std_mps: 1.0,
            gate_sigma: 3.0,
            max_consecutive_rejections: 3,
            max_prediction_s: 2.0,
        }
    }
}

impl KalmanConfig {
    /// Checks that every parameter is in range (a measurement noise that can be zero is
    /// rejected: the floor must be > 0).
    pub fn validate(&self) -> Result<()> {
        require_non_negative("kalman.accel_std_mps2", self.accel_std_mps2)?;
        require_positive(
            "kalman.measurement_std_floor_m",
            self.measurement_std_floor_m,
        )?;
        require_non_negative(
            "kalman.measurement_std_fraction",
            self.measurement_std_fraction,
        )?;
        require_positive("kalman.initial_rate_std_mps", self.initial_rate_std_mps)?;
        require_positive("kalman.gate_sigma", self.gate_sigma)?;
        if self.max_consecutive_rejections == 0 {
            return Err(RangingError::InvalidParameter {
                name: "kalman.max_consecutive_rejections",
                value: 0.0,
                expected: "at least 1",
            });
        }
        check_max_prediction(self.max_prediction_s)
    }

    /// Measurement variance at range `range_m`.
    fn measurement_variance(&self, range_m: f64) -> f64 {
        growing_variance(
            self.measurement_std_floor_m,
            self.measurement_std_fraction,
            range_m,
        )
    }
}

/// `(floor + fraction × max(x, 0))²`: the variance of a measurement whose standard deviation
/// grows with `x` (a range, or a person's width in the image).
pub(crate) fn growing_variance(floor: f64, fraction: f64, x: f64) -> f64 {
    let std = floor + fraction * x.max(0.0);
    std * std
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(KalmanConfig as "KalmanConfig" via KalmanConfigFields {
    accel_std_mps2: f64,
    measurement_std_floor_m: f64,
    measurement_std_fraction: f64,
    initial_rate_std_mps: f64,
    gate_sigma: f64,
    max_consecutive_rejections: u32,
    max_prediction_s: f64,
});

/// The filter's state and its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanState {
    /// Range r in metres (may be slightly negative after overshooting; outputs are clamped).
    pub range_m: f64,
    /// Range rate not explained by the own speed, u, in m/s (positive = opening).
    pub range_rate_mps: f64,
    /// Covariance `[[P_rr, P_ru], [P_ru, P_uu]]`, stored as `[P_rr, P_ru, P_uu]`.
    pub covariance: [f64; 3],
}

impl KalmanState {
    fn is_finite(&self) -> bool {
        self.range_m.is_finite()
            && self.range_rate_mps.is_finite()
            && self.covariance.iter().all(|p| p.is_finite())
    }

    /// Standard deviation of the range, m.
    pub fn range_std_m(&self) -> f64 {
        libm::sqrt(self.covariance[0])
    }
}

/// Range / range-rate Kalman filter with the own speed as control input (see the
/// [module documentation](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanFilter {
    config: KalmanConfig,
    state: Option<KalmanState>,
    rejections: u32,
    clock: TrackClock,
}

impl KalmanFilter {
    /// Validates the configuration.
    pub fn try_new(config: KalmanConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            state: None,
            rejections: 0,
            clock: TrackClock::default(),
        })
    }

    /// The current state, if there is a track.
    pub fn state(&self) -> Option<&KalmanState> {
        self.state.as_ref()
    }

    /// How many measurements in a row the gate has rejected.
    pub fn consecutive_rejections(&self) -> u32 {
        self.rejections
    }

    fn initialise(&mut self, measurement_m: f64) {
        let rate_var = self.config.initial_rate_std_mps * self.config.initial_rate_std_mps;
        self.state = Some(KalmanState {
            range_m: measurement_m,
            range_rate_mps: 0.0,
            covariance: [
                self.config.measurement_variance(measurement_m),
                0.0,
                rate_var,
            ],
        });
        self.rejections = 0;
        self.clock.measured();
    }

    /// Drops the track and starts a new one on the measurement, if any.
    fn restart(&mut self, measurement_m: Option<f64>) -> Option<f64> {
        self.reset();
        if let Some(z) = measurement_m {
            self.initialise(z);
        }
        self.estimate_m()
    }

    /// Time update: `x = F x + B v`, `P = F P Fᵀ + Q`.
    fn predict(s: &mut KalmanState, own_speed_mps: f64, dt_s: f64, accel_std_mps2: f64) {
        let rate = s.range_rate_mps;
        cv_predict(
            &mut s.range_m,
            rate,
            &mut s.covariance,
            -own_speed_mps,
            dt_s,
            accel_std_mps2,
        );
    }

    /// Measurement update if the innovation passes the gate; returns whether it did.
    fn correct(s: &mut KalmanState, measurement_m: f64, r_var: f64, gate_sigma: f64) -> bool {
        let innovation = measurement_m - s.range_m;
        let s_var = s.covariance[0] + r_var;
        if innovation * innovation > gate_sigma * gate_sigma * s_var {
            return false;
        }
        cv_correct(
            &mut s.range_m,
            &mut s.range_rate_mps,
            &mut s.covariance,
            innovation,
            r_var,
        );
        true
    }
}

/// The constant-velocity time update of one axis `[value, rate]` with covariance
/// `[P_vv, P_vr, P_rr]`: `value += (rate + drift)·dt` (the drift is the control input, e.g.
/// `−v` for the range while the lifebuoy closes at `v`), `P = F P Fᵀ + Q` with a white
/// acceleration of standard deviation `accel_std` (the [module documentation](self)'s model,
/// shared by the person tracks of [`crate::track`]).
pub(crate) fn cv_predict(
    value: &mut f64,
    rate: f64,
    covariance: &mut [f64; 3],
    drift: f64,
    dt_s: f64,
    accel_std: f64,
) {
    let [p_rr, p_ru, p_uu] = *covariance;
    let q = accel_std * accel_std;
    let (dt2, dt3, dt4) = (dt_s * dt_s, dt_s * dt_s * dt_s, dt_s * dt_s * dt_s * dt_s);
    *value += (rate + drift) * dt_s;
    *covariance = [
        p_rr + 2.0 * dt_s * p_ru + dt2 * p_uu + q * dt4 / 4.0,
        p_ru + dt_s * p_uu + q * dt3 / 2.0,
        p_uu + q * dt2,
    ];
}

/// The measurement update of one axis (`H = [1, 0]`) for `innovation = z − value` and
/// measurement variance `r_var`, in Joseph form: `P = (I − K H) P (I − K H)ᵀ + K R Kᵀ`.
pub(crate) fn cv_correct(
    value: &mut f64,
    rate: &mut f64,
    covariance: &mut [f64; 3],
    innovation: f64,
    r_var: f64,
) {
    let [p_rr, p_ru, p_uu] = *covariance;
    let s_var = p_rr + r_var;
    let (k_r, k_u) = (p_rr / s_var, p_ru / s_var);
    *value += k_r * innovation;
    *rate += k_u * innovation;
    let a = 1.0 - k_r;
    *covariance = [
        a * a * p_rr + k_r * k_r * r_var,
        a * (p_ru - k_u * p_rr) + k_r * k_u * r_var,
        p_uu - 2.0 * k_u * p_ru + k_u * k_u * p_rr + k_u * k_u * r_var,
    ];
}

impl RangeFilter for KalmanFilter {
    fn update(
        &mut self,
        measurement_m: Option<f64>,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<Option<f64>> {
        check_update(measurement_m, own_speed_mps, dt_s)?;
        let config = self.config;
        if !self.clock.advance(dt_s, config.max_prediction_s) {
            return Ok(self.restart(measurement_m));
        }
        let Some(state) = self.state.as_mut() else {
            return Ok(self.restart(measurement_m));
        };
        Self::predict(state, own_speed_mps, dt_s, config.accel_std_mps2);
        if !state.is_finite() {
            // An extreme step overflowed the prediction.
            return Ok(self.restart(measurement_m));
        }
        let Some(z) = measurement_m else {
            return Ok(self.estimate_m());
        };
        let r_var = config.measurement_variance(state.range_m);
        let accepted = Self::correct(state, z, r_var, config.gate_sigma);
        if !state.is_finite() {
            return Ok(self.restart(measurement_m));
        }
        if accepted {
            self.rejections = 0;
            self.clock.measured();
        } else {
            self.rejections += 1;
            if self.rejections >= config.max_consecutive_rejections {
                self.initialise(z);
            }
        }
        Ok(self.estimate_m())
    }

    fn estimate_m(&self) -> Option<f64> {
        self.state.map(|s| s.range_m.max(0.0))
    }

    fn reset(&mut self) {
        self.state = None;
        self.rejections = 0;
        self.clock = TrackClock::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn filter() -> KalmanFilter {
        KalmanFilter::try_new(KalmanConfig::default()).unwrap()
    }

    /// Deterministic zero-mean noise in [−1, 1] (a fixed LCG), to keep the tests repeatable.
    fn noise(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn first_measurement_initialises_then_predicts_with_own_speed() {
        let mut f = filter();
        assert_eq!(f.update(None, 2.0, 0.1), Ok(None));
        assert_eq!(f.update(Some(10.0), 2.0, 0.1), Ok(Some(10.0)));
        let s = *f.state().unwrap();
        let std = 0.3 + 0.15 * 10.0;
        assert_eq!(s.covariance, [std * std, 0.0, 1.0]);
        // Prediction only: 10 − 2 × 0.5 = 9 m (u = 0).
        assert_eq!(f.update(None, 2.0, 0.5), Ok(Some(9.0)));
        assert!(f.state().unwrap().range_std_m() > s.range_std_m());
    }

    #[test]
    fn covariance_stays_symmetric_positive_definite() {
        let mut f = filter();
        let mut seed = 7;
        for _ in 0..500 {
            let z = 20.0 + noise(&mut seed);
            f.update(Some(z), 0.0, 0.05).unwrap();
            let [p_rr, p_ru, p_uu] = f.state().unwrap().covariance;
            assert!(p_rr > 0.0 && p_uu > 0.0 && p_rr * p_uu - p_ru * p_ru > 0.0);
        }
    }

    #[test]
    fn gate_rejects_a_gross_outlier_and_reinitialises_after_three() {
        let mut f = filter();
        for _ in 0..20 {
            f.update(Some(8.0), 0.0, 0.1).unwrap();
        }
        // A lifebuoy taken for an arm, 2 m away: rejected, the estimate stays near 8 m.
        let d = f.update(Some(2.0), 0.0, 0.1).unwrap().unwrap();
        assert!((d - 8.0).abs() < 0.1, "{d}");
        assert_eq!(f.consecutive_rejections(), 1);
        f.update(Some(2.0), 0.0, 0.1).unwrap();
        // The third in a row: the track was wrong, start again there.
        assert_eq!(f.update(Some(2.0), 0.0, 0.1), Ok(Some(2.0)));
        assert_eq!(f.consecutive_rejections(), 0);
    }

    #[test]
    fn track_is_dropped_after_max_prediction() {
        let mut f = filter();
        f.update(Some(8.0), 1.0, 0.5).unwrap();
        for _ in 0..4 {
            assert!(f.update(None, 1.0, 0.5).unwrap().is_some());
        }
        assert_eq!(f.update(None, 1.0, 0.5), Ok(None));
        assert_eq!(f.state(), None);
    }

    #[test]
    fn bad_config_is_typed() {
        let bad = [
            KalmanConfig {
                measurement_std_floor_m: 0.0,
                ..KalmanConfig::default()
            },
            KalmanConfig {
                gate_sigma: f64::NAN,
                ..KalmanConfig::default()
            },
            KalmanConfig {
                max_consecutive_rejections: 0,
                ..KalmanConfig::default()
            },
            KalmanConfig {
                accel_std_mps2: -1.0,
                ..KalmanConfig::default()
            },
            KalmanConfig {
                max_prediction_s: -1.0,
                ..KalmanConfig::default()
            },
        ];
        for c in bad {
            assert!(matches!(
                KalmanFilter::try_new(c),
                Err(RangingError::InvalidParameter { .. })
            ));
        }
    }

    proptest! {
        #[test]
        fn converges_to_a_constant_target_from_a_wrong_start(
            target_m in 1.0f64..40.0,
            wrong_start_m in 0.0f64..60.0,
            seed in any::<u64>(),
        ) {
            let mut f = filter();
            let mut seed = seed;
            f.update(Some(wrong_start_m), 0.0, 0.1).unwrap();
            let mut estimate = None;
            for _ in 0..100 {
                let z = target_m * (1.0 + 0.05 * noise(&mut seed));
                estimate = f.update(Some(z), 0.0, 0.1).unwrap();
            }
            let estimate = estimate.unwrap_or(f64::NAN);
            prop_assert!((estimate - target_m).abs() < 0.05 * target_m + 0.1,
                "{estimate} vs {target_m}");
        }

        #[test]
        fn tracks_a_constant_closing_speed(
            duration_s in 8.0f64..20.0,
            closing_mps in 0.5f64..4.0,
            own_speed_known in any::<bool>(),
            seed in any::<u64>(),
        ) {
            // The range shrinks at a constant rate to 5 m. Either the own speed explains it
            // all, or the own speed is reported as 0 (the person drifts towards a stopped
            // lifebuoy) and the filter must learn u = −closing from the measurements.
            let (mut f, mut seed, dt) = (filter(), seed, 0.1);
            let start_m = 5.0 + closing_mps * duration_s;
            let own_speed = if own_speed_known { closing_mps } else { 0.0 };
            let mut t = 0.0;
            let mut last = (0.0, None);
            while start_m - closing_mps * t > 5.0 {
                let truth = start_m - closing_mps * t;
                let z = truth * (1.0 + 0.03 * noise(&mut seed));
                last = (truth, f.update(Some(z), own_speed, dt).unwrap());
                t += dt;
            }
            let (truth, estimate) = (last.0, last.1.unwrap_or(f64::NAN));
            prop_assert!((estimate - truth).abs() < 0.1 * truth, "{estimate} vs {truth}");
            let u = f.state().unwrap().range_rate_mps;
            let expected_u = own_speed - closing_mps;
            prop_assert!((u - expected_u).abs() < 0.5, "u = {u}, expected {expected_u}");
        }
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn default_round_trips() {
            assert_round_trips(&KalmanConfig::default());
        }

        #[test]
        fn missing_keys_take_the_defaults() {
            let c: KalmanConfig = toml::from_str("accel_std_mps2 = 0.0").unwrap();
            let expected = KalmanConfig {
                accel_std_mps2: 0.0,
                ..KalmanConfig::default()
            };
            assert_eq!(c, expected);
        }

        #[test]
        fn unknown_key_is_named() {
            let e = json_error::<KalmanConfig>(r#"{"gate": 3.0}"#);
            assert!(e.contains("unknown field `gate`"), "{e}");
        }

        #[test]
        fn out_of_range_values_are_named() {
            let e = toml_error::<KalmanConfig>("measurement_std_floor_m = 0.0");
            assert!(e.contains("`kalman.measurement_std_floor_m` = 0"), "{e}");
            let e = toml_error::<KalmanConfig>("accel_std_mps2 = -0.5");
            assert!(e.contains("`kalman.accel_std_mps2` = -0.5"), "{e}");
            let e = toml_error::<KalmanConfig>("gate_sigma = nan");
            assert!(e.contains("`kalman.gate_sigma` = NaN"), "{e}");
        }
    }
}

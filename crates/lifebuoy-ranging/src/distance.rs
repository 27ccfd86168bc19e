//! Distance of one box (§V.C, Eq. 7-9, 13); the fused distance of a frame is Eq. 10, the
//! [vote](crate::vote) and weighted mean over these.
//!
//! # Units
//! D in metres, W (real size, Table I) in centimetres, w (box diagonal, Eq. 8) in pixels **of
//! the calibration resolution**; hence `a` is in m·px/cm and `b` in metres.
//!
//! # Frames at another resolution
//! The paper's fit (Eq. 13: a = 66.38, b = −2.71) was made on 1920 × 1080 images from a
//! camera with ω = 120°. A box measured in a frame of a different resolution is first scaled
//! to that reference: `w_ref = w × reference_width_px / width_px`. With square pixels and the
//! same horizontal field of view this is exactly the ratio of the focal lengths in pixels, so
//! the pinhole relation of Eq. 7 behind the fit is preserved.
//!
//! When the frame's aspect ratio differs from the reference (4:3 against 16:9, say), the
//! scale is still the horizontal ratio, applied to the whole diagonal; the height is not
//! used. This treats the frame as the same horizontal field of view with more or fewer rows,
//! i.e. a vertical crop or extension, which is what [`Camera::fov_deg`] (horizontal) means.
//! If the frame is instead a *stretched* resize (non-square pixels), map the boxes back to a
//! square-pixel frame before ranging; and if the horizontal field of view itself differs from
//! the calibration camera's, recalibrate.
//!
//! # A caveat on Eq. 13
//! For an ideal pinhole camera Eq. 7 gives `a = f_px / 100` (W in cm, D in m). With ω = 120°
//! at 1920 px, `f_px = 960 / tan 60° = 554 px`, i.e. a ≈ 5.54, while the paper's fit has
//! a = 66.38, which corresponds to `f_px ≈ 6638 px` (a horizontal field of view of about 16.5°
//! at 1920 px). Eq. 13 is kept as the default because it is the paper's, but it is not
//! consistent with the paper's stated camera: calibrate ([`calibrate`](crate::calibrate)) for
//! any real camera.
//!
//! # Near range
//! With b < 0, Eq. 9 becomes negative for very large boxes (w > a·W / −b; a face wider than
//! about 735 px in 1920 × 1080 with Eq. 13). Such results are clamped to 0 m: the part is at
//! the lifebuoy. The clamp keeps "a bigger box is never farther" true.

use crate::camera::{Camera, validate_resolution};
use crate::error::{RangingError, Result};

/// The coefficients of Eq. 9, `D = a × (W / w) + b`, and the resolution they were fitted at.
///
/// With the `serde` feature, a table of its fields; missing keys take Eq. 13's values and the
/// result is [validated](Self::validate):
/// ```toml
/// a = 66.38
/// b = -2.71
/// reference_width_px = 1920
/// reference_height_px = 1080
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Calibration {
    /// Slope a in m·px/cm (finite, positive). Paper (Eq. 13): 66.38.
    pub a: f64,
    /// Offset b in metres (finite). Paper (Eq. 13): −2.71.
    pub b: f64,
    /// Width in pixels of the images the fit was made on (paper: 1920).
    pub reference_width_px: u32,
    /// Height in pixels of the images the fit was made on (paper: 1080). Recorded and
    /// validated, but not used for scaling, which follows the width (see the
    /// [module documentation](self)).
    pub reference_height_px: u32,
}

impl Default for Calibration {
    /// The paper's Eq. 13, fitted at 1920 × 1080 with ω = 120°.
    fn default() -> Self {
        Self {
            a: 66.38,
            b: -2.71,
            reference_width_px: 1920,
            reference_height_px: 1080,
        }
    }
}

impl Calibration {
    /// Checks that a is finite and positive, b finite, and the reference resolution non-zero.
    pub fn validate(&self) -> Result<()> {
        if !(self.a.is_finite() && self.a > 0.0 && self.b.is_finite()) {
            return Err(RangingError::InvalidCalibration {
                a: self.a,
                b: self.b,
            });
        }
        validate_resolution(self.reference_width_px, self.reference_height_px)
    }

    /// Eq. 9 at the reference resolution: `a × W / w + b`, in metres, unclamped.
    /// `real_size_cm` is W, `box_diagonal_px` is w in reference pixels.
    pub fn eq9_distance_m(&self, real_size_cm: f64, box_diagonal_px: f64) -> f64 {
        self.a * (real_size_cm / box_diagonal_px) + self.b
    }

    /// Factor that converts pixel lengths of `camera`'s frames into reference pixels:
    /// `reference_width_px / width_px` (see the [module documentation](self)).
    pub fn scale_to_reference(&self, camera: &Camera) -> f64 {
        f64::from(self.reference_width_px) / f64::from(camera.width_px)
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(Calibration as "Calibration" via CalibrationFields {
    a: f64,
    b: f64,
    reference_width_px: u32,
    reference_height_px: u32,
} resolution ["reference_width_px", "reference_height_px"]);

/// A [`Calibration`] bound to a validated [`Camera`], with the resolution scale precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceModel {
    calibration: Calibration,
    scale_to_reference: f64,
}

impl DistanceModel {
    /// Validates both and precomputes the resolution scale.
    pub fn try_new(camera: &Camera, calibration: Calibration) -> Result<Self> {
        camera.validate()?;
        calibration.validate()?;
        Ok(Self {
            calibration,
            scale_to_reference: calibration.scale_to_reference(camera),
        })
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// Distance in metres of a part of real size `real_size_cm` (W, Table I) whose box
    /// diagonal (Eq. 8) is `box_diagonal_px` in the camera's frame: Eq. 9 with w scaled to
    /// the calibration resolution, clamped to ≥ 0.
    ///
    /// Monotone: a bigger box is never farther. `box_diagonal_px` must be positive (boxes
    /// are checked by [`FrameRanger`](crate::FrameRanger)).
    pub fn distance_m(&self, real_size_cm: f64, box_diagonal_px: f64) -> f64 {
        let reference_px = box_diagonal_px * self.scale_to_reference;
        self.calibration
            .eq9_distance_m(real_size_cm, reference_px)
            .max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn model(camera: Camera) -> DistanceModel {
        match DistanceModel::try_new(&camera, Calibration::default()) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn eq_13_face_with_200_px_diagonal() {
        // 66.38 × 30 / 200 − 2.71 = 9.957 − 2.71 = 7.247 m.
        let d = model(Camera::default()).distance_m(30.0, 200.0);
        assert!((d - 7.247).abs() < 1e-12, "{d}");
    }

    #[test]
    fn smaller_frame_is_scaled_to_the_reference() {
        // 1280 × 720 is 2/3 of 1920 × 1080: a 133.33 px diagonal there is 200 px at 1920.
        let camera = Camera {
            width_px: 1280,
            height_px: 720,
            ..Camera::default()
        };
        let d = model(camera).distance_m(30.0, 200.0 * 2.0 / 3.0);
        assert!((d - 7.247).abs() < 1e-12, "{d}");
        // 4:3 at 1440 x 1080: same horizontal scale as 1920 (x 4/3), height ignored.
        let camera = Camera {
            width_px: 1440,
            height_px: 1080,
            ..Camera::default()
        };
        let d = model(camera).distance_m(30.0, 150.0);
        assert!((d - 7.247).abs() < 1e-12, "{d}");
    }

    #[test]
    fn huge_box_is_clamped_to_zero() {
        // a·W/−b = 66.38 × 30 / 2.71 = 734.8 px: beyond it Eq. 9 would be negative.
        let m = model(Camera::default());
        assert_eq!(m.distance_m(30.0, 1000.0), 0.0);
        assert!(m.distance_m(30.0, 700.0) > 0.0);
    }

    #[test]
    fn bad_calibration_is_rejected() {
        for (a, b) in [
            (0.0, 1.0),
            (-1.0, 0.0),
            (f64::NAN, 0.0),
            (1.0, f64::INFINITY),
        ] {
            let c = Calibration {
                a,
                b,
                ..Calibration::default()
            };
            assert!(matches!(
                c.validate(),
                Err(RangingError::InvalidCalibration { .. })
            ));
        }
        let c = Calibration {
            reference_height_px: 0,
            ..Calibration::default()
        };
        assert!(matches!(
            c.validate(),
            Err(RangingError::InvalidResolution { .. })
        ));
    }

    proptest! {
        #[test]
        fn bigger_box_is_never_farther(
            w in 1.0f64..3000.0,
            grow in 0.0f64..3000.0,
            real_size_cm in 1.0f64..200.0,
            width_px in 64u32..4096,
        ) {
            let m = model(Camera { width_px, height_px: width_px * 9 / 16, ..Camera::default() });
            let near = m.distance_m(real_size_cm, w + grow);
            let far = m.distance_m(real_size_cm, w);
            prop_assert!(near <= far, "{near} > {far}");
            prop_assert!(near >= 0.0 && near.is_finite());
        }
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn default_round_trips() {
            assert_round_trips(&Calibration::default());
        }

        #[test]
        fn missing_keys_take_eq_13() {
            let c: Calibration = toml::from_str("a = 5.54\nb = 0.0").unwrap();
            let expected = Calibration {
                a: 5.54,
                b: 0.0,
                ..Calibration::default()
            };
            assert_eq!(c, expected);
        }

        #[test]
        fn unknown_key_is_named() {
            let e = toml_error::<Calibration>("reference_width = 1280");
            assert!(e.contains("unknown field `reference_width`"), "{e}");
        }

        #[test]
        fn out_of_range_values_are_named() {
            let e = toml_error::<Calibration>("a = -66.38");
            assert!(e.starts_with("a: calibration a = -66.38"), "{e}");
            let e = json_error::<Calibration>(r#"{"a": 0.0}"#);
            assert!(e.starts_with("a: "), "{e}");
            let e = toml_error::<Calibration>("reference_height_px = 0");
            assert!(e.starts_with("reference_height_px: "), "{e}");
            let e = toml_error::<Calibration>("reference_width_px = 0");
            assert!(e.starts_with("reference_width_px: "), "{e}");
            // b is only checked for finiteness, which TOML can violate.
            let e = toml_error::<Calibration>("b = inf");
            assert!(e.starts_with("b: "), "{e}");
            let e = toml_error::<Calibration>("b = nan");
            assert!(e.starts_with("b: "), "{e}");
        }
    }
}

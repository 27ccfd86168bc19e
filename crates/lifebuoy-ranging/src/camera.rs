//! The camera model of §V.B: a horizontal field of view ω and a resolution Rx × Ry.

use crate::error::{RangingError, Result};

/// The lifebuoy's forward camera, as seen in the frames passed to the ranger.
///
/// `width_px` × `height_px` is the resolution of the frames whose boxes are passed to
/// [`FrameRanger::locate`](crate::FrameRanger::locate) (the paper's Rx × Ry), and `fov_deg`
/// is the horizontal field of view ω *of those frames*. Pixels are assumed square.
///
/// With the `serde` feature, a table of its fields; missing keys take the paper's values and
/// the result is [validated](Self::validate):
/// ```toml
/// fov_deg = 120.0
/// width_px = 1920
/// height_px = 1080
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Camera {
    /// Horizontal field of view ω in degrees, strictly between 0 and 180 (paper: 120).
    pub fov_deg: f64,
    /// Frame width Rx in pixels (paper: 1920).
    pub width_px: u32,
    /// Frame height Ry in pixels (paper: 1080).
    pub height_px: u32,
}

impl Default for Camera {
    /// The paper's camera (§V.D): ω = 120°, 1920 × 1080.
    fn default() -> Self {
        Self {
            fov_deg: 120.0,
            width_px: 1920,
            height_px: 1080,
        }
    }
}

impl Camera {
    /// Checks ω ∈ (0°, 180°) and a non-zero resolution.
    pub fn validate(&self) -> Result<()> {
        if !(self.fov_deg.is_finite() && self.fov_deg > 0.0 && self.fov_deg < 180.0) {
            return Err(RangingError::InvalidFov {
                fov_deg: self.fov_deg,
            });
        }
        validate_resolution(self.width_px, self.height_px)
    }

    /// Horizontal coordinate of the image centre, Rx / 2, in pixels (0° in Eq. 5).
    pub fn centre_x_px(&self) -> f64 {
        f64::from(self.width_px) / 2.0
    }

    /// Pinhole focal length in pixels, `f_px = (Rx / 2) / tan(ω / 2)` (the exact alternative
    /// to the linear Eq. 5; see [`BearingModel::Pinhole`](crate::BearingModel::Pinhole)).
    pub fn focal_length_px(&self) -> f64 {
        self.centre_x_px() / libm::tan(self.fov_deg.to_radians() / 2.0)
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(Camera as "Camera" via CameraFields {
    fov_deg: f64,
    width_px: u32,
    height_px: u32,
});

/// Checks that neither side of a resolution is zero.
pub(crate) fn validate_resolution(width_px: u32, height_px: u32) -> Result<()> {
    if width_px == 0 || height_px == 0 {
        Err(RangingError::InvalidResolution {
            width_px,
            height_px,
        })
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_camera_is_valid() {
        assert_eq!(Camera::default().validate(), Ok(()));
        assert_eq!(Camera::default().centre_x_px(), 960.0);
    }

    #[test]
    fn focal_length_of_the_paper_camera() {
        // 960 / tan(60°) = 960 / sqrt(3) = 554.2563 px.
        let f = Camera::default().focal_length_px();
        assert!((f - 960.0 / 3f64.sqrt()).abs() < 1e-9, "{f}");
    }

    #[test]
    fn fov_outside_open_interval_is_rejected() {
        for fov_deg in [0.0, -10.0, 180.0, 200.0, f64::NAN, f64::INFINITY] {
            let camera = Camera {
                fov_deg,
                ..Camera::default()
            };
            assert!(
                matches!(camera.validate(), Err(RangingError::InvalidFov { .. })),
                "{fov_deg}"
            );
        }
    }

    #[test]
    fn zero_resolution_is_rejected() {
        let camera = Camera {
            width_px: 0,
            ..Camera::default()
        };
        assert_eq!(
            camera.validate(),
            Err(RangingError::InvalidResolution {
                width_px: 0,
                height_px: 1080
            })
        );
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn default_round_trips() {
            assert_round_trips(&Camera::default());
            assert_eq!(
                to_toml(&Camera::default()),
                "fov_deg = 120.0\nwidth_px = 1920\nheight_px = 1080\n"
            );
        }

        #[test]
        fn missing_keys_take_the_paper_values() {
            let camera: Camera = toml::from_str("width_px = 1280\nheight_px = 720").unwrap();
            let expected = Camera {
                width_px: 1280,
                height_px: 720,
                ..Camera::default()
            };
            assert_eq!(camera, expected);
            assert_eq!(
                serde_json::from_str::<Camera>("{}").unwrap(),
                Camera::default()
            );
        }

        #[test]
        fn unknown_key_is_named() {
            let e = toml_error::<Camera>("fov = 90.0");
            assert!(e.contains("unknown field `fov`"), "{e}");
            assert!(e.contains("`fov_deg`"), "{e}");
        }

        #[test]
        fn out_of_range_values_are_named() {
            let e = toml_error::<Camera>("fov_deg = 200.0");
            assert_eq!(e, "fov_deg: field of view 200 deg is outside (0, 180)");
            let e = json_error::<Camera>(r#"{"fov_deg": 0}"#);
            assert!(e.starts_with("fov_deg: "), "{e}");
            let e = toml_error::<Camera>("height_px = 0");
            assert!(e.starts_with("height_px: "), "{e}");
            let e = toml_error::<Camera>("width_px = 0");
            assert!(e.starts_with("width_px: "), "{e}");
            let e = toml_error::<Camera>("width_px = -1920");
            assert!(e.contains("-1920"), "{e}");
        }
    }
}

//! Direction of one box (§V.B, Eq. 5); the fused direction of a frame is Eq. 6, the
//! [vote](crate::vote) and weighted mean over these.
//!
//! **Sign convention**: 0° is straight ahead (the image centre, Rx / 2); **negative is left**,
//! positive is right; the left image edge is −ω/2 and the right edge +ω/2. The paper's Fig. 9
//! reports "39.6° to the left", which is −39.6° here. Box centres outside the frame (a box
//! that sticks out of the image) give angles beyond ±ω/2; they are not clipped.

use crate::camera::Camera;
use crate::error::Result;

/// How a box centre maps to an angle.
///
/// With the `serde` feature, the variant's name in snake case: `bearing_model = "linear"` or
/// `"pinhole"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum BearingModel {
    /// The paper's Eq. 5: the angle is linear in the pixel column,
    /// `θ = (x_c − Rx/2) / Rx × ω`. Exact at the centre and the edges, but for a rectilinear
    /// (pinhole) lens it underestimates angles in between (by 10.9° at a quarter width with
    /// ω = 120°). Default, since the paper's calibration and Fig. 9 use it.
    #[default]
    Linear,
    /// The exact angle for a rectilinear (pinhole) lens,
    /// `θ = atan((x_c − Rx/2) / f_px)` with `f_px = (Rx/2) / tan(ω/2)`; agrees with
    /// [`Linear`](Self::Linear) at the centre and the edges.
    Pinhole,
}

/// A [`BearingModel`] bound to a validated [`Camera`], with its constants precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingMapper {
    model: BearingModel,
    centre_x_px: f64,
    /// ω / Rx for the linear model, f_px for the pinhole model.
    scale: f64,
}

impl BearingMapper {
    /// Validates the camera and precomputes the mapping.
    pub fn try_new(camera: &Camera, model: BearingModel) -> Result<Self> {
        camera.validate()?;
        let scale = match model {
            BearingModel::Linear => camera.fov_deg / f64::from(camera.width_px),
            BearingModel::Pinhole => camera.focal_length_px(),
        };
        Ok(Self {
            model,
            centre_x_px: camera.centre_x_px(),
            scale,
        })
    }

    /// The model in use.
    pub fn model(&self) -> BearingModel {
        self.model
    }

    /// Bearing in degrees (negative = left) of a box whose horizontal centre
    /// `(xmin + xmax) / 2` is `centre_x_px` (Eq. 5, or its pinhole variant).
    pub fn bearing_deg(&self, centre_x_px: f64) -> f64 {
        let offset_px = centre_x_px - self.centre_x_px;
        match self.model {
            BearingModel::Linear => offset_px * self.scale,
            BearingModel::Pinhole => libm::atan(offset_px / self.scale).to_degrees(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::RangingError;
    use proptest::prelude::*;

    fn mapper(model: BearingModel) -> BearingMapper {
        match BearingMapper::try_new(&Camera::default(), model) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn eq_5_linear_edges_and_centre() {
        let m = mapper(BearingModel::Linear);
        assert_eq!(m.bearing_deg(0.0), -60.0);
        assert_eq!(m.bearing_deg(960.0), 0.0);
        assert_eq!(m.bearing_deg(1920.0), 60.0);
        // A quarter width to the left: (480 - 960) / 1920 * 120 = -30°.
        assert_eq!(m.bearing_deg(480.0), -30.0);
    }

    #[test]
    fn pinhole_variant() {
        let m = mapper(BearingModel::Pinhole);
        assert!((m.bearing_deg(0.0) + 60.0).abs() < 1e-12);
        assert_eq!(m.bearing_deg(960.0), 0.0);
        assert!((m.bearing_deg(1920.0) - 60.0).abs() < 1e-12);
        // A quarter width to the right: atan(480 / (960 / tan 60°)) = atan(tan(60°) / 2)
        // = atan(0.8660254) = 40.8934°.
        let expected = libm::atan(libm::tan(60f64.to_radians()) / 2.0).to_degrees();
        assert!((expected - 40.893_394_649_131).abs() < 1e-9);
        assert!((m.bearing_deg(1440.0) - expected).abs() < 1e-12);
    }

    #[test]
    fn bad_camera_is_rejected() {
        let camera = Camera {
            fov_deg: 180.0,
            ..Camera::default()
        };
        assert!(matches!(
            BearingMapper::try_new(&camera, BearingModel::Pinhole),
            Err(RangingError::InvalidFov { .. })
        ));
    }

    proptest! {
        #[test]
        fn bearing_is_antisymmetric_and_monotone(
            offset_256ths in 0u32..(1200 * 256),
            step in 0.001f64..100.0,
            fov_deg in 1.0f64..179.0,
            pinhole in any::<bool>(),
        ) {
            let model = if pinhole { BearingModel::Pinhole } else { BearingModel::Linear };
            let camera = Camera { fov_deg, ..Camera::default() };
            let m = BearingMapper::try_new(&camera, model)
                .map_err(|e| TestCaseError::fail(alloc::format!("{e}")))?;
            let c = camera.centre_x_px();
            // On a 1/256 px grid, c ± offset is exact, so antisymmetry must be exact too.
            let offset = f64::from(offset_256ths) / 256.0;
            prop_assert_eq!(m.bearing_deg(c - offset), -m.bearing_deg(c + offset));
            prop_assert!(m.bearing_deg(c + offset + step) > m.bearing_deg(c + offset));
        }
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn names_round_trip() {
            for (model, name) in [
                (BearingModel::Linear, "\"linear\""),
                (BearingModel::Pinhole, "\"pinhole\""),
            ] {
                assert_eq!(serde_json::to_string(&model).unwrap(), name);
                assert_eq!(serde_json::from_str::<BearingModel>(name).unwrap(), model);
            }
            let e = json_error::<BearingModel>("\"Pinhole\"");
            assert!(e.contains("unknown variant `Pinhole`"), "{e}");
        }
    }
}

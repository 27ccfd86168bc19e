//! Steering from detections, without a detector: identification, bearing and distance
//! (Eq. 4-10), the temporal filter (Eq. 11-12 or Kalman) and the speed levels (§V.C). The
//! [`RescuePipeline`](crate::RescuePipeline) runs it after its detector; a replay
//! ([`crate::live::RescueLoop::replay`]) runs it alone on recorded detections.

use lifebuoy_ranging::{
    Camera, FrameMeasurement, FrameRanger, PartObservation, RangeFilter, RangingConfig,
    SpeedCommand, SpeedController, TemporalFilter,
};

use crate::error::Result;
use crate::pipeline::{Detection, FrameReport, PipelineConfig};

/// The stateful part of the per-frame loop after detection (see the [module docs](self)).
#[derive(Debug)]
pub struct Steering {
    config: PipelineConfig,
    ranger: Option<FrameRanger>,
    filter: TemporalFilter,
    speed: SpeedController,
}

impl Steering {
    /// Validates the ranging, temporal and speed settings of `config`.
    pub fn new(config: &PipelineConfig) -> Result<Self> {
        config.validate()?;
        config.ranging.validate()?;
        Ok(Self {
            config: config.clone(),
            ranger: None,
            filter: TemporalFilter::try_new(config.temporal)?,
            speed: SpeedController::try_new(config.speed)?,
        })
    }

    /// The settings.
    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// Identification, bearing and distance (Eq. 4-10) for detections in a `width x height`
    /// frame; no state changes besides caching the ranger for this resolution.
    pub fn locate(
        &mut self,
        width: u32,
        height: u32,
        detections: &[Detection],
    ) -> Result<FrameMeasurement> {
        let fits = self.ranger.as_ref().is_some_and(|r| {
            let c = r.config().camera;
            (c.width_px, c.height_px) == (width, height)
        });
        let ranger = match self.ranger.take() {
            Some(ranger) if fits => self.ranger.insert(ranger),
            _ => {
                let camera = Camera {
                    width_px: width,
                    height_px: height,
                    ..self.config.ranging.camera
                };
                self.ranger.insert(FrameRanger::try_new(RangingConfig {
                    camera,
                    ..self.config.ranging.clone()
                })?)
            }
        };
        let observations: Vec<PartObservation<'_>> = detections
            .iter()
            .map(|d| PartObservation {
                class_name: &d.class_name,
                bbox: d.bbox.into(),
                confidence: f64::from(d.confidence).clamp(0.0, 1.0),
            })
            .collect();
        Ok(ranger.locate(&observations)?)
    }

    /// One frame's detections: locate, correct the distance with the lifebuoy's own speed
    /// `own_speed_mps` over the `dt_s` seconds since the last frame, and derive the command.
    pub fn steer(
        &mut self,
        width: u32,
        height: u32,
        detections: Vec<Detection>,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<FrameReport> {
        let measurement = self.locate(width, height, &detections)?;
        let distance_filtered_m =
            self.filter
                .update(measurement.distance_m, own_speed_mps, dt_s)?;
        let command = self
            .speed
            .update(distance_filtered_m, measurement.bearing_deg)?;
        Ok(FrameReport {
            width,
            height,
            detections,
            identified: measurement.identified,
            confidence_sum: measurement.confidence_sum,
            bearing_deg: measurement.bearing_deg,
            distance_m: measurement.distance_m,
            distance_filtered_m,
            command,
            measurement,
        })
    }

    /// A frame without a measurement (it could not be read or decoded): the temporal filter
    /// predicts from the lifebuoy's own speed over `dt_s` (Eq. 11, or the Kalman prediction),
    /// and the speed controller holds the last heading. Returns the predicted distance (`None`
    /// once the filter has dropped its track) and the command.
    pub fn predict(
        &mut self,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<(Option<f64>, SpeedCommand)> {
        let distance_filtered_m = self.filter.update(None, own_speed_mps, dt_s)?;
        let command = self.speed.update(distance_filtered_m, None)?;
        Ok((distance_filtered_m, command))
    }

    /// Forgets the temporal state (a new mission).
    pub fn reset(&mut self) -> Result<()> {
        self.filter = TemporalFilter::try_new(self.config.temporal)?;
        self.speed = SpeedController::try_new(self.config.speed)?;
        Ok(())
    }
}

//! Steering from detections, without a detector: the body parts grouped into persons, their
//! identification, bearing and distance (Eq. 4-10), person tracks with their temporal
//! filters (Eq. 11-12 or Kalman), the choice of the target and its speed level (§V.C). The
//! [`RescuePipeline`](crate::RescuePipeline) runs it after its detector; a replay
//! ([`crate::live::RescueLoop::replay`]) runs it alone on recorded detections.
//!
//! Per frame: [`FrameRanger::locate_persons`] → [`PersonTracker::update`] →
//! [`TargetSelector::choose`] → [`SpeedController::update`] with the target's filtered
//! distance and measured bearing. With one person in the water this is exactly the paper's
//! single-person loop (the defaults confirm a track at once; tested).

use lifebuoy_ranging::{
    Camera, FrameMeasurement, FramePersons, FrameRanger, PartObservation, PersonTracker,
    RangingConfig, SpeedCommand, SpeedController, TargetSelector,
};

use crate::error::Result;
use crate::pipeline::{Detection, FrameReport, PersonReport, PipelineConfig};

/// The stateful part of the per-frame loop after detection (see the [module docs](self)).
#[derive(Debug)]
pub struct Steering {
    config: PipelineConfig,
    ranger: Option<FrameRanger>,
    tracker: PersonTracker,
    selector: TargetSelector,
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
            tracker: PersonTracker::try_new(config.tracking, config.temporal)?,
            selector: TargetSelector::try_new(config.target)?,
            speed: SpeedController::try_new(config.speed)?,
        })
    }

    /// The person tracks.
    pub fn tracker(&self) -> &PersonTracker {
        &self.tracker
    }

    /// The current target's track ID.
    pub fn target(&self) -> Option<u64> {
        self.selector.current()
    }

    /// The settings.
    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// Identification, bearing and distance (Eq. 4-10) of all the body parts of a `width x
    /// height` frame fused into one person, as the paper does; no state changes besides
    /// caching the ranger for this resolution.
    pub fn locate(
        &mut self,
        width: u32,
        height: u32,
        detections: &[Detection],
    ) -> Result<FrameMeasurement> {
        let observations = observations(detections);
        Ok(self.ranger(width, height)?.locate(&observations)?)
    }

    /// The same per person: the body parts grouped, then Eq. 4-10 inside each group.
    pub fn locate_persons(
        &mut self,
        width: u32,
        height: u32,
        detections: &[Detection],
    ) -> Result<FramePersons> {
        let observations = observations(detections);
        Ok(self.ranger(width, height)?.locate_persons(&observations)?)
    }

    /// The ranger for frames of `width x height`, built on the first frame of that size.
    fn ranger(&mut self, width: u32, height: u32) -> Result<&FrameRanger> {
        let fits = self.ranger.as_ref().is_some_and(|r| {
            let c = r.config().camera;
            (c.width_px, c.height_px) == (width, height)
        });
        Ok(match self.ranger.take() {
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
        })
    }

    /// One frame's detections: locate the persons, update their tracks with the lifebuoy's
    /// own speed `own_speed_mps` over the `dt_s` seconds since the last frame, choose the
    /// target and derive the command.
    pub fn steer(
        &mut self,
        width: u32,
        height: u32,
        detections: Vec<Detection>,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<FrameReport> {
        let measurement = self.locate_persons(width, height, &detections)?;
        let ids = self
            .tracker
            .update(&measurement.persons, own_speed_mps, dt_s)?;
        let target = self.selector.choose(self.tracker.tracks());
        let target_track = target.and_then(|id| self.tracker.track(id));
        let seen = target_track
            .and_then(|t| t.person())
            .and_then(|i| measurement.persons.get(i));
        let distance_filtered_m = target_track.and_then(|t| t.distance_filtered_m());
        let bearing_deg = seen.and_then(|p| p.bearing_deg);
        let command = self.speed.update(distance_filtered_m, bearing_deg)?;
        let filtered = |id: Option<u64>| {
            id.and_then(|id| self.tracker.track(id))
                .and_then(|t| t.distance_filtered_m())
        };
        let mut persons: Vec<PersonReport> = measurement
            .persons
            .iter()
            .zip(&ids)
            .map(|(p, &id)| PersonReport {
                id,
                identified: p.identified,
                confidence_sum: p.confidence_sum,
                bearing_deg: p.bearing_deg,
                distance_m: p.distance_m,
                distance_filtered_m: filtered(id),
                parts: p.parts.clone(),
            })
            .collect();
        persons.extend(self.unseen_persons());
        Ok(FrameReport {
            width,
            height,
            detections,
            identified: seen.is_some_and(|p| p.identified),
            confidence_sum: seen.map_or(0.0, |p| p.confidence_sum),
            bearing_deg,
            distance_m: seen.and_then(|p| p.distance_m),
            distance_filtered_m,
            command,
            persons,
            target,
            measurement,
        })
    }

    /// The confirmed tracks that no person of the last update was matched with, as persons
    /// with only `id` and `distance_filtered_m` (all of them after a [`predict`](Self::predict)).
    pub fn unseen_persons(&self) -> impl Iterator<Item = PersonReport> + '_ {
        self.tracker
            .tracks()
            .iter()
            .filter(|t| t.confirmed() && t.person().is_none())
            .map(|t| PersonReport {
                id: Some(t.id()),
                distance_filtered_m: t.distance_filtered_m(),
                ..PersonReport::default()
            })
    }

    /// A frame without a measurement (it could not be read or decoded): every track
    /// predicts from the lifebuoy's own speed over `dt_s` (Eq. 11, or the Kalman
    /// prediction), and the command holds the course (heading `None`). Returns the target's
    /// predicted distance (`None` once its filter has dropped its track, or without a
    /// target) and the command.
    pub fn predict(
        &mut self,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> Result<(Option<f64>, SpeedCommand)> {
        self.tracker.update(&[], own_speed_mps, dt_s)?;
        let target = self.selector.choose(self.tracker.tracks());
        let distance_filtered_m = target
            .and_then(|id| self.tracker.track(id))
            .and_then(|t| t.distance_filtered_m());
        let command = self.speed.update(distance_filtered_m, None)?;
        Ok((distance_filtered_m, command))
    }

    /// Forgets the temporal state (a new mission).
    pub fn reset(&mut self) -> Result<()> {
        self.tracker.reset();
        self.selector.reset();
        self.speed = SpeedController::try_new(self.config.speed)?;
        Ok(())
    }
}

/// The ranging's view of the detections (confidences clamped into [0, 1]).
fn observations(detections: &[Detection]) -> Vec<PartObservation<'_>> {
    detections
        .iter()
        .map(|d| PartObservation {
            class_name: &d.class_name,
            bbox: d.bbox.into(),
            confidence: f64::from(d.confidence).clamp(0.0, 1.0),
        })
        .collect()
}

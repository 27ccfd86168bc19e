//! The live rescue loop: frames in (from any [`FrameSource`]), one [`FrameRecord`] out per
//! frame, and nothing that stops it short of the end of the source.
//!
//! - **Faults are records.** A frame that cannot be read or decoded, or that the pipeline
//!   rejects, gives a record with `error` set; the temporal filter advances by prediction
//!   from the lifebuoy's own speed ([`RescuePipeline::predict`]) and the loop goes on.
//! - **Time comes from the frames.** The filter's `dt` is the difference of frame timestamps
//!   (a repeated or backward timestamp counts as [`MIN_DT_S`]).
//! - **Lost target, safe command.** Once a person has been identified, a gap of more than
//!   [`LiveConfig::lost_after_s`] without an identification marks the records `lost` and
//!   replaces the command by the *safe command*: level `search`, speed
//!   [`LiveConfig::lost_speed_mps`] (default 1 m/s, the coast speed), heading `null`, meaning
//!   *hold the current course*. Why this one (the paper is silent): stopping loses steerage and
//!   lets wind and current carry the lifebuoy off; turning towards a guess could steer away
//!   from the person; the lifebuoy was last steering towards them, so holding that course
//!   slowly keeps it closing on the last known position, at a speed at which hitting the
//!   person does no harm, while the camera keeps looking. It recovers on the next
//!   identification. A **stall** (no frame for [`LiveConfig::stall_after_s`], live sources
//!   only) gives a record with the safe command and `error` starting with `stall`.
//! - **Real time.** [`run`] with `realtime` reads the source on its own thread and always
//!   processes the newest frame, counting the ones it had to drop.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use lifebuoy_ranging::{SpeedCommand, SpeedLevel};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::pipeline::{
    Detection, FrameReport, PersonReport, PipelineConfig, RescuePipeline, level_name,
};
use crate::source::{Frame, FrameFault, FrameSource, SourceError};
use crate::steering::Steering;

/// The version of the [`FrameRecord`] JSON Lines schema (its `schema` key).
pub const JSONL_SCHEMA_VERSION: u32 = 2;

/// The smallest time step fed to the filter, s, for repeated or backward timestamps.
pub const MIN_DT_S: f64 = 1e-3;

/// Settings of the live loop (the `[live]` table of the pipeline configuration).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiveConfig {
    /// A target not identified for longer than this, s, is lost (default 2).
    pub lost_after_s: f64,
    /// No frame from a live source for this long, s, is a stall (default 1).
    pub stall_after_s: f64,
    /// The safe command's speed, m/s (default 1, the coast speed).
    pub lost_speed_mps: f64,
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            lost_after_s: 2.0,
            stall_after_s: 1.0,
            lost_speed_mps: 1.0,
        }
    }
}

impl LiveConfig {
    /// Checks that both times are finite and positive and the speed finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        for (key, v) in [
            ("live.lost_after_s", self.lost_after_s),
            ("live.stall_after_s", self.stall_after_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Config(format!("{key}: {v} must be a positive time")));
            }
        }
        let s = self.lost_speed_mps;
        if !(s.is_finite() && s >= 0.0) {
            return Err(Error::Config(format!(
                "live.lost_speed_mps: {s} must be a speed >= 0"
            )));
        }
        Ok(())
    }

    /// The safe command (see the [module documentation](self)).
    pub fn safe_command(&self) -> SpeedCommand {
        SpeedCommand {
            level: SpeedLevel::Search,
            speed_mps: self.lost_speed_mps,
            heading_deg: None,
        }
    }
}

/// One line of the rescue loop's JSON Lines output (schema version [`JSONL_SCHEMA_VERSION`]);
/// see the README for each key.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FrameRecord {
    /// [`JSONL_SCHEMA_VERSION`].
    pub schema: u32,
    /// Frame index in the source, from 0.
    pub frame: u64,
    /// File name or stream label.
    pub source: String,
    /// Frame timestamp, s.
    pub t_s: f64,
    /// The lifebuoy's own speed used for this frame, m/s.
    pub own_speed_mps: f64,
    /// Frame size, px (0 when the frame could not be read).
    pub width: u32,
    /// Frame height, px (0 when the frame could not be read).
    pub height: u32,
    /// Detections after NMS.
    pub detections: Vec<Detection>,
    /// The persons: this frame's groups of body parts with their track IDs, then the
    /// confirmed tracks not seen in this frame (schema 2).
    pub persons: Vec<PersonReport>,
    /// The target's track ID (schema 2).
    pub target: Option<u64>,
    /// Eq. 4 for the target in this frame.
    pub identified: bool,
    /// Eq. 4's sum of the target's body-part confidences in this frame.
    pub confidence_sum: f64,
    /// Eq. 6 for the target, degrees, negative = left.
    pub bearing_deg: Option<f64>,
    /// Eq. 10 for the target, m.
    pub distance_m: Option<f64>,
    /// The target's distance after its temporal filter, m.
    pub distance_filtered_m: Option<f64>,
    /// `full`, `cruise`, `coast` or `search`.
    pub level: String,
    /// Commanded speed, m/s.
    pub speed_mps: f64,
    /// Relative heading to steer to, degrees, negative = left; `null` = hold the course.
    pub heading_deg: Option<f64>,
    /// The target was seen and has not been identified for `live.lost_after_s`.
    pub lost: bool,
    /// Why this frame gave no measurement (`null` when it was processed).
    pub error: Option<String>,
    /// Frame arrival to record written, ms (`null` where not measured).
    pub latency_ms: Option<f64>,
}

impl FrameRecord {
    fn new(index: u64, label: &str, t_s: f64, own_speed_mps: f64) -> Self {
        Self {
            schema: JSONL_SCHEMA_VERSION,
            frame: index,
            source: label.to_string(),
            t_s,
            own_speed_mps,
            ..Self::default()
        }
    }

    fn set_command(&mut self, command: &SpeedCommand) {
        self.level = level_name(command.level).to_string();
        self.speed_mps = command.speed_mps;
        self.heading_deg = command.heading_deg;
    }

    fn set_report(&mut self, r: FrameReport) {
        self.width = r.width;
        self.height = r.height;
        self.identified = r.identified;
        self.confidence_sum = r.confidence_sum;
        self.bearing_deg = r.bearing_deg;
        self.distance_m = r.distance_m;
        self.distance_filtered_m = r.distance_filtered_m;
        self.set_command(&r.command);
        self.detections = r.detections;
        self.persons = r.persons;
        self.target = r.target;
    }
}

/// One line of a replay input: a [`FrameRecord`] of an earlier run, or a hand-written object
/// with at least `t_s`, `width`, `height` and `detections` (`own_speed_mps` defaults to 0,
/// `frame` to the line's index, `source` to `replay`). Other keys are ignored.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ReplayFrame {
    /// Frame index.
    pub frame: Option<u64>,
    /// File name or stream label.
    pub source: Option<String>,
    /// Timestamp, s.
    pub t_s: f64,
    /// Frame size the boxes refer to, px.
    pub width: u32,
    /// Frame height, px.
    pub height: u32,
    /// The lifebuoy's own speed, m/s.
    #[serde(default)]
    pub own_speed_mps: f64,
    /// Detections after NMS.
    #[serde(default)]
    pub detections: Vec<Detection>,
    /// The recorded fault, if the frame had one.
    #[serde(default)]
    pub error: Option<String>,
}

/// Counts and latencies of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoopStats {
    /// Frames processed without error.
    pub processed: u64,
    /// Frames reported with an error.
    pub failed: u64,
    /// Frames a real-time run skipped because a newer one had arrived.
    pub dropped: u64,
    /// Stall records.
    pub stalls: u64,
    /// Frames in which a person was identified.
    pub identified: u64,
    /// Records in which the target was lost.
    pub lost: u64,
    /// Per record, arrival to written, ms.
    pub latencies_ms: Vec<f64>,
}

impl LoopStats {
    /// The `p`-th percentile (0-100, nearest rank) of the latencies, ms.
    pub fn latency_percentile_ms(&self, p: f64) -> Option<f64> {
        let mut sorted = self.latencies_ms.clone();
        sorted.sort_by(f64::total_cmp);
        let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
        sorted.get(rank.clamp(1, sorted.len().max(1)) - 1).copied()
    }

    /// One line: frames processed, failed, dropped, and latency p50/p99.
    pub fn summary(&self) -> String {
        let ms = |p| {
            self.latency_percentile_ms(p)
                .map_or("-".into(), |v| format!("{v:.1} ms"))
        };
        format!(
            "{} frames processed, {} failed, {} dropped, {} stalls; person identified in {}, \
             target lost in {}; latency p50 {}, p99 {}",
            self.processed,
            self.failed,
            self.dropped,
            self.stalls,
            self.identified,
            self.lost,
            ms(50.0),
            ms(99.0)
        )
    }
}

/// What turns a frame into a report: the whole pipeline, or (replaying recorded detections)
/// only its stages after detection.
#[derive(Debug)]
enum Stages {
    Detect(Box<RescuePipeline>),
    Replay(Box<Steering>),
}

/// The stateful loop around a [`RescuePipeline`] (see the [module documentation](self)).
#[derive(Debug)]
pub struct RescueLoop {
    stages: Stages,
    config: LiveConfig,
    last_t_s: Option<f64>,
    last_identified_t_s: Option<f64>,
    next_index: u64,
    stats: LoopStats,
}

impl RescueLoop {
    /// A loop with the pipeline's own `live` settings.
    pub fn new(pipeline: RescuePipeline) -> Self {
        let config = pipeline.config().live;
        Self::with_stages(Stages::Detect(Box::new(pipeline)), config)
    }

    /// A loop without a detector, for [`RescueLoop::step_detections`]: replaying a recorded
    /// run (its JSON Lines) through identification, ranging, filtering and command.
    pub fn replay(config: &PipelineConfig) -> Result<Self> {
        Ok(Self::with_stages(
            Stages::Replay(Box::new(Steering::new(config)?)),
            config.live,
        ))
    }

    fn with_stages(stages: Stages, config: LiveConfig) -> Self {
        Self {
            stages,
            config,
            last_t_s: None,
            last_identified_t_s: None,
            next_index: 0,
            stats: LoopStats::default(),
        }
    }

    /// The pipeline (`None` for a replay).
    pub fn pipeline(&self) -> Option<&RescuePipeline> {
        match &self.stages {
            Stages::Detect(p) => Some(p),
            Stages::Replay(_) => None,
        }
    }

    fn steering(&mut self) -> &mut Steering {
        match &mut self.stages {
            Stages::Detect(p) => p.steering_mut(),
            Stages::Replay(s) => s,
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    fn dt_s(&mut self, t_s: f64) -> f64 {
        let dt = self.last_t_s.map_or(MIN_DT_S, |last| t_s - last);
        self.last_t_s = Some(self.last_t_s.map_or(t_s, |last| last.max(t_s)));
        if dt.is_finite() && dt >= MIN_DT_S {
            dt
        } else {
            MIN_DT_S
        }
    }

    /// One frame (or one frame's fault), with the lifebuoy's own speed: always a record.
    pub fn step(&mut self, item: Result<Frame, FrameFault>, own_speed_mps: f64) -> FrameRecord {
        let (index, t_s, label) = match &item {
            Ok(f) => (f.index, f.t_s, f.label.clone()),
            Err(f) => (f.index, f.t_s, f.label.clone()),
        };
        self.next_index = index + 1;
        let dt_s = self.dt_s(t_s);
        let mut record = FrameRecord::new(index, &label, t_s, own_speed_mps);
        let processed = match item {
            Ok(frame) => {
                let (width, height) = (frame.image.width(), frame.image.height());
                (record.width, record.height) = (width, height);
                let result = match &mut self.stages {
                    Stages::Detect(p) => p.process(&frame.image, own_speed_mps, dt_s),
                    Stages::Replay(_) => Err(Error::Config(
                        "a replay has no detector to run on an image".into(),
                    )),
                };
                result.map_err(|e| crate::source::one_line(&e.to_string()))
            }
            Err(fault) => Err(fault.message),
        };
        self.record_outcome(record, processed, own_speed_mps, dt_s)
    }

    /// One frame given by its detections (a replay, or a detector of your own): `width x
    /// height` is the frame size the boxes refer to. Always a record.
    pub fn step_detections(
        &mut self,
        index: u64,
        label: &str,
        t_s: f64,
        (width, height): (u32, u32),
        detections: Vec<Detection>,
        own_speed_mps: f64,
    ) -> FrameRecord {
        self.next_index = index + 1;
        let dt_s = self.dt_s(t_s);
        let mut record = FrameRecord::new(index, label, t_s, own_speed_mps);
        (record.width, record.height) = (width, height);
        let processed = self
            .steering()
            .steer(width, height, detections, own_speed_mps, dt_s)
            .map_err(|e| crate::source::one_line(&e.to_string()));
        self.record_outcome(record, processed, own_speed_mps, dt_s)
    }

    /// One line of a recorded run (see [`ReplayFrame`]); `line_index` counts from 0. A
    /// recorded fault is replayed as a fault, a recorded stall as a stall, and a line that is
    /// not a valid object becomes a fault record naming the line: always a record.
    pub fn replay_line(&mut self, line_index: u64, line: &str) -> FrameRecord {
        let input: ReplayFrame = match serde_json::from_str(line) {
            Ok(input) => input,
            Err(e) => {
                let t_s = self.last_t_s.unwrap_or(0.0);
                return self.step(
                    Err(FrameFault {
                        index: line_index,
                        t_s,
                        label: "replay".into(),
                        message: format!("line {}: {e}", line_index + 1),
                    }),
                    0.0,
                );
            }
        };
        let index = input.frame.unwrap_or(line_index);
        let label = input.source.unwrap_or_else(|| "replay".into());
        match input.error {
            Some(error) if error.starts_with("stall") => {
                let stalled = self.last_t_s.map_or(0.0, |t| input.t_s - t);
                self.stall(input.t_s, stalled, &label, input.own_speed_mps)
            }
            Some(message) if input.detections.is_empty() => self.step(
                Err(FrameFault {
                    index,
                    t_s: input.t_s,
                    label,
                    message,
                }),
                input.own_speed_mps,
            ),
            _ => self.step_detections(
                index,
                &label,
                input.t_s,
                (input.width, input.height),
                input.detections,
                input.own_speed_mps,
            ),
        }
    }

    fn record_outcome(
        &mut self,
        mut record: FrameRecord,
        processed: std::result::Result<FrameReport, String>,
        own_speed_mps: f64,
        dt_s: f64,
    ) -> FrameRecord {
        match processed {
            Ok(report) => {
                self.stats.processed += 1;
                record.set_report(report);
            }
            Err(message) => {
                self.stats.failed += 1;
                self.predict_into(&mut record, own_speed_mps, dt_s);
                record.error = Some(message);
            }
        }
        self.finish(record)
    }

    /// No frame has come for `stalled_s` seconds (at least [`LiveConfig::stall_after_s`]):
    /// a record with the safe command, `error` starting with `stall`. `t_s` is the time it
    /// is issued, on the frames' clock.
    pub fn stall(
        &mut self,
        t_s: f64,
        stalled_s: f64,
        label: &str,
        own_speed_mps: f64,
    ) -> FrameRecord {
        self.stats.stalls += 1;
        let dt_s = self.dt_s(t_s);
        let mut record = FrameRecord::new(self.next_index, label, t_s, own_speed_mps);
        self.predict_into(&mut record, own_speed_mps, dt_s);
        record.set_command(&self.config.safe_command());
        record.error = Some(format!("stall: no frame for {stalled_s:.2} s"));
        self.finish(record)
    }

    fn predict_into(&mut self, record: &mut FrameRecord, own_speed_mps: f64, dt_s: f64) {
        match self.steering().predict(own_speed_mps, dt_s) {
            Ok((distance, command)) => {
                record.distance_filtered_m = distance;
                record.set_command(&command);
                record.target = self.steering().target();
                record.persons = self.steering().unseen_persons().collect();
            }
            Err(_) => record.set_command(&self.config.safe_command()),
        }
    }

    /// Identification bookkeeping and the lost-target override.
    fn finish(&mut self, mut record: FrameRecord) -> FrameRecord {
        if record.identified {
            self.stats.identified += 1;
            self.last_identified_t_s = Some(record.t_s);
        }
        record.lost = self
            .last_identified_t_s
            .is_some_and(|seen| record.t_s - seen > self.config.lost_after_s);
        if record.lost {
            self.stats.lost += 1;
            record.set_command(&self.config.safe_command());
        }
        record
    }
}

/// Why [`run`] stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The source failed (ffmpeg exited with an error, a read error).
    #[error("source: {0}")]
    Source(#[from] SourceError),
    /// A record could not be written.
    #[error("writing a record: {0}")]
    Sink(#[from] std::io::Error),
}

/// When an item arrived (a fault: now) and its label, for the latency and the speed lookup.
fn arrival_and_label(item: &std::result::Result<Frame, FrameFault>) -> (Instant, String, f64) {
    match item {
        Ok(f) => (f.arrived, f.label.clone(), f.t_s),
        Err(f) => (Instant::now(), f.label.clone(), f.t_s),
    }
}

/// The newest frame from a capture thread, and how many it overwrote.
#[derive(Default)]
struct Latest {
    item: Option<Result<Frame, FrameFault>>,
    dropped: u64,
    ended: Option<std::result::Result<(), SourceError>>,
}

/// Runs `rescue` over `source` until it ends or `stop` is set (Ctrl-C), handing every record
/// to `sink` as it completes (with its latency). `own_speed` gives the lifebuoy's speed for a
/// frame from its label and timestamp. With `realtime` the source is read on its own thread
/// and the newest frame is processed (older ones dropped and counted); a live source without
/// a frame for `live.stall_after_s` gives stall records. Without it every frame is processed
/// in order.
///
/// # Errors
/// The source failing ([`RunError::Source`]) or the sink ([`RunError::Sink`]); every record
/// until then has been handed to `sink`.
pub fn run(
    mut source: Box<dyn FrameSource>,
    rescue: &mut RescueLoop,
    realtime: bool,
    own_speed: &mut dyn FnMut(&str, f64) -> f64,
    sink: &mut dyn FnMut(&FrameRecord) -> std::io::Result<()>,
    stop: &AtomicBool,
) -> std::result::Result<(), RunError> {
    let mut emit = |rescue: &mut RescueLoop, mut record: FrameRecord, arrived: Instant| {
        let ms = arrived.elapsed().as_secs_f64() * 1e3;
        record.latency_ms = Some(ms);
        rescue.stats.latencies_ms.push(ms);
        sink(&record)
    };
    if !realtime {
        while !stop.load(Ordering::Relaxed) {
            let Some(item) = source.next_frame() else {
                break;
            };
            let (arrived, label, t_s) = arrival_and_label(&item);
            let record = rescue.step(item, own_speed(&label, t_s));
            emit(rescue, record, arrived)?;
        }
        return Ok(source.finish()?);
    }
    let live = source.is_live();
    let shared = Arc::new((Mutex::new(Latest::default()), Condvar::new()));
    let producer = Arc::clone(&shared);
    let stop_capture = Arc::new(AtomicBool::new(false));
    let capture_stop = Arc::clone(&stop_capture);
    std::thread::spawn(move || {
        let (slot, ready) = &*producer;
        let ended = loop {
            if capture_stop.load(Ordering::Relaxed) {
                break Ok(());
            }
            let Some(item) = source.next_frame() else {
                break source.finish();
            };
            let Ok(mut latest) = slot.lock() else { return };
            if latest.item.replace(item).is_some() {
                latest.dropped += 1;
            }
            ready.notify_one();
        };
        if let Ok(mut latest) = slot.lock() {
            latest.ended = Some(ended);
        }
        ready.notify_one();
    });
    let (slot, ready) = &*shared;
    let stall_after = Duration::from_secs_f64(rescue.config.stall_after_s);
    let clock = Instant::now();
    let mut last_frame_at = Instant::now();
    let mut last_frame_t_s: Option<f64> = None;
    let mut label = String::new();
    let result = loop {
        if stop.load(Ordering::Relaxed) {
            break Ok(());
        }
        let Ok(guard) = slot.lock() else {
            break Ok(());
        };
        let (mut latest, timeout) = match ready.wait_timeout_while(guard, stall_after, |l| {
            l.item.is_none() && l.ended.is_none()
        }) {
            Ok(r) => r,
            Err(_) => break Ok(()),
        };
        rescue.stats.dropped += std::mem::take(&mut latest.dropped);
        if let Some(item) = latest.item.take() {
            drop(latest);
            last_frame_at = Instant::now();
            let (arrived, t_s);
            (arrived, label, t_s) = arrival_and_label(&item);
            let record = rescue.step(item, own_speed(&label, t_s));
            last_frame_t_s = Some(record.t_s);
            if let Err(e) = emit(rescue, record, arrived) {
                break Err(e.into());
            }
        } else if let Some(ended) = latest.ended.take() {
            break ended.map_err(RunError::from);
        } else if timeout.timed_out() && live {
            drop(latest);
            // The stall is issued on the frames' clock: the last timestamp plus the wait.
            let stalled = last_frame_at.elapsed().as_secs_f64();
            let t_s = last_frame_t_s.map_or(clock.elapsed().as_secs_f64(), |t| t + stalled);
            let record = rescue.stall(t_s, stalled, &label, own_speed(&label, t_s));
            if let Err(e) = emit(rescue, record, Instant::now()) {
                break Err(e.into());
            }
        }
    };
    stop_capture.store(true, Ordering::Relaxed);
    result
}

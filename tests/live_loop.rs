//! The live loop on the shared model: faults become records, dt follows the timestamps, a lost
//! target gets the safe command and recovers, a slow detector drops frames, a silent live
//! source stalls.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

use lifebuoy_test_support as support;

use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use lifebuoy::live::run;
use lifebuoy::{
    Frame, FrameFault, FrameRecord, FrameSource, LiveConfig, PipelineConfig, RescueLoop,
    RescuePipeline, SourceError, cpu_device, decode_image_file,
};

fn rescue_loop(live: LiveConfig) -> RescueLoop {
    let (_, cfg, weights, names) = support::shared_models().remove(0);
    let config = PipelineConfig {
        live,
        ..PipelineConfig::default()
    };
    RescueLoop::new(
        RescuePipeline::from_files(cfg, weights, Some(&names), config, &cpu_device()).unwrap(),
    )
}

fn image(name: &str) -> image::DynamicImage {
    decode_image_file(support::shared(name), &Default::default()).unwrap()
}

fn frame(index: u64, t_s: f64, image: &image::DynamicImage) -> Result<Frame, FrameFault> {
    Ok(Frame {
        index,
        t_s,
        label: format!("f{index}"),
        arrived: Instant::now(),
        image: image.clone(),
    })
}

fn fault(index: u64, t_s: f64) -> Result<Frame, FrameFault> {
    Err(FrameFault {
        index,
        t_s,
        label: format!("f{index}"),
        message: "corrupt".into(),
    })
}

#[test]
fn faults_predict_from_the_timestamps_then_the_lost_target_gets_the_safe_command() {
    let live = LiveConfig::default();
    let mut rescue = rescue_loop(live);
    let person = image("images/person.png");
    let speed = 2.0;
    let first = rescue.step(frame(0, 0.0, &person), speed);
    assert!(
        first.identified && first.error.is_none() && !first.lost,
        "{first:?}"
    );
    let d0 = first.distance_filtered_m.unwrap();
    // A fault 0.5 s later: Eq. 11 prediction only, D - v dt, and the course is held (a
    // relative heading repeated would turn the lifebuoy again).
    let r = rescue.step(fault(1, 0.5), speed);
    assert_eq!(r.error.as_deref(), Some("corrupt"));
    assert!(!r.identified && !r.lost);
    let predicted = r.distance_filtered_m.unwrap();
    assert!(
        (predicted - (d0 - speed * 0.5)).abs() < 1e-9,
        "{d0} -> {predicted}"
    );
    assert!(first.heading_deg.is_some());
    assert_eq!(r.heading_deg, None);
    // The gap between timestamps is the filter's dt: 1.0 s more.
    let r = rescue.step(fault(2, 1.5), speed);
    assert!((r.distance_filtered_m.unwrap() - (d0 - speed * 1.5)).abs() < 1e-9);
    assert!(!r.lost);
    // More than lost_after_s (2 s) since the last identification: lost, safe command.
    let r = rescue.step(fault(3, 2.5), speed);
    assert!(r.lost, "{r:?}");
    let safe = live.safe_command();
    assert_eq!(
        (r.level.as_str(), r.speed_mps, r.heading_deg),
        ("search", safe.speed_mps, None)
    );
    // A frame without a person keeps it lost; seeing the person again recovers.
    let r = rescue.step(frame(4, 3.0, &image("images/eagle.png")), speed);
    assert!(r.lost && r.error.is_none() && !r.identified);
    let r = rescue.step(frame(5, 3.2, &person), speed);
    assert!(r.identified && !r.lost && r.heading_deg.is_some(), "{r:?}");
    assert_ne!(r.level, "search");
    let stats = rescue.stats();
    assert_eq!((stats.processed, stats.failed, stats.identified), (3, 3, 2));
    assert_eq!(stats.lost, 2);
}

#[test]
fn repeated_and_backward_timestamps_do_not_break_the_filter() {
    let mut rescue = rescue_loop(LiveConfig::default());
    let person = image("images/person.png");
    for (i, t) in [0.0, 0.0, -1.0, f64::NAN, 0.1].into_iter().enumerate() {
        let r = rescue.step(frame(i as u64, t, &person), 1.0);
        assert!(r.error.is_none() && r.identified, "t = {t}: {r:?}");
    }
}

/// A synthetic live source: `frames` copies of an image, `gap` apart, then the end.
struct Paced {
    image: image::DynamicImage,
    frames: u64,
    gap: Duration,
    sent: u64,
    started: Instant,
}

impl FrameSource for Paced {
    fn next_frame(&mut self) -> Option<Result<Frame, FrameFault>> {
        if self.sent == self.frames {
            return None;
        }
        if self.sent > 0 {
            std::thread::sleep(self.gap);
        }
        self.sent += 1;
        Some(frame(
            self.sent - 1,
            self.started.elapsed().as_secs_f64(),
            &self.image,
        ))
    }
    fn finish(&mut self) -> Result<(), SourceError> {
        Ok(())
    }
    fn is_live(&self) -> bool {
        true
    }
}

fn run_paced(rescue: &mut RescueLoop, frames: u64, gap: Duration) -> Vec<FrameRecord> {
    let source = Paced {
        image: image("images/person.png"),
        frames,
        gap,
        sent: 0,
        started: Instant::now(),
    };
    let mut records = Vec::new();
    let stop = AtomicBool::new(false);
    run(
        Box::new(source),
        rescue,
        true,
        &mut |_, _| 1.0,
        &mut |r| {
            records.push(r.clone());
            Ok(())
        },
        &stop,
    )
    .unwrap();
    records
}

#[test]
fn a_source_faster_than_inference_drops_the_older_frames() {
    let mut rescue = rescue_loop(LiveConfig::default());
    // 40 frames 1 ms apart; one forward pass takes several ms.
    let records = run_paced(&mut rescue, 40, Duration::from_millis(1));
    let stats = rescue.stats().clone();
    assert!(stats.dropped > 0, "{stats:?}");
    assert_eq!(stats.processed + stats.dropped, 40, "{stats:?}");
    assert_eq!(records.len() as u64, stats.processed);
    // The last frame is never dropped, and the frames come newest-first in order.
    assert_eq!(records.last().unwrap().frame, 39);
    assert!(records.windows(2).all(|w| w[0].frame < w[1].frame));
    assert!(records.iter().all(|r| r.latency_ms.is_some()));
    assert!(
        stats.latency_percentile_ms(99.0).unwrap() >= stats.latency_percentile_ms(50.0).unwrap()
    );
    assert!(
        stats
            .summary()
            .contains(&format!("{} dropped", stats.dropped))
    );
}

#[test]
fn a_silent_live_source_stalls_with_the_safe_command_and_recovers() {
    let live = LiveConfig {
        stall_after_s: 0.2,
        ..LiveConfig::default()
    };
    let mut rescue = rescue_loop(live);
    // How long one frame takes here (much longer under qemu than natively), so that the
    // silence between the two frames is long enough for at least two stalls.
    let started = Instant::now();
    rescue_loop(live).step(frame(0, 0.0, &image("images/person.png")), 1.0);
    let step_s = started.elapsed().as_secs_f64();
    let gap_s = (3.0 * step_s + 0.6).max(0.9);
    let records = run_paced(&mut rescue, 2, Duration::from_secs_f64(gap_s));
    let stalls: Vec<&FrameRecord> = records
        .iter()
        .filter(|r| r.error.as_deref().is_some_and(|e| e.starts_with("stall")))
        .collect();
    let most = (gap_s / live.stall_after_s).ceil() as usize + 1;
    assert!(
        (2..=most).contains(&stalls.len()),
        "{} stalls in a {gap_s:.2} s gap: {records:#?}",
        stalls.len()
    );
    for s in &stalls {
        assert_eq!((s.level.as_str(), s.heading_deg), ("search", None));
        assert_eq!(s.speed_mps, live.lost_speed_mps);
    }
    assert!(stalls.windows(2).all(|w| w[0].t_s < w[1].t_s));
    let last = records.last().unwrap();
    assert!(
        last.error.is_none() && last.identified && last.frame == 1,
        "{last:?}"
    );
    assert_eq!(rescue.stats().stalls as usize, stalls.len());
}

//! Runs the lifebuoy's detection-ranging-command loop on a folder of frames, a video file, a
//! camera, a stream URL or raw frames on standard input, writing one record per frame.
//!
//! ```sh
//! # a folder (file-name order, timestamps from --fps), a video (its own timestamps):
//! cargo run --release --example rescue -- --cfg C --weights W --names N FRAMES_DIR
//! cargo run --release --example rescue -- --cfg C --weights W --jsonl run.jsonl mission.mkv
//! # a camera or stream, in real time (newest frame first, older ones dropped):
//! cargo run --release --example rescue -- --cfg C --weights W --jsonl - /dev/video0
//! # raw frames, e.g. from a Raspberry Pi camera:
//! libcamera-vid -t 0 --codec yuv420 --width 640 --height 480 -o - |
//!     rescue --cfg C --weights W --raw yuv420p --size 640x480 --jsonl run.jsonl -
//! ```
//!
//! A frame that cannot be read is a record with `error` set, and the loop goes on; the exit
//! status is 0 at the end of the source (or on Ctrl-C, after the summary) and 1 when the
//! source fails (ffmpeg exits with an error). Videos, cameras and URLs need the `ffmpeg`
//! program. The lifebuoy's own speed is `--speed` m/s throughout, or from `--speed-log`: a
//! CSV `frame,own_speed_mps` (frame = file name or stream label; frames not listed keep the
//! last speed), or, with the header `t_s,own_speed_mps`, speeds over time as an autopilot
//! logs them (each frame takes the last entry at or before its timestamp). `--filter kalman` uses the Kalman filter instead of the paper's
//! Eq. 11-12 blend. `--jsonl` writes the records as JSON Lines (schema in the README).

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, ValueEnum};
use lifebuoy::autopilot::{MavlinkIds, MavlinkLink};
use lifebuoy::live::{RunError, run};
use lifebuoy::{
    FfmpegSource, FolderSource, FrameRecord, FrameSource, ImageLimits, KalmanConfig, NmsChoice,
    NmsMethodName, PipelineConfig, RawFormat, RawSource, RescueLoop, RescuePipeline, SourceError,
    TemporalConfig, cpu_device,
};

#[derive(Clone, Copy, ValueEnum)]
enum Filter {
    /// Eq. 11-12: blend the prediction from the own speed with the measurement.
    Blend,
    /// Kalman filter on range and range rate.
    Kalman,
    /// No temporal correction.
    None,
}

#[derive(Parser)]
#[command(
    about = "Run the lifebuoy's detection-ranging-command loop on frames, a video, \
                   a camera, a stream or raw frames on stdin"
)]
struct Args {
    /// Darknet .cfg file.
    #[arg(long, required_unless_present = "replay")]
    cfg: Option<PathBuf>,
    /// Darknet .weights file.
    #[arg(long, required_unless_present = "replay")]
    weights: Option<PathBuf>,
    /// Replay a recorded run (the --jsonl output of an earlier run, or hand-written lines with
    /// t_s, width, height, own_speed_mps, detections) without a model.
    #[arg(long, conflicts_with_all = ["cfg", "weights", "source"])]
    replay: Option<PathBuf>,
    /// Class names (.names).
    #[arg(long)]
    names: Option<PathBuf>,
    /// Pipeline settings, TOML or JSON (see cfg/pipeline.toml); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Detection threshold [default: the config's, else 0.25].
    #[arg(long)]
    thresh: Option<f32>,
    /// NMS: darknet|greedy|diou|soft-linear|soft-gaussian|weighted-diou [default: the
    /// config's, else weighted-diou, the paper's].
    #[arg(long)]
    nms: Option<NmsMethodName>,
    /// Frames per second of a folder of frames (videos and streams carry their own times).
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Constant own speed, m/s.
    #[arg(long, default_value_t = 0.0)]
    speed: f64,
    /// Own speed per frame, CSV `frame,own_speed_mps`, or over time, `t_s,own_speed_mps`.
    #[arg(long)]
    speed_log: Option<PathBuf>,
    /// Temporal filter [default: the config's, else blend].
    #[arg(long, value_enum)]
    filter: Option<Filter>,
    /// Camera horizontal field of view, degrees [default: the config's, else 120].
    #[arg(long)]
    fov: Option<f64>,
    /// Write one JSON object per frame to this file, or `-` for stdout (then the text table
    /// is not printed).
    #[arg(long)]
    jsonl: Option<String>,
    /// Also send each record as one UDP datagram to HOST:PORT.
    #[arg(long)]
    udp: Option<String>,
    /// Also send each command as MAVLink 2 over UDP to HOST:PORT (an autopilot, a router,
    /// or ArduPilot SITL): SET_POSITION_TARGET_LOCAL_NED plus a 1 Hz heartbeat.
    #[arg(long)]
    mavlink: Option<String>,
    /// SOURCE `-` is raw frames on stdin in this format: rgb24 or yuv420p.
    #[arg(long)]
    raw: Option<RawFormat>,
    /// Raw frame size, WxH.
    #[arg(long)]
    size: Option<String>,
    /// Read the source on its own thread and process the newest frame, dropping older ones
    /// (always on for cameras, URLs and stdin).
    #[arg(long)]
    realtime: bool,
    /// Process every frame of a live source in order, never dropping one (for a recorded raw
    /// stream piped in, where arrival times mean nothing).
    #[arg(long, conflicts_with = "realtime")]
    no_drop: bool,
    /// A folder of frames (png, jpg, jpeg), a video file, a camera (/dev/video0), a stream URL
    /// (rtsp://…), or `-` for raw frames on stdin.
    #[arg(required_unless_present = "replay")]
    source: Option<String>,
}

/// The `--speed-log`: speeds by frame label, or over time.
enum SpeedLog {
    ByFrame(HashMap<String, f64>),
    /// `(t_s, speed)`, ascending in time.
    ByTime(Vec<(f64, f64)>),
}

impl SpeedLog {
    /// The speed for a frame, if the log sets one.
    fn speed(&self, label: &str, t_s: f64) -> Option<f64> {
        match self {
            Self::ByFrame(speeds) => speeds.get(label).copied(),
            Self::ByTime(speeds) => {
                let after = speeds.partition_point(|&(t, _)| t <= t_s);
                after.checked_sub(1).map(|i| speeds[i].1)
            }
        }
    }
}

fn read_speed_log(path: &Path) -> Result<SpeedLog, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut by_frame = HashMap::new();
    let mut by_time: Option<Vec<(f64, f64)>> = None;
    let mut first = true;
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = |what: &str| format!("{}:{}: {what}", path.display(), i + 1);
        if std::mem::take(&mut first) {
            if line.replace(' ', "") == "t_s,own_speed_mps" {
                by_time = Some(Vec::new());
                continue;
            }
            if line.starts_with("frame") {
                continue;
            }
        }
        let (key, speed) = line
            .split_once(',')
            .ok_or_else(|| at("expected `frame,own_speed_mps` or `t_s,own_speed_mps`"))?;
        let speed: f64 = speed
            .trim()
            .parse()
            .ok()
            .filter(|s: &f64| s.is_finite())
            .ok_or_else(|| at(&format!("`{}` is not a speed", speed.trim())))?;
        match by_time.as_mut() {
            Some(entries) => {
                let t: f64 = key
                    .trim()
                    .parse()
                    .ok()
                    .filter(|t: &f64| t.is_finite())
                    .ok_or_else(|| at(&format!("`{}` is not a time in s", key.trim())))?;
                if entries.last().is_some_and(|&(last, _)| t < last) {
                    return Err(at("times must not decrease"));
                }
                entries.push((t, speed));
            }
            None => {
                by_frame.insert(key.trim().to_string(), speed);
            }
        }
    }
    Ok(match by_time {
        Some(entries) => SpeedLog::ByTime(entries),
        None => SpeedLog::ByFrame(by_frame),
    })
}

fn open_source(args: &Args, source: &str) -> Result<Box<dyn FrameSource>, String> {
    if source == "-" {
        let (Some(format), Some(size)) = (args.raw, args.size.as_deref()) else {
            return Err("SOURCE `-` needs --raw rgb24|yuv420p and --size WxH".into());
        };
        let (w, h) = size
            .split_once('x')
            .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
            .ok_or_else(|| format!("--size {size}: expected WxH, e.g. 640x480"))?;
        let source = RawSource::new(std::io::stdin(), format, w, h, "stdin");
        return Ok(Box::new(source.map_err(|e| e.to_string())?));
    }
    let path = Path::new(source);
    if path.is_dir() {
        let source = FolderSource::open(path, args.fps, ImageLimits::default());
        return Ok(Box::new(source.map_err(|e| e.to_string())?));
    }
    if !path.exists() && !source.contains("://") {
        return Err(format!("{source}: no such file, folder or device"));
    }
    Ok(Box::new(
        FfmpegSource::open(source).map_err(|e| e.to_string())?,
    ))
}

fn pipeline_config(args: &Args) -> Result<PipelineConfig, String> {
    let mut config = match &args.config {
        Some(path) => PipelineConfig::from_file(path).map_err(|e| e.to_string())?,
        None => PipelineConfig {
            nms: NmsChoice::Named(NmsMethodName::WeightedDiou),
            ..PipelineConfig::default()
        },
    };
    if let Some(thresh) = args.thresh {
        config.detect.thresh = thresh;
    }
    if let Some(nms) = args.nms {
        config.nms = NmsChoice::Named(nms);
    }
    if let Some(fov) = args.fov {
        config.ranging.camera.fov_deg = fov;
    }
    if let Some(filter) = args.filter {
        config.temporal = match filter {
            Filter::Blend => TemporalConfig::default(),
            Filter::Kalman => TemporalConfig::Kalman(KalmanConfig::default()),
            Filter::None => TemporalConfig::None,
        };
    }
    Ok(config)
}

/// The loop with the model, and the source; or, for --replay, the loop without a model.
fn rescue_loop(args: &Args) -> Result<(RescueLoop, Option<Box<dyn FrameSource>>), String> {
    let config = pipeline_config(args)?;
    if args.replay.is_some() {
        let rescue = RescueLoop::replay(&config).map_err(|e| e.to_string())?;
        return Ok((rescue, None));
    }
    let (Some(cfg), Some(weights), Some(source)) = (&args.cfg, &args.weights, &args.source) else {
        return Err("--cfg, --weights and SOURCE are needed unless --replay".into());
    };
    let pipeline =
        RescuePipeline::from_files(cfg, weights, args.names.as_deref(), config, &cpu_device())
            .map_err(|e| e.to_string())?;
    Ok((RescueLoop::new(pipeline), Some(open_source(args, source)?)))
}

/// Replays a recorded run, one record per line.
fn replay(
    path: &Path,
    rescue: &mut RescueLoop,
    sink: &mut dyn FnMut(&FrameRecord) -> std::io::Result<()>,
    stop: &AtomicBool,
) -> Result<(), RunError> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        RunError::Source(SourceError::Io {
            what: path.display().to_string(),
            source: e,
        })
    })?;
    let lines = text.lines().filter(|l| !l.trim().is_empty());
    for (i, line) in lines.enumerate() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        sink(&rescue.replay_line(i as u64, line))?;
    }
    Ok(())
}

/// One line of the text table.
fn table_row(r: &FrameRecord) -> String {
    let fmt = |v: Option<f64>, unit: &str| v.map_or("-".to_string(), |v| format!("{v:.2}{unit}"));
    let mut row = format!(
        "{:<30} {:<10} {:5.2} {:>9} {:>10} {:>10}  {} {:.1} m/s",
        // A folder's frames are named by their files, a stream's by label and index.
        if lifebuoy::source::is_image_file(Path::new(&r.source)) {
            r.source.clone()
        } else {
            format!(
                "{}#{}",
                r.source.chars().take(22).collect::<String>(),
                r.frame
            )
        },
        if r.identified { "yes" } else { "no" },
        r.confidence_sum,
        fmt(r.bearing_deg, "°"),
        fmt(r.distance_m, "m"),
        fmt(r.distance_filtered_m, "m"),
        r.level,
        r.speed_mps
    );
    let tracked = r.persons.iter().filter(|p| p.id.is_some()).count();
    if let Some(target) = r.target {
        row.push_str(&format!("  target #{target} of {tracked}"));
    }
    if r.lost {
        row.push_str("  LOST");
    }
    if let Some(e) = &r.error {
        row.push_str(&format!("  error: {e}"));
    }
    row
}

fn main() -> ExitCode {
    let args = Args::parse();
    let setup = || -> Result<_, String> {
        let speeds = match &args.speed_log {
            Some(p) => read_speed_log(p)?,
            None => SpeedLog::ByFrame(HashMap::new()),
        };
        let jsonl: Option<Box<dyn Write>> = match args.jsonl.as_deref() {
            None => None,
            Some("-") => Some(Box::new(std::io::stdout())),
            Some(path) => Some(Box::new(
                std::fs::File::create(path).map_err(|e| format!("{path}: {e}"))?,
            )),
        };
        let udp = match &args.udp {
            None => None,
            Some(addr) => {
                let socket = std::net::UdpSocket::bind("0.0.0.0:0")
                    .and_then(|s| s.connect(addr.as_str()).map(|()| s))
                    .map_err(|e| format!("--udp {addr}: {e}"))?;
                Some(socket)
            }
        };
        let mavlink = match &args.mavlink {
            None => None,
            Some(addr) => Some(
                MavlinkLink::connect(addr.as_str(), MavlinkIds::default())
                    .map_err(|e| format!("--mavlink {addr}: {e}"))?,
            ),
        };
        let (rescue, source) = rescue_loop(&args)?;
        Ok((speeds, jsonl, udp, mavlink, rescue, source))
    };
    let (speeds, mut jsonl, udp, mut mavlink, mut rescue, source) = match setup() {
        Ok(parts) => parts,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    let on_signal = Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || on_signal.store(true, Ordering::Relaxed)) {
        eprintln!("warning: no Ctrl-C handler ({e}); Ctrl-C ends without the summary");
    }
    let table = args.jsonl.as_deref() != Some("-");
    let realtime = source
        .as_ref()
        .is_some_and(|s| (args.realtime || s.is_live()) && !args.no_drop);
    let mut udp_failures = 0u64;
    let mut own_speed = args.speed;
    let mut speed_of = |label: &str, t_s: f64| {
        if let Some(s) = speeds.speed(label, t_s) {
            own_speed = s;
        }
        own_speed
    };
    let (mut frames, mut first_seen) = (0u64, None);
    let mut sink = |r: &FrameRecord| -> std::io::Result<()> {
        let line = serde_json::to_string(r).map_err(std::io::Error::other)?;
        if let Some(out) = jsonl.as_mut() {
            writeln!(out, "{line}")?;
            out.flush()?;
        }
        // A datagram nobody receives is not a reason to stop steering: count and go on.
        if let Some(socket) = &udp
            && socket.send(line.as_bytes()).is_err()
        {
            udp_failures += 1;
        }
        if let Some(link) = mavlink.as_mut()
            && link.send(r).is_err()
        {
            udp_failures += 1;
        }
        if table {
            if frames == 0 {
                println!(
                    "frame                          identified   sum   bearing   dist_raw  dist_filt  command"
                );
            }
            println!("{}", table_row(r));
        }
        frames += 1;
        if r.identified {
            first_seen.get_or_insert(r.frame);
        }
        Ok(())
    };
    let outcome = match (source, &args.replay) {
        (Some(source), _) => run(
            source,
            &mut rescue,
            realtime,
            &mut speed_of,
            &mut sink,
            &stop,
        ),
        (None, Some(path)) => replay(path, &mut rescue, &mut sink, &stop),
        (None, None) => Ok(()),
    };
    let stats = rescue.stats();
    let summary = format!(
        "{frames} frames, person identified in {}{}\n{}",
        stats.identified,
        first_seen.map_or(String::new(), |f| format!(" (first at frame {})", f + 1)),
        stats.summary()
    );
    if table {
        println!("\n{summary}");
    } else {
        eprintln!("{summary}");
    }
    if udp_failures > 0 {
        eprintln!("warning: {udp_failures} UDP datagrams could not be sent");
    }
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(RunError::Source(e)) => {
            eprintln!("error: the source failed: {e}");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

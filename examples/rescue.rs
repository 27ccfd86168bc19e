//! Runs the rescue loop over a folder of camera frames, in file-name order, as the lifebuoy
//! would on its video: one line per frame (identified, bearing, distance raw and filtered,
//! command) and a summary.
//!
//! ```sh
//! cargo run --release --example rescue -- --cfg C --weights W --names N --fps 10 --speed 2.0 FRAMES_DIR
//! ```
//!
//! The lifebuoy's own speed is `--speed` m/s throughout, or per frame from `--speed-log`, a CSV
//! `frame,own_speed_mps` (frame = file name; frames not listed keep the last speed). The time
//! between frames is `1 / --fps`. `--filter kalman` uses the Kalman filter instead of the
//! paper's Eq. 11-12 blend.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use lifebuoy::{
    ImageLimits, KalmanConfig, NmsChoice, NmsMethodName, PipelineConfig, RescuePipeline,
    TemporalConfig, cpu_device, decode_image_file,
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
#[command(about = "Run the lifebuoy's detection-ranging-command loop over a folder of frames")]
struct Args {
    /// Darknet .cfg file.
    #[arg(long)]
    cfg: PathBuf,
    /// Darknet .weights file.
    #[arg(long)]
    weights: PathBuf,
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
    /// Frames per second of the sequence.
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Constant own speed, m/s.
    #[arg(long, default_value_t = 0.0)]
    speed: f64,
    /// Per-frame own speed: CSV `frame,own_speed_mps`.
    #[arg(long)]
    speed_log: Option<PathBuf>,
    /// Temporal filter [default: the config's, else blend].
    #[arg(long, value_enum)]
    filter: Option<Filter>,
    /// Camera horizontal field of view, degrees [default: the config's, else 120].
    #[arg(long)]
    fov: Option<f64>,
    /// The folder of frames (png, jpg, jpeg).
    frames: PathBuf,
}

fn read_speed_log(path: &Path) -> Result<HashMap<String, f64>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut speeds = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || (i == 0 && line.starts_with("frame")) {
            continue;
        }
        let (frame, speed) = line.split_once(',').ok_or_else(|| {
            format!(
                "{}:{}: expected `frame,own_speed_mps`",
                path.display(),
                i + 1
            )
        })?;
        let speed: f64 = speed.trim().parse().map_err(|_| {
            format!(
                "{}:{}: `{}` is not a speed",
                path.display(),
                i + 1,
                speed.trim()
            )
        })?;
        speeds.insert(frame.trim().to_string(), speed);
    }
    Ok(speeds)
}

fn list_frames(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut frames: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                lifebuoy::IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str())
            })
        })
        .collect();
    frames.sort();
    if frames.is_empty() {
        return Err(format!("{}: no png/jpg/jpeg frames", dir.display()));
    }
    Ok(frames)
}

fn run(args: Args) -> Result<(), String> {
    if !(args.fps.is_finite() && args.fps > 0.0) {
        return Err(format!("--fps {} must be positive", args.fps));
    }
    let frames = list_frames(&args.frames)?;
    let speeds = match &args.speed_log {
        Some(p) => read_speed_log(p)?,
        None => HashMap::new(),
    };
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
    let mut pipeline = RescuePipeline::from_files(
        &args.cfg,
        &args.weights,
        args.names.as_deref(),
        config,
        &cpu_device(),
    )
    .map_err(|e| e.to_string())?;
    let dt = 1.0 / args.fps;
    let mut own_speed = args.speed;
    let (mut identified, mut first_seen) = (0usize, None);
    let mut levels: HashMap<&'static str, usize> = HashMap::new();
    let show_progress = frames.len() > 20;
    let started = std::time::Instant::now();
    println!(
        "frame                          identified   sum   bearing   dist_raw  dist_filt  command"
    );
    for (i, path) in frames.iter().enumerate() {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        if let Some(&s) = speeds.get(&name) {
            own_speed = s;
        }
        let image = decode_image_file(path, &ImageLimits::default())
            .map_err(|e| format!("cannot read image {e}"))?;
        let r = pipeline
            .process(&image, own_speed, dt)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let fmt =
            |v: Option<f64>, unit: &str| v.map_or("-".to_string(), |v| format!("{v:.2}{unit}"));
        println!(
            "{name:<30} {:<10} {:5.2} {:>9} {:>10} {:>10}  {} {:.1} m/s",
            if r.identified { "yes" } else { "no" },
            r.confidence_sum,
            fmt(r.bearing_deg, "°"),
            fmt(r.distance_m, "m"),
            fmt(r.distance_filtered_m, "m"),
            r.level_name(),
            r.command.speed_mps
        );
        if r.identified {
            identified += 1;
            first_seen.get_or_insert(i);
        }
        *levels.entry(r.level_name()).or_default() += 1;
        if show_progress {
            eprint!(
                "\r[{:>5}/{:<5}] {:>5.1} frames/s",
                i + 1,
                frames.len(),
                (i + 1) as f64 / started.elapsed().as_secs_f64()
            );
            let _ = std::io::stderr().flush();
        }
    }
    if show_progress {
        eprintln!();
    }
    println!(
        "\n{} frames, person identified in {identified}{}",
        frames.len(),
        first_seen.map_or(String::new(), |f| format!(" (first at frame {})", f + 1))
    );
    let mut levels: Vec<_> = levels.into_iter().collect();
    levels.sort();
    println!(
        "commands: {}",
        levels
            .iter()
            .map(|(l, n)| format!("{l} x{n}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "{:.1} frames/s",
        frames.len() as f64 / started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

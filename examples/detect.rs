//! Detects body parts (or people, with the public COCO/VOC models) on images, ranges them as the
//! lifebuoy would, and writes annotated images and a JSON report.
//!
//! ```sh
//! cargo run --release --example detect -- \
//!     --cfg ../shared/models/yolo-fastest-1.1/yolo-fastest-1.1.cfg \
//!     --weights ../shared/models/yolo-fastest-1.1/yolo-fastest-1.1.weights \
//!     --names ../shared/models/yolo-fastest-1.1/coco.names \
//!     --json out/detections.json --out-dir out ../shared/images/person.jpg
//! ```
//!
//! `--nms darknet` (the default) follows the cfg's `nms_kind` as darknet does, so with the
//! default `--thresh 0.25` the detections are darknet's `detector test -thresh 0.25` output.
//! The JSON is an array with one object per image (see `lifebuoy::report`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{ArgGroup, Parser};
use lifebuoy::draw::annotate;
use lifebuoy::{
    BBox, ImageLimits, ImageReport, NmsChoice, NmsMethodName, PipelineConfig, RescuePipeline,
    ResizeMode, cpu_device, decode_image_file,
};

#[derive(Parser)]
#[command(about = "Detect and range people in the water on images with a darknet model")]
#[command(group(ArgGroup::new("resize").args(["letterbox", "stretch"])))]
struct Args {
    /// Darknet .cfg file.
    #[arg(long)]
    cfg: PathBuf,
    /// Darknet .weights file.
    #[arg(long)]
    weights: PathBuf,
    /// Class names (.names, one per line); default: the paper's six labels for 6 classes.
    #[arg(long)]
    names: Option<PathBuf>,
    /// Pipeline settings, TOML or JSON (see cfg/pipeline.toml); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Detection threshold (darknet's -thresh) [default: the config's, else 0.25].
    #[arg(long)]
    thresh: Option<f32>,
    /// NMS: darknet|greedy|diou|soft-linear|soft-gaussian|weighted-diou [default: the
    /// config's, else darknet].
    #[arg(long)]
    nms: Option<NmsMethodName>,
    /// Keep the aspect ratio (darknet's -letter_box).
    #[arg(long)]
    letterbox: bool,
    /// Stretch to the network size (darknet's default).
    #[arg(long)]
    stretch: bool,
    /// Camera horizontal field of view, degrees [default: the config's, else the paper's 120].
    #[arg(long)]
    fov: Option<f64>,
    /// Write the JSON report here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write annotated images into this directory.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// Images to process.
    #[arg(required = true)]
    images: Vec<PathBuf>,
}

fn run(args: Args) -> Result<(), String> {
    let mut config = match &args.config {
        Some(path) => PipelineConfig::from_file(path).map_err(|e| e.to_string())?,
        None => PipelineConfig::default(),
    };
    if let Some(thresh) = args.thresh {
        config.detect.thresh = thresh;
    }
    match (args.letterbox, args.stretch) {
        (true, _) => config.detect.resize = ResizeMode::Letterbox,
        (_, true) => config.detect.resize = ResizeMode::Stretch,
        _ => {}
    }
    if let Some(nms) = args.nms {
        config.nms = NmsChoice::Named(nms);
    }
    if let Some(fov) = args.fov {
        config.ranging.camera.fov_deg = fov;
    }
    let mut pipeline = RescuePipeline::from_files(
        &args.cfg,
        &args.weights,
        args.names.as_deref(),
        config,
        &cpu_device(),
    )
    .map_err(|e| e.to_string())?;
    if let Some(dir) = &args.out_dir {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let mut reports = Vec::new();
    for path in &args.images {
        let image = decode_image_file(path, &ImageLimits::default())
            .map_err(|e| format!("cannot read image {e}"))?;
        pipeline.reset().map_err(|e| e.to_string())?;
        // Each image is its own scene: no own speed, no time since a previous frame.
        let started = std::time::Instant::now();
        let report = pipeline
            .process(&image, 0.0, 1.0)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        println!(
            "{}: {} detections in {:.0} ms",
            path.display(),
            report.detections.len(),
            started.elapsed().as_secs_f64() * 1e3
        );
        for d in &report.detections {
            let BBox {
                xmin: x0,
                ymin: y0,
                xmax: x1,
                ymax: y1,
            } = d.bbox;
            println!(
                "  {:<12} {:5.1}%  [{x0:.0}, {y0:.0}, {x1:.0}, {y1:.0}]",
                d.class_name,
                100.0 * d.confidence
            );
        }
        match (report.identified, report.bearing_deg, report.distance_m) {
            (true, Some(b), Some(m)) => println!(
                "  person in the water: bearing {b:+.1} deg, distance {m:.2} m, command {} at {:.1} m/s",
                report.level_name(),
                report.command.speed_mps
            ),
            _ => println!(
                "  no person identified (confidence sum {:.2})",
                report.confidence_sum
            ),
        }
        if let Some(dir) = &args.out_dir {
            let out = dir.join(annotated_name(path));
            annotate(&image.to_rgb8(), &report)
                .save(&out)
                .map_err(|e| format!("{}: {e}", out.display()))?;
            println!("  wrote {}", out.display());
        }
        reports.push(ImageReport::new(path.display().to_string(), &report));
    }
    if let Some(json) = &args.json {
        if let Some(parent) = json.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| format!("{}: {e}", parent.display()))?;
        }
        let text = serde_json::to_string_pretty(&reports).map_err(|e| e.to_string())?;
        std::fs::write(json, text + "\n").map_err(|e| format!("{}: {e}", json.display()))?;
        println!("wrote {}", json.display());
    }
    Ok(())
}

fn annotated_name(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "image".into());
    format!("{stem}.detections.png")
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

//! Evaluates a darknet model on a labelled image set: per-class AP@0.5 and P/R/F1 (paper
//! Eq. 1-3), VOC mAP@0.5, COCO mAP@[.5:.95], and the image-level drowning identification
//! F-measure (Eq. 4), as a terminal table, a JSON file and, optionally, PR / F1 plots.
//!
//! ```sh
//! cargo run --release --example evaluate -- --cfg yolov4-lifebuoy.cfg \
//!     --weights yolov4-lifebuoy.weights --names lifebuoy.names \
//!     --images val/images --labels val/labels --format voc \
//!     [--thresh 0.25] [--iou 0.5] [--nms darknet] [--plots plots/] --json val.json
//! ```
//!
//! Labels pair with images by file stem (`a.jpg` with `a.txt` or `a.xml`); an image without
//! a label file counts as an image without objects (reported). Detection runs at threshold
//! 0.005 (as darknet's `detector map`) for AP and mAP; the P/R/F1 counts and Eq. 4 use the
//! detections with confidence above `--thresh`. Those are the same detections as a pipeline
//! run at `--thresh` would give, except with the weighted DIoU-NMS, whose kept boxes average
//! every suppressed box above the detection threshold: with `--nms weighted-diou` a second
//! pipeline at `--thresh` supplies the detections for P/R/F1 and Eq. 4 (two forward passes
//! per image). An image is a positive for identification
//! when it has a ground truth of a body-part class (a class of the ranging real-size table:
//! face, face_side, arm, hand, back, lifejacket, person).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use lifebuoy::{
    Detection, NmsChoice, NmsMethod, NmsMethodName, PipelineConfig, RescuePipeline, cpu_device,
};
use lifebuoy_eval::{
    BinaryCounts, ClassNames, CocoConfig, EvalImage, EvaluationReport, LabelConfig, LabelFormat,
    Prediction, VocMatching, coco_evaluate, image_is_positive, load_labels, pair_by_stem,
    write_curves,
};

/// The detection threshold for AP and mAP (darknet `detector map`).
const MAP_THRESH: f64 = lifebuoy::postprocess::darknet_defaults::MAP_THRESHOLD as f64;

#[derive(Parser)]
#[command(about = "Evaluate a darknet model on a YOLO or Pascal VOC labelled image set")]
struct Args {
    /// Darknet .cfg file.
    #[arg(long)]
    cfg: PathBuf,
    /// Darknet .weights file.
    #[arg(long)]
    weights: PathBuf,
    /// Class names (.names; default: the paper's six labels for 6 classes, else class_<i>).
    #[arg(long)]
    names: Option<PathBuf>,
    /// Directory of images (png, jpg, jpeg).
    #[arg(long)]
    images: PathBuf,
    /// Directory of label files, <image stem>.txt (yolo) or <image stem>.xml (voc).
    #[arg(long)]
    labels: PathBuf,
    /// Label format.
    #[arg(long, value_parser = parse_format)]
    format: LabelFormat,
    /// Confidence threshold of the P/R/F1 counts and of identification (confidence > thresh).
    #[arg(long, default_value_t = 0.25)]
    thresh: f64,
    /// IoU threshold of a true positive for AP, P, R and F1.
    #[arg(long, default_value_t = 0.5)]
    iou: f64,
    /// Pipeline settings, TOML or JSON (see cfg/pipeline.toml): NMS, real sizes and
    /// identification threshold; --thresh and --nms override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// NMS: darknet (the cfg's nms_kind), greedy, diou, soft-linear, soft-gaussian,
    /// weighted-diou [default: the config's, else darknet].
    #[arg(long, value_parser = parse_nms)]
    nms: Option<NmsMethodName>,
    /// Directory for pr_curves.csv/png, pr_<class>.png, f1_curve.csv/png.
    #[arg(long)]
    plots: Option<PathBuf>,
    /// Output JSON file.
    #[arg(long)]
    json: PathBuf,
}

fn parse_format(s: &str) -> Result<LabelFormat, String> {
    s.parse()
}

fn parse_nms(s: &str) -> Result<NmsMethodName, String> {
    s.parse::<NmsMethodName>().map_err(|e| e.to_string())
}

fn must_exist(path: &Path, what: &str) -> Result<(), String> {
    if path.exists() {
        Ok(())
    } else {
        Err(format!("{what} {} does not exist", path.display()))
    }
}

fn run(args: &Args) -> Result<EvaluationReport, String> {
    must_exist(&args.cfg, "--cfg")?;
    must_exist(&args.weights, "--weights")?;
    if let Some(n) = &args.names {
        must_exist(n, "--names")?;
    }
    for (dir, what) in [(&args.images, "--images"), (&args.labels, "--labels")] {
        if !dir.is_dir() {
            return Err(format!("{what} {} is not a directory", dir.display()));
        }
    }
    if !(args.thresh.is_finite() && (0.0..1.0).contains(&args.thresh)) {
        return Err(format!("--thresh {} must be in [0, 1)", args.thresh));
    }
    if !(args.iou.is_finite() && args.iou > 0.0 && args.iou <= 1.0) {
        return Err(format!("--iou {} must be in (0, 1]", args.iou));
    }

    let base = match &args.config {
        Some(path) => PipelineConfig::from_file(path).map_err(|e| e.to_string())?,
        None => PipelineConfig::default(),
    };
    let load = |thresh: f64| {
        let mut config = base.clone();
        config.detect.thresh = thresh as f32;
        if let Some(nms) = args.nms {
            config.nms = NmsChoice::Named(nms);
        }
        RescuePipeline::from_files(
            &args.cfg,
            &args.weights,
            args.names.as_deref(),
            config,
            &cpu_device(),
        )
        .map_err(|e| e.to_string())
    };
    let mut pipeline = load(MAP_THRESH.min(args.thresh))?;
    // The weighted DIoU-NMS's boxes depend on the detection threshold (see the docs above).
    let mut operating = match pipeline.nms_method() {
        NmsMethod::WeightedDiou { .. } if args.thresh > MAP_THRESH => Some(load(args.thresh)?),
        _ => None,
    };
    let names = pipeline.names().clone();
    let classes = ClassNames::new((0..names.len()).map(|i| names.name(i)).collect());
    let real_sizes = pipeline.config().ranging.real_sizes.clone();
    let is_part = |class_id: usize| real_sizes.get(&names.name(class_id)).is_some();

    let pairing =
        pair_by_stem(&args.images, &args.labels, args.format).map_err(|e| e.to_string())?;
    if pairing.items.is_empty() {
        return Err(format!("no images in {}", args.images.display()));
    }
    for orphan in &pairing.orphan_labels {
        eprintln!(
            "warning: {}: label file without an image (ignored)",
            orphan.display()
        );
    }
    let opts = LabelConfig::default();
    let n = pairing.items.len();
    let mut images = Vec::with_capacity(n);
    let mut operating_images = Vec::with_capacity(n);
    let mut identification = BinaryCounts::default();
    for (i, item) in pairing.items.iter().enumerate() {
        let image = lifebuoy::decode_image_file(&item.image, &lifebuoy::ImageLimits::default())
            .map_err(|e| format!("cannot read image {e}"))?;
        let (w, h) = (image.width(), image.height());
        let labels =
            load_labels(item, args.format, (w, h), &classes, &opts).map_err(|e| e.to_string())?;
        for warning in &labels.warnings {
            eprintln!("warning: {warning}");
        }
        let dets = pipeline.detect(&image).map_err(|e| e.to_string())?;
        let kept: Vec<Detection> = match &operating {
            Some(p) => p.detect(&image).map_err(|e| e.to_string())?,
            None => dets.clone(),
        }
        .into_iter()
        .filter(|d| f64::from(d.confidence) > args.thresh)
        .collect();
        let identified = operating
            .as_mut()
            .unwrap_or(&mut pipeline)
            .locate(w, h, &kept)
            .map_err(|e| e.to_string())?
            .identified;
        let actual = image_is_positive(&labels.objects, is_part);
        identification.record(actual, identified);
        eprintln!(
            "[{}/{n}] {}: {} objects, {} detections ({} > {}), identified {identified} (truth {actual})",
            i + 1,
            item.image.display(),
            labels.objects.len(),
            dets.len(),
            kept.len(),
            args.thresh
        );
        operating_images.push(EvalImage {
            ground_truths: labels.objects.clone(),
            predictions: to_predictions(&kept),
        });
        images.push(EvalImage {
            ground_truths: labels.objects,
            predictions: to_predictions(&dets),
        });
    }
    let unlabeled = pairing.unlabeled().count();
    if unlabeled > 0 {
        eprintln!("note: {unlabeled} image(s) without a label file, evaluated as background");
    }

    let matching = VocMatching::new(&images, args.iou).map_err(|e| e.to_string())?;
    let counts = VocMatching::new(&operating_images, args.iou)
        .and_then(|m| m.counts(args.thresh))
        .map_err(|e| e.to_string())?;
    let coco = coco_evaluate(&images, CocoConfig::default()).map_err(|e| e.to_string())?;
    let name = |id: usize| names.name(id);
    let report = EvaluationReport::new(n, &matching, &counts, &coco, identification, &name);
    if let Some(dir) = &args.plots {
        let files = write_curves(dir, &matching, &name).map_err(|e| e.to_string())?;
        for f in files {
            eprintln!("wrote {}", f.display());
        }
    }
    if let Some(parent) = args.json.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| format!("{}: {e}", parent.display()))?;
    }
    std::fs::write(&args.json, report.to_json() + "\n")
        .map_err(|e| format!("{}: {e}", args.json.display()))?;
    eprintln!("wrote {}", args.json.display());
    Ok(report)
}

fn to_predictions(dets: &[Detection]) -> Vec<Prediction> {
    dets.iter()
        .map(|d| Prediction::new(d.class_id, f64::from(d.confidence), d.bbox))
        .collect()
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(report) => {
            print!("{}", report.to_table());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

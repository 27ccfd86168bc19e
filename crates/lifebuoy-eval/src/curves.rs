//! The PR curves and the F1-versus-threshold curve as CSV files and PNG plots.
//!
//! [`write_curves`] writes into a directory:
//! - `pr_curves.csv`: `class_id,class_name,rank,confidence,precision,recall`, the raw curve
//!   of every class with ground truth (one row per counted prediction, by descending
//!   confidence; [`crate::ClassMatching::pr_curve`]);
//! - `pr_curves.png`: all those classes in one chart, legend with each class's VOC AP;
//! - `pr_<class_id>.png`: one class, raw curve and the interpolated envelope whose area is
//!   the AP ([`crate::voc_ap`]);
//! - `f1_curve.csv`: `class_id,class_name,threshold,precision,recall,f1,tp,fp,fn` at the
//!   thresholds 0.00..1.00 step 0.01, first for all classes pooled (`class_id` empty,
//!   `class_name` `all`), then per class with ground truth;
//! - `f1_curve.png`: those curves, the pooled one thick and black.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{EvalError, Result};
use crate::matching::{PrPoint, VocMatching, default_thresholds};
use crate::plot::{LineChart, Series, write_line_chart};

/// The monotone envelope of a raw PR curve as a step line from recall 0 to the last recall
/// (`p(r) = max_{r' >= r} p(r')`), the curve [`crate::voc_ap`] integrates.
pub fn interpolated_pr(curve: &[PrPoint]) -> Vec<(f64, f64)> {
    let mut env: Vec<(f64, f64)> = curve.iter().map(|p| (p.recall, p.precision)).collect();
    for i in (1..env.len()).rev() {
        if env[i].1 > env[i - 1].1 {
            env[i - 1].1 = env[i].1;
        }
    }
    let mut out = Vec::with_capacity(env.len() * 2 + 1);
    let mut prev_r = 0.0;
    for (r, p) in env {
        if r > prev_r || out.is_empty() {
            out.push((prev_r, p));
            out.push((r, p));
            prev_r = r;
        }
    }
    out
}

/// A CSV field, quoted when it holds a comma, quote or line break (RFC 4180).
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|source| EvalError::Io {
        path: path.into(),
        source,
    })
}

/// The text of `pr_curves.csv`.
pub fn pr_csv(matching: &VocMatching, name: &dyn Fn(usize) -> String) -> String {
    let mut out = String::from("class_id,class_name,rank,confidence,precision,recall\n");
    for (&id, class) in matching.classes() {
        let n = csv_field(&name(id));
        for (rank, p) in class.pr_curve().iter().enumerate() {
            let _ = writeln!(
                out,
                "{id},{n},{},{},{},{}",
                rank + 1,
                p.confidence,
                p.precision,
                p.recall
            );
        }
    }
    out
}

/// The text of `f1_curve.csv` at `thresholds`.
pub fn f1_csv(
    matching: &VocMatching,
    thresholds: &[f64],
    name: &dyn Fn(usize) -> String,
) -> String {
    let mut out = String::from("class_id,class_name,threshold,precision,recall,f1,tp,fp,fn\n");
    let mut rows = |id: String, n: String, class: Option<usize>| {
        for p in matching.f1_curve(class, thresholds) {
            let c = p.counts;
            let _ = writeln!(
                out,
                "{id},{n},{},{},{},{},{},{},{}",
                p.threshold, p.precision, p.recall, p.f1, c.tp, c.fp, c.fn_
            );
        }
    };
    rows(String::new(), "all".into(), None);
    for (&id, class) in matching.classes() {
        if class.num_gt > 0 {
            rows(id.to_string(), csv_field(&name(id)), Some(id));
        }
    }
    out
}

/// Writes the CSV files and plots listed in the module docs into `dir` (created if
/// missing); returns the paths written.
pub fn write_curves(
    dir: &Path,
    matching: &VocMatching,
    name: &dyn Fn(usize) -> String,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| EvalError::Io {
        path: dir.into(),
        source,
    })?;
    let mut written = Vec::new();
    let iou = matching.iou_threshold();

    let path = dir.join("pr_curves.csv");
    write_file(&path, &pr_csv(matching, name))?;
    written.push(path);

    let mut all_pr = Vec::new();
    for (&id, class) in matching.classes() {
        let Some(ap) = class.average_precision() else {
            continue;
        };
        let curve = class.pr_curve();
        let raw: Vec<(f64, f64)> = curve.iter().map(|p| (p.recall, p.precision)).collect();
        let label = format!("{} AP {:.3}", name(id), ap);
        all_pr.push(Series {
            label: label.clone(),
            points: raw.clone(),
            emphasis: false,
        });
        let chart = LineChart {
            title: format!("PR {} (IoU {iou}) AP {:.4}", name(id), ap),
            x_label: "recall".into(),
            y_label: "precision".into(),
            series: vec![
                Series {
                    label: "raw".into(),
                    points: raw,
                    emphasis: false,
                },
                Series {
                    label: "interpolated".into(),
                    points: interpolated_pr(&curve),
                    emphasis: true,
                },
            ],
        };
        let path = dir.join(format!("pr_{id}.png"));
        write_line_chart(&path, &chart)?;
        written.push(path);
    }
    let path = dir.join("pr_curves.png");
    let map = matching.average_precision().map;
    write_line_chart(
        &path,
        &LineChart {
            title: format!("PR curves (IoU {iou}) mAP {map:.4}"),
            x_label: "recall".into(),
            y_label: "precision".into(),
            series: all_pr,
        },
    )?;
    written.push(path);

    let thresholds = default_thresholds();
    let path = dir.join("f1_curve.csv");
    write_file(&path, &f1_csv(matching, &thresholds, name))?;
    written.push(path);
    let to_points = |class: Option<usize>| -> Vec<(f64, f64)> {
        matching
            .f1_curve(class, &thresholds)
            .iter()
            .map(|p| (p.threshold, p.f1))
            .collect()
    };
    let mut series = vec![Series {
        label: "all classes".into(),
        points: to_points(None),
        emphasis: true,
    }];
    for (&id, class) in matching.classes() {
        if class.num_gt > 0 {
            series.push(Series {
                label: name(id),
                points: to_points(Some(id)),
                emphasis: false,
            });
        }
    }
    let path = dir.join("f1_curve.png");
    write_line_chart(
        &path,
        &LineChart {
            title: format!("F1 vs confidence threshold (IoU {iou})"),
            x_label: "confidence threshold".into(),
            y_label: "F1".into(),
            series,
        },
    )?;
    written.push(path);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{EvalImage, GroundTruth, Prediction};

    fn set() -> Vec<EvalImage> {
        vec![EvalImage {
            ground_truths: vec![
                GroundTruth::new(0, [0.0, 0.0, 10.0, 10.0]),
                GroundTruth::new(0, [20.0, 0.0, 30.0, 10.0]),
                GroundTruth::new(1, [0.0, 20.0, 10.0, 30.0]),
            ],
            predictions: vec![
                Prediction::new(0, 0.9, [0.0, 0.0, 10.0, 10.0]),
                Prediction::new(0, 0.6, [50.0, 0.0, 60.0, 10.0]),
                Prediction::new(0, 0.4, [20.0, 0.0, 30.0, 10.0]),
                Prediction::new(2, 0.7, [0.0, 0.0, 10.0, 10.0]),
            ],
        }]
    }

    fn name(id: usize) -> String {
        ["face", "arm, left", "hand"][id].to_string()
    }

    #[test]
    fn envelope_steps() {
        let pts = [
            PrPoint {
                confidence: 0.9,
                precision: 1.0,
                recall: 0.5,
            },
            PrPoint {
                confidence: 0.6,
                precision: 0.5,
                recall: 0.5,
            },
            PrPoint {
                confidence: 0.4,
                precision: 2.0 / 3.0,
                recall: 1.0,
            },
        ];
        assert_eq!(
            interpolated_pr(&pts),
            vec![(0.0, 1.0), (0.5, 1.0), (0.5, 2.0 / 3.0), (1.0, 2.0 / 3.0)]
        );
        assert!(interpolated_pr(&[]).is_empty());
    }

    #[test]
    fn csv_contents() {
        let m = VocMatching::new(&set(), 0.5).unwrap();
        let pr = pr_csv(&m, &name);
        let lines: Vec<&str> = pr.lines().collect();
        assert_eq!(
            lines[0],
            "class_id,class_name,rank,confidence,precision,recall"
        );
        assert_eq!(lines[1], "0,face,1,0.9,1,0.5");
        assert_eq!(lines[2], "0,face,2,0.6,0.5,0.5");
        // Class 1 has a GT and no prediction: no rows; class 2 has no GT: no rows.
        assert_eq!(lines.len(), 4);
        let f1 = f1_csv(&m, &[0.5], &name);
        let lines: Vec<&str> = f1.lines().collect();
        // > 0.5: TP 1 (face), FP 2 (face 0.6, hand 0.7), FN 2.
        assert_eq!(
            lines[1],
            ",all,0.5,0.3333333333333333,0.3333333333333333,0.3333333333333333,1,2,2"
        );
        assert_eq!(lines[3], "1,\"arm, left\",0.5,0,0,0,0,0,1");
        assert_eq!(lines.len(), 4);
        assert_eq!(csv_field("a\"b"), "\"a\"\"b\"");
    }

    #[test]
    fn writes_all_files() {
        let dir = std::env::temp_dir().join(format!("lifebuoy-eval-curves-{}", std::process::id()));
        let m = VocMatching::new(&set(), 0.5).unwrap();
        let files = write_curves(&dir, &m, &name).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "pr_curves.csv",
                "pr_0.png",
                "pr_1.png",
                "pr_curves.png",
                "f1_curve.csv",
                "f1_curve.png"
            ]
        );
        for f in &files {
            assert!(std::fs::metadata(f).unwrap().len() > 0);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

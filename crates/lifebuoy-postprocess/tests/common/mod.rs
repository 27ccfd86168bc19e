//! Shared by the integration tests: the fixture reader and a naive all-pairs reference.
#![allow(dead_code, clippy::expect_used, clippy::unwrap_used)]

use std::collections::BTreeMap;

use lifebuoy_postprocess::{
    BBox, Candidate, KeptCandidate, NmsConfig, NmsMethod, Weighting, expand_multilabel,
};

/// One `case ... end` record of a fixture file written by `tools/gen_nms_fixtures.py`.
#[derive(Debug, Default)]
pub struct Case {
    pub name: String,
    pub config: BTreeMap<String, String>,
    pub cands: Vec<Candidate>,
    /// Darknet detections: pixel box and raw per-class probabilities.
    pub dets: Vec<(BBox, Vec<f32>)>,
    pub expect: Vec<(usize, f64)>,
    pub expect_ml: Vec<(usize, usize, f64)>,
}

fn floats(words: &[&str]) -> Vec<f32> {
    words
        .iter()
        .map(|w| w.parse::<f32>().expect("float"))
        .collect()
}

/// Reads `tests/fixtures/<file>`.
pub fn load(file: &str) -> Vec<Case> {
    let path = format!("{}/tests/fixtures/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("fixture file");
    let mut cases = Vec::new();
    let mut cur = Case::default();
    for line in text.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] => {}
            [first, ..] if first.starts_with('#') => {}
            ["case", name] => {
                cur = Case {
                    name: (*name).to_string(),
                    ..Case::default()
                };
            }
            ["config", kvs @ ..] => {
                for kv in kvs {
                    let (k, v) = kv.split_once('=').expect("key=value");
                    cur.config.insert(k.to_string(), v.to_string());
                }
            }
            ["cand", rest @ ..] => {
                let v = floats(&rest[..5]);
                let class = rest[5].parse().expect("class");
                cur.cands.push(Candidate::new(
                    BBox::new(v[0], v[1], v[2], v[3]),
                    v[4],
                    class,
                ));
            }
            ["det", rest @ ..] => {
                let v = floats(rest);
                cur.dets
                    .push((BBox::new(v[0], v[1], v[2], v[3]), v[4..].to_vec()));
            }
            ["expect", i, s] => cur
                .expect
                .push((i.parse().expect("index"), s.parse().expect("score"))),
            ["expect_ml", d, k, p] => cur.expect_ml.push((
                d.parse().expect("det"),
                k.parse().expect("class"),
                p.parse().expect("prob"),
            )),
            ["end"] => cases.push(std::mem::take(&mut cur)),
            other => panic!("{path}: bad line {other:?}"),
        }
    }
    assert!(!cases.is_empty(), "{path}: no cases");
    cases
}

impl Case {
    pub fn get(&self, key: &str) -> f32 {
        self.config[key].parse().expect("number")
    }

    /// The configuration the fixture describes.
    pub fn nms_config(&self) -> NmsConfig {
        let method = match self.config["method"].as_str() {
            "greedy" => NmsMethod::Greedy,
            "soft-linear" => NmsMethod::SoftLinear,
            "soft-gaussian" => NmsMethod::SoftGaussian {
                sigma: self.get("sigma"),
            },
            "darknet-greedy" => NmsMethod::DarknetGreedy,
            "diou" => NmsMethod::Diou {
                beta: self.get("beta"),
            },
            other => panic!("unknown method {other}"),
        };
        let reference_size = match self.config["ref"].as_str() {
            "none" => None,
            wh => {
                let (w, h) = wh.split_once('x').expect("WxH");
                Some((w.parse().expect("w"), h.parse().expect("h")))
            }
        };
        NmsConfig {
            method,
            iou_threshold: self.get("iou"),
            score_threshold: self.get("score"),
            class_agnostic: self.config["agnostic"] == "1",
            max_detections: None,
            reference_size,
            ..NmsConfig::default()
        }
    }

    /// Darknet detections expanded into candidates, with each candidate's `(det, class)`.
    pub fn multilabel(&self, threshold: f32) -> (Vec<Candidate>, Vec<(usize, usize)>) {
        let mut cands = Vec::new();
        let mut origin = Vec::new();
        for (d, (b, probs)) in self.dets.iter().enumerate() {
            for c in expand_multilabel(*b, probs, threshold) {
                origin.push((d, c.class_id));
                cands.push(c);
            }
        }
        (cands, origin)
    }
}

// ------------------------------------------------------------------------------- reference

/// The suppression criterion of a hard method on the candidates' own boxes.
pub fn criterion(config: &NmsConfig, a: &BBox, b: &BBox) -> Option<f32> {
    let rel = |x: &BBox| match config.reference_size {
        Some((w, h)) => x.to_relative(w, h),
        None => *x,
    };
    Some(match config.method {
        NmsMethod::Greedy => a.iou(b),
        NmsMethod::DarknetGreedy => rel(a).darknet_diou(&rel(b)),
        NmsMethod::Diou { beta } | NmsMethod::WeightedDiou { beta, .. } => {
            rel(a).darknet_diounms(&rel(b), beta)
        }
        NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. } => return None,
    })
}

/// Candidates taking part, in processing order (score descending, index ascending).
pub fn ranked(cands: &[Candidate], config: &NmsConfig) -> Vec<usize> {
    let mut order: Vec<usize> = (0..cands.len())
        .filter(|&i| {
            let c = &cands[i];
            c.score.is_finite() && c.bbox.validate().is_ok() && c.score > config.score_threshold
        })
        .collect();
    order.sort_by(|&a, &b| cands[b].score.total_cmp(&cands[a].score).then(a.cmp(&b)));
    order
}

fn same_group(config: &NmsConfig, a: &Candidate, b: &Candidate) -> bool {
    config.class_agnostic || a.class_id == b.class_id
}

/// For a hard method: each kept index with its cluster (itself first, then what it suppressed).
pub fn naive_clusters(cands: &[Candidate], config: &NmsConfig) -> Vec<(usize, Vec<usize>)> {
    let t = config.iou_threshold;
    let order = ranked(cands, config);
    let mut gone = vec![false; cands.len()];
    let mut out = Vec::new();
    for (r, &i) in order.iter().enumerate() {
        if gone[i] {
            continue;
        }
        let mut cluster = vec![i];
        for &j in &order[r + 1..] {
            if !gone[j]
                && same_group(config, &cands[i], &cands[j])
                && criterion(config, &cands[i].bbox, &cands[j].bbox).expect("hard") > t
            {
                gone[j] = true;
                cluster.push(j);
            }
        }
        out.push((i, cluster));
    }
    out
}

fn weighted_mean(cands: &[Candidate], cluster: &[usize], weighting: Weighting) -> BBox {
    let (mut w, mut s) = (0.0f64, [0.0f64; 4]);
    let mut hull = cands[cluster[0]].bbox;
    for &j in cluster {
        let c = &cands[j];
        let wj = match weighting {
            Weighting::Mean => 1.0,
            Weighting::ConfidenceWeighted => f64::from(c.score),
        };
        w += wj;
        let b = c.bbox;
        for (acc, v) in s.iter_mut().zip([b.xmin, b.ymin, b.xmax, b.ymax]) {
            *acc += wj * f64::from(v);
        }
        hull = hull.hull(&b);
    }
    let m = |v: f64, lo: f32, hi: f32| ((v / w) as f32).clamp(lo, hi);
    BBox::new(
        m(s[0], hull.xmin, hull.xmax),
        m(s[1], hull.ymin, hull.ymax),
        m(s[2], hull.xmin, hull.xmax),
        m(s[3], hull.ymin, hull.ymax),
    )
}

/// The naive all-pairs reference of every method (invalid candidates are skipped).
pub fn naive(cands: &[Candidate], config: &NmsConfig) -> Vec<KeptCandidate> {
    let det = |i: usize, bbox: BBox, score: f32| KeptCandidate {
        bbox,
        score,
        class_id: cands[i].class_id,
        index: i,
    };
    let mut out: Vec<KeptCandidate> = match config.method {
        NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. } => {
            let mut score: Vec<f32> = cands.iter().map(|c| c.score).collect();
            let mut live = ranked(cands, config);
            let mut out = Vec::new();
            while !live.is_empty() {
                let (pick_at, &p) = live
                    .iter()
                    .enumerate()
                    .max_by(|(_, a), (_, b)| score[**a].total_cmp(&score[**b]).then(b.cmp(a)))
                    .expect("non-empty");
                live.remove(pick_at);
                out.push(det(p, cands[p].bbox, score[p]));
                live.retain(|&q| {
                    if !same_group(config, &cands[p], &cands[q]) {
                        return true;
                    }
                    let iou = cands[p].bbox.iou(&cands[q].bbox);
                    let w = match config.method {
                        NmsMethod::SoftGaussian { sigma } => libm::expf(-(iou * iou) / sigma),
                        _ if iou > config.iou_threshold => 1.0 - iou,
                        _ => 1.0,
                    };
                    if w < 1.0 {
                        score[q] *= w;
                    }
                    score[q] > config.score_threshold
                });
            }
            out
        }
        NmsMethod::WeightedDiou { weighting, .. } => naive_clusters(cands, config)
            .into_iter()
            .map(|(i, cl)| det(i, weighted_mean(cands, &cl, weighting), cands[i].score))
            .collect(),
        _ => naive_clusters(cands, config)
            .into_iter()
            .map(|(i, _)| det(i, cands[i].bbox, cands[i].score))
            .collect(),
    };
    out.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.index.cmp(&b.index)));
    out.truncate(config.max_detections.unwrap_or(usize::MAX));
    out
}

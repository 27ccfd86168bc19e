//! Property tests of the whole entry point.
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use common::{criterion, naive, naive_clusters};
use lifebuoy_postprocess::{
    BBox, Candidate, InvalidInput, KeptCandidate, NmsConfig, NmsError, NmsMethod, NmsScratch,
    Weighting, nms, nms_into,
};
use proptest::prelude::*;

/// Boxes around a few anchors (so clusters form) or anywhere in a 200x150 image; zero-size boxes
/// included; up to 160 of them so that buckets exceed the grid's plain-scan size.
fn candidates() -> impl Strategy<Value = Vec<Candidate>> {
    const ANCHORS: [(f32, f32, f32, f32); 5] = [
        (20.0, 20.0, 60.0, 90.0),
        (70.0, 30.0, 40.0, 40.0),
        (120.0, 80.0, 15.0, 30.0),
        (10.0, 100.0, 120.0, 40.0),
        (150.0, 10.0, 45.0, 130.0),
    ];
    let clustered = (0usize..5, -6f32..6.0, -6f32..6.0, -8f32..8.0, -8f32..8.0).prop_map(
        |(a, dx, dy, dw, dh)| {
            let (x, y, w, h) = ANCHORS[a];
            BBox::new(
                x + dx,
                y + dy,
                x + dx + (w + dw).max(0.0),
                y + dy + (h + dh).max(0.0),
            )
        },
    );
    let free = (0f32..200.0, 0f32..150.0, 0f32..50.0, 0f32..50.0)
        .prop_map(|(x, y, w, h)| BBox::new(x, y, x + w, y + h));
    let bbox = prop_oneof![3 => clustered, 1 => free];
    prop::collection::vec((bbox, 0f32..1.0, 0usize..3), 0..160).prop_map(|v| {
        v.into_iter()
            .map(|(b, s, c)| Candidate::new(b, s, c))
            .collect()
    })
}

fn method() -> impl Strategy<Value = NmsMethod> {
    prop_oneof![
        Just(NmsMethod::Greedy),
        (0.1f32..2.0).prop_map(|beta| NmsMethod::Diou { beta }),
        Just(NmsMethod::DarknetGreedy),
        soft_method(),
        weighted_method(),
    ]
}

fn hard_method() -> impl Strategy<Value = NmsMethod> {
    method().prop_filter("hard", |m| !is_soft(*m))
}

fn soft_method() -> impl Strategy<Value = NmsMethod> {
    prop_oneof![
        Just(NmsMethod::SoftLinear),
        (0.05f32..2.0).prop_map(|sigma| NmsMethod::SoftGaussian { sigma }),
    ]
}

fn weighted_method() -> impl Strategy<Value = NmsMethod> {
    let weighting = prop_oneof![Just(Weighting::Mean), Just(Weighting::ConfidenceWeighted)];
    (weighting, 0.1f32..2.0)
        .prop_map(|(weighting, beta)| NmsMethod::WeightedDiou { weighting, beta })
}

fn config() -> impl Strategy<Value = NmsConfig> {
    config_with(method())
}

fn config_with(method: impl Strategy<Value = NmsMethod>) -> impl Strategy<Value = NmsConfig> {
    (
        method,
        0f32..=1.0,
        0f32..0.6,
        any::<bool>(),
        prop::option::weighted(0.3, 0usize..15),
        prop::option::of((1f32..2000.0, 1f32..2000.0)),
    )
        .prop_map(|(method, t, s, agnostic, max, reference)| NmsConfig {
            method,
            iou_threshold: t,
            score_threshold: s,
            class_agnostic: agnostic,
            max_detections: max,
            reference_size: reference,
            ..NmsConfig::default()
        })
}

fn is_soft(m: NmsMethod) -> bool {
    matches!(m, NmsMethod::SoftLinear | NmsMethod::SoftGaussian { .. })
}

fn is_weighted(m: NmsMethod) -> bool {
    matches!(m, NmsMethod::WeightedDiou { .. })
}

fn same_boxes(a: &BBox, b: &BBox, tol: f32) -> bool {
    let scale = 1.0 + a.xmax.abs().max(a.ymax.abs());
    [
        (a.xmin, b.xmin),
        (a.ymin, b.ymin),
        (a.xmax, b.xmax),
        (a.ymax, b.ymax),
    ]
    .iter()
    .all(|(u, v)| (u - v).abs() <= tol * scale)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// The grid-accelerated result equals the all-pairs reference, for every method, mode and
    /// limit (exactly, except the weighted means, whose f64 sums may be added in another order).
    #[test]
    fn equals_the_naive_reference(cands in candidates(), config in config()) {
        let got = nms(&cands, &config).unwrap();
        let want = naive(&cands, &config);
        prop_assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            prop_assert_eq!(g.index, w.index);
            prop_assert_eq!(g.class_id, w.class_id);
            prop_assert_eq!(g.score.to_bits(), w.score.to_bits());
            if is_weighted(config.method) {
                prop_assert!(same_boxes(&g.bbox, &w.bbox, 1e-5), "{:?} vs {:?}", g, w);
            } else {
                prop_assert_eq!(g.bbox, w.bbox);
            }
        }
    }

    /// Kept ⊆ input, each once; output sorted by (score desc, index); top-k is a prefix.
    #[test]
    fn kept_is_a_subset_in_order(cands in candidates(), config in config()) {
        let got = nms(&cands, &config).unwrap();
        let mut seen = vec![false; cands.len()];
        for d in &got {
            let c = &cands[d.index];
            prop_assert!(!seen[d.index]);
            seen[d.index] = true;
            prop_assert_eq!(d.class_id, c.class_id);
            prop_assert!(c.score > config.score_threshold);
            prop_assert!(d.score > config.score_threshold);
            if !is_weighted(config.method) {
                prop_assert_eq!(d.bbox, c.bbox);
            }
            if !is_soft(config.method) {
                prop_assert_eq!(d.score, c.score);
            }
        }
        for w in got.windows(2) {
            prop_assert!(
                w[0].score > w[1].score || (w[0].score == w[1].score && w[0].index < w[1].index)
            );
        }
        if let Some(k) = config.max_detections {
            prop_assert!(got.len() <= k);
            let all = nms(&cands, &NmsConfig { max_detections: None, ..config }).unwrap();
            prop_assert_eq!(&all[..got.len()], &got[..]);
        }
    }

    /// No two kept boxes of one class (any two, when class-agnostic) exceed the threshold by the
    /// method's own criterion, evaluated on the candidates' boxes in processing order.
    #[test]
    fn no_two_kept_boxes_overlap_above_threshold(cands in candidates(), config in config_with(hard_method())) {
        let got = nms(&cands, &NmsConfig { max_detections: None, ..config }).unwrap();
        for (a, da) in got.iter().enumerate() {
            for db in &got[a + 1..] {
                if config.class_agnostic || da.class_id == db.class_id {
                    let (ca, cb) = (&cands[da.index], &cands[db.index]);
                    let v = criterion(&config, &ca.bbox, &cb.bbox).unwrap();
                    prop_assert!(v <= config.iou_threshold, "{:?} {:?}: {}", ca, cb, v);
                }
            }
        }
    }

    /// Soft-NMS only ever lowers scores.
    #[test]
    fn soft_nms_never_raises_a_score(cands in candidates(), config in config_with(soft_method())) {
        for d in nms(&cands, &config).unwrap() {
            prop_assert!(d.score <= cands[d.index].score);
        }
    }

    /// With distinct scores the result does not depend on the input order.
    #[test]
    fn independent_of_input_order(
        (cands, shuffled) in candidates().prop_flat_map(|v| {
            // Distinct scores: no exact ties to break by index.
            let n = v.len();
            let v: Vec<Candidate> = v
                .into_iter()
                .enumerate()
                .map(|(i, c)| Candidate { score: (((i * 7919) % n.max(1)) + 1) as f32 / (n + 1) as f32, ..c })
                .collect();
            (Just(v.clone()), Just(v).prop_shuffle())
        }),
        config in config(),
    ) {
        let key = |cs: &[Candidate], ds: Vec<KeptCandidate>| {
            let mut k: Vec<_> = ds
                .iter()
                .map(|d| {
                    let c = &cs[d.index];
                    let b = d.bbox;
                    (
                        c.score.to_bits(),
                        d.score.to_bits(),
                        d.class_id,
                        [b.xmin, b.ymin, b.xmax, b.ymax].map(f32::to_bits),
                    )
                })
                .collect();
            k.sort_unstable();
            k
        };
        let a = key(&cands, nms(&cands, &config).unwrap());
        let b = key(&shuffled, nms(&shuffled, &config).unwrap());
        prop_assert_eq!(a, b);
    }

    /// The weighted method keeps exactly what DIoU-NMS keeps, and each output box lies within the
    /// hull (union) of its cluster and equals the cluster's (weighted) mean.
    #[test]
    fn weighted_boxes_lie_within_their_cluster(cands in candidates(), config in config_with(weighted_method())) {
        let NmsMethod::WeightedDiou { weighting, beta } = config.method else {
            return Ok(());
        };
        let config = NmsConfig { max_detections: None, ..config };
        let got = nms(&cands, &config).unwrap();
        let plain = nms(&cands, &NmsConfig { method: NmsMethod::Diou { beta }, ..config }).unwrap();
        let idx = |v: &[KeptCandidate]| v.iter().map(|d| d.index).collect::<Vec<_>>();
        prop_assert_eq!(idx(&got), idx(&plain));
        let clusters = naive_clusters(&cands, &config);
        for d in &got {
            let (_, cluster) = clusters.iter().find(|(i, _)| *i == d.index).unwrap();
            let hull = cluster
                .iter()
                .map(|&j| cands[j].bbox)
                .reduce(|a, b| a.hull(&b))
                .unwrap();
            prop_assert!(hull.contains(&d.bbox), "{:?} outside {:?}", d.bbox, hull);
            prop_assert!(d.bbox.validate().is_ok());
            let w = |j: usize| match weighting {
                Weighting::Mean => 1.0,
                Weighting::ConfidenceWeighted => f64::from(cands[j].score),
            };
            let total: f64 = cluster.iter().map(|&j| w(j)).sum();
            let mean = |f: fn(&BBox) -> f32| {
                (cluster.iter().map(|&j| w(j) * f64::from(f(&cands[j].bbox))).sum::<f64>() / total) as f32
            };
            let m = BBox::new(mean(|b| b.xmin), mean(|b| b.ymin), mean(|b| b.xmax), mean(|b| b.ymax));
            prop_assert!(same_boxes(&d.bbox, &m, 1e-5), "{:?} vs mean {:?}", d.bbox, m);
        }
    }

    /// Arbitrary bit patterns (NaN, inf, huge, inverted) never panic and never produce a NaN:
    /// Skip mode always succeeds, Reject mode fails exactly when some candidate is unusable.
    #[test]
    fn hostile_input_never_panics_or_yields_nan(
        raw in prop::collection::vec((any::<[f32; 4]>(), any::<f32>(), 0usize..4), 0..80),
        config in config(),
    ) {
        let cands: Vec<Candidate> = raw
            .iter()
            .map(|&([a, b, c, d], s, k)| Candidate::new(BBox::new(a, b, c, d), s, k))
            .collect();
        let first_bad = cands
            .iter()
            .position(|c| !c.score.is_finite() || c.bbox.validate().is_err());
        match nms(&cands, &config) {
            Ok(_) => prop_assert!(first_bad.is_none()),
            Err(NmsError::InvalidBox { index, .. } | NmsError::InvalidScore { index, .. }) => {
                prop_assert_eq!(Some(index), first_bad)
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
        let skip = NmsConfig { invalid_input: InvalidInput::Skip, ..config };
        let mut scratch = NmsScratch::default();
        let mut out = Vec::new();
        nms_into(&cands, &skip, &mut scratch, &mut out).unwrap();
        for d in &out {
            prop_assert!(d.score.is_finite());
            let b = d.bbox;
            prop_assert!([b.xmin, b.ymin, b.xmax, b.ymax].iter().all(|v| v.is_finite()));
            prop_assert!(b.validate().is_ok());
        }
        // The scratch can be reused with another input and gives the fresh result.
        let valid: Vec<Candidate> = cands
            .iter()
            .copied()
            .filter(|c| c.score.is_finite() && c.bbox.validate().is_ok())
            .collect();
        nms_into(&valid, &skip, &mut scratch, &mut out).unwrap();
        prop_assert_eq!(out, nms(&valid, &skip).unwrap());
    }

    /// Out-of-range numbers in the config are typed errors, never panics.
    #[test]
    fn bad_configs_are_errors(
        cands in candidates(),
        t in any::<f32>(),
        s in any::<f32>(),
        p in any::<f32>(),
        reference in prop::option::of((any::<f32>(), any::<f32>())),
    ) {
        for method in [
            NmsMethod::Greedy,
            NmsMethod::Diou { beta: p },
            NmsMethod::SoftGaussian { sigma: p },
            NmsMethod::WeightedDiou { weighting: Weighting::Mean, beta: p },
        ] {
            let config = NmsConfig {
                method,
                iou_threshold: t,
                score_threshold: s,
                reference_size: reference,
                ..NmsConfig::default()
            };
            match (config.validate(), nms(&cands, &config)) {
                (Ok(()), Ok(_)) => {}
                (Err(a), Err(b)) => {
                    prop_assert_eq!(&a, &b);
                    let typed = matches!(a, NmsError::InvalidParameter { .. });
                    prop_assert!(typed, "{:?}", a);
                }
                (v, r) => prop_assert!(false, "validate {v:?} but nms {r:?}"),
            }
        }
    }
}

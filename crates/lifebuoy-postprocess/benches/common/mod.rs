//! The YOLO-like candidate sets of the NMS benches (`nms`, criterion, and `nms_ab`, the
//! alternating-builds harness).
//!
//! A set is what a YOLO decoder hands to NMS at a low (mAP-style) threshold, modelled on the
//! 4-head 608x608 network of the paper (~92k anchors before thresholding): anchor boxes of the
//! `yolov4.cfg` anchors on heads of stride 8/16/32, plus a stride-4 head with half-size anchors
//! (an assumption: the 4th head's anchors are the project's to define), stretched to a
//! 1280x720 frame as darknet's resize does, over 4 classes. Two families:
//!
//! - `clustered` (the realistic case): 80% of the boxes are detections of `n / 250` objects
//!   (4 to 60, log-uniform 20-400 px), each seen by many anchors with jittered boxes and
//!   scores, i.e. clusters of overlapping boxes; 20% are background boxes.
//! - `scattered` (a stress case): 30% object detections, 70% background boxes. Background
//!   boxes lie anywhere with low scores, drawn from the heads in proportion to their anchor
//!   counts (so mostly small), and most of them survive NMS: far more kept boxes and work.
//!
//! Deterministic (splitmix64), so runs compare. Score threshold 0.001 (as for mAP), so nearly
//! every candidate takes part.
#![allow(dead_code)] // each bench uses part of it

use lifebuoy_postprocess::{BBox, Candidate, NmsConfig, NmsMethod};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }

    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next()
    }

    fn normal(&mut self) -> f32 {
        // Irwin-Hall(12) approximation of N(0, 1): plenty for jitter.
        (0..12).map(|_| self.next()).sum::<f32>() - 6.0
    }

    fn below(&mut self, n: usize) -> usize {
        ((self.next() * n as f32) as usize).min(n - 1)
    }
}

const NET: f32 = 608.0;
/// The frame the boxes are stretched to (also the `reference_size` of the configs).
pub const IMAGE: (f32, f32) = (1280.0, 720.0);
const CLASSES: usize = 4;
/// (stride, anchors): yolov4.cfg's anchors on strides 8/16/32, half of the first three on 4.
const HEADS: [(f32, [(f32, f32); 3]); 4] = [
    (4.0, [(6.0, 8.0), (10.0, 18.0), (20.0, 14.0)]),
    (8.0, [(12.0, 16.0), (19.0, 36.0), (40.0, 28.0)]),
    (16.0, [(36.0, 75.0), (76.0, 55.0), (72.0, 146.0)]),
    (32.0, [(142.0, 110.0), (192.0, 243.0), (459.0, 401.0)]),
];

/// A box given in network pixels, stretched to the frame.
fn frame_box(cx: f32, cy: f32, w: f32, h: f32) -> BBox {
    let (sx, sy) = (IMAGE.0 / NET, IMAGE.1 / NET);
    BBox::from_center_size(cx * sx, cy * sy, w * sx, h * sy)
}

/// `n` candidates of the `clustered` or scattered family, from `seed`.
pub fn yolo_like(n: usize, clustered: bool, seed: u64) -> Vec<Candidate> {
    let mut r = Rng(seed);
    let mut out = Vec::with_capacity(n);
    let (objects, share) = if clustered {
        ((n / 250).clamp(4, 60), 8)
    } else {
        ((n / 400).clamp(4, 40), 3)
    };
    let per_object = n * share / 10 / objects;
    for _ in 0..objects {
        let size = 20.0 * 20.0f32.powf(r.next());
        let (w, h) = (size * r.range(0.6, 1.4), size * r.range(0.6, 1.8));
        let (cx, cy) = (r.range(0.0, NET), r.range(0.0, NET));
        let class = r.below(CLASSES);
        let peak = r.range(0.5, 1.0);
        for _ in 0..per_object {
            let (jx, jy) = (r.normal() * 0.12 * w, r.normal() * 0.12 * h);
            let (sw, sh) = ((r.normal() * 0.15).exp(), (r.normal() * 0.15).exp());
            let score = peak * r.next() * r.next();
            out.push(Candidate::new(
                frame_box(cx + jx, cy + jy, w * sw, h * sh),
                score,
                class,
            ));
        }
    }
    // Background: a head in proportion to its cell count, then one of its anchors.
    let cells: Vec<f32> = HEADS.iter().map(|(s, _)| (NET / s) * (NET / s)).collect();
    let total: f32 = cells.iter().sum();
    while out.len() < n {
        let mut pick = r.next() * total;
        let head = cells
            .iter()
            .position(|&c| {
                pick -= c;
                pick < 0.0
            })
            .unwrap_or(HEADS.len() - 1);
        let (aw, ah) = HEADS[head].1[r.below(3)];
        let (sw, sh) = ((r.normal() * 0.3).exp(), (r.normal() * 0.3).exp());
        let b = frame_box(r.range(0.0, NET), r.range(0.0, NET), aw * sw, ah * sh);
        out.push(Candidate::new(b, r.range(0.001, 0.05), r.below(CLASSES)));
    }
    out
}

/// The methods the benches run, by their bench names.
pub const METHODS: [(&str, NmsMethod); 6] = [
    ("greedy", NmsMethod::Greedy),
    ("darknet-greedynms", NmsMethod::DarknetGreedy),
    ("diou-beta1", NmsMethod::Diou { beta: 1.0 }),
    ("weighted-diou", NmsMethod::weighted_diou()),
    ("soft-gaussian", NmsMethod::SoftGaussian { sigma: 0.5 }),
    ("soft-linear", NmsMethod::SoftLinear),
];

/// The config of every bench: score threshold 0.001 (as for mAP, so nearly every candidate
/// takes part) and darknet's relative coordinates for the frame.
pub fn config(method: NmsMethod) -> NmsConfig {
    NmsConfig {
        method,
        score_threshold: 0.001,
        reference_size: Some(IMAGE),
        ..NmsConfig::default()
    }
}

/// The set of a bench: `n` candidates of the family, seeded by `n`.
pub fn candidates(n: usize, clustered: bool) -> Vec<Candidate> {
    yolo_like(n, clustered, 42 + n as u64)
}

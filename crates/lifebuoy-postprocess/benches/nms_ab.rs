//! One NMS set timed call by call, for comparing two builds of the crate on a noisy machine:
//! build this bench for each, copy the binaries aside, and run them in turn a few times each.
//! Prints the kept count, a hash of the output (every kept index, score and box: two builds
//! that decide alike print the same) and the minimum, 10th percentile and median of the calls.
//!
//! ```sh
//! cargo bench -p lifebuoy-postprocess --bench nms_ab -- clustered 10000 greedy 1500
//! ```
//!
//! Arguments: family (`clustered` | `scattered`), candidates, method (a name of `nms`'s
//! groups: `greedy`, `darknet-greedynms`, `diou-beta1`, `weighted-diou`, `soft-gaussian`,
//! `soft-linear`) and calls; the sets are `nms`'s (`common/mod.rs`).
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::hint::black_box;
use std::time::Instant;

use lifebuoy_postprocess::{NmsScratch, nms_into};

fn main() {
    // `cargo bench` passes `--bench`; the set's arguments are the others.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let arg = |i: usize, default: &str| args.get(i).cloned().unwrap_or_else(|| default.into());
    let family = arg(0, "clustered");
    let n: usize = arg(1, "10000").parse().expect("candidates: a number");
    let name = arg(2, "greedy");
    let calls: usize = arg(3, "1500").parse().expect("calls: a number");
    let (_, method) = common::METHODS
        .into_iter()
        .find(|(m, _)| *m == name)
        .unwrap_or_else(|| panic!("unknown method {name}"));
    let candidates = common::candidates(n, family == "clustered");
    let config = common::config(method);
    let mut scratch = NmsScratch::default();
    let mut out = Vec::new();
    let mut micros = Vec::with_capacity(calls.max(1));
    for _ in 0..calls.max(1) {
        let start = Instant::now();
        nms_into(black_box(&candidates), &config, &mut scratch, &mut out).unwrap();
        black_box(out.len());
        micros.push(start.elapsed().as_secs_f64() * 1e6);
    }
    let hash = out.iter().fold(0u64, |h, d| {
        let b = &d.bbox;
        [
            d.index as u64,
            u64::from(d.score.to_bits()),
            u64::from(b.xmin.to_bits()),
        ]
        .into_iter()
        .chain([b.ymin, b.xmax, b.ymax].map(|v| u64::from(v.to_bits())))
        .fold(h, |h, v| (h ^ v).wrapping_mul(0x0000_0100_0000_01b3))
    });
    micros.sort_by(f64::total_cmp);
    let at = |q: usize| micros[(micros.len() - 1) * q / 100];
    println!(
        "{family} {n} {name}: {} kept, hash {hash:016x}, min {:.1} p10 {:.1} median {:.1} us",
        out.len(),
        at(0),
        at(10),
        at(50)
    );
}

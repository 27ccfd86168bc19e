//! NMS on YOLO-like candidate sets of 1k, 10k and 100k boxes, one thread (the sets: see
//! `common/mod.rs`). For comparing two builds of the crate, `nms_ab` times one set in a form
//! that alternating runs can compare.
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use criterion::{BenchmarkId, Criterion, Throughput, black_box, criterion_group, criterion_main};
use lifebuoy_postprocess::{NmsScratch, nms_into};

fn bench(c: &mut Criterion) {
    for (family, clustered) in [("clustered", true), ("scattered", false)] {
        for n in [1_000, 10_000, 100_000] {
            let cands = common::candidates(n, clustered);
            let mut group = c.benchmark_group(format!("nms/{family}/{n}"));
            group.throughput(Throughput::Elements(n as u64));
            if n >= 100_000 {
                group.sample_size(10);
            }
            for (name, method) in common::METHODS {
                let config = common::config(method);
                let mut scratch = NmsScratch::default();
                let mut out = Vec::new();
                let mut reported = false;
                group.bench_function(BenchmarkId::new(name, n), |b| {
                    // Only runs when the benchmark is selected.
                    if !reported {
                        nms_into(&cands, &config, &mut scratch, &mut out).unwrap();
                        eprintln!("nms/{family}/{n}/{name}: {} of {n} kept", out.len());
                        reported = true;
                    }
                    b.iter(|| {
                        nms_into(black_box(&cands), &config, &mut scratch, &mut out).unwrap();
                        black_box(out.len())
                    });
                });
            }
            group.finish();
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);

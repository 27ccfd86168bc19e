//! Burn's CPU backends on YOLOv4 layers: burn-flex (the default) against the deprecated
//! burn-ndarray, through Burn's own `conv2d`, `max_pool2d` and a composed Mish — and, on
//! flex, lifebuoy's fused conv block. The measurement behind the choice of flex as default.
//!
//! `cargo bench --bench backends --features ndarray`
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use burn::tensor::module::{conv2d, max_pool2d};
use burn::tensor::ops::{ConvOptions, MaxPoolOptions};
use burn::tensor::{Device, Tensor, TensorData};
use criterion::{Criterion, criterion_group, criterion_main};
use lifebuoy::core::darknet::Activation;
use lifebuoy::core::darknet::random::uniform_f32;
use lifebuoy::core::nn::activation::composed;
use lifebuoy::core::nn::{ConvBlock, ConvBlockConfig};

fn tensor(shape: [usize; 4], device: &Device) -> Tensor<4> {
    Tensor::from_data(
        TensorData::new(uniform_f32(1, shape.iter().product()), shape),
        device,
    )
}

fn backends(c: &mut Criterion) {
    #[allow(deprecated)]
    let devices = [("flex", Device::flex()), ("ndarray", Device::ndarray())];
    // (name, in, out, kernel, stride, side): yolov4 416 layers 1, 29, 104 and 106.
    let layers = [
        ("conv 3x3/2 32->64 @416", 32, 64, 3, 2, 416),
        ("conv 3x3 128->128 @52", 128, 128, 3, 1, 52),
        ("conv 1x1 1024->1024 @13", 1024, 1024, 1, 1, 13),
        ("conv 3x3 512->1024 @13", 512, 1024, 3, 1, 13),
    ];
    let mut group = c.benchmark_group("backends");
    group.sample_size(10);
    for (name, cin, cout, k, s, side) in layers {
        for (backend, device) in &devices {
            let x = tensor([1, cin, side, side], device);
            let w = tensor([cout, cin, k, k], device);
            let b = Tensor::<1>::zeros([cout], device);
            let options = ConvOptions::new([s, s], [k / 2, k / 2], [1, 1], 1);
            group.bench_function(format!("{name} burn conv2d {backend}"), |bench| {
                bench.iter(|| {
                    conv2d(x.clone(), w.clone(), Some(b.clone()), options.clone()).into_data()
                })
            });
        }
        let device = Device::flex();
        let block: ConvBlock =
            ConvBlockConfig::same(cin, cout, k, s, Activation::Mish).init(&device);
        let x = tensor([1, cin, side, side], &device);
        group.bench_function(
            format!("{name} + mish, lifebuoy fused block flex"),
            |bench| bench.iter(|| block.forward(x.clone()).into_data()),
        );
    }
    for (backend, device) in &devices {
        let x = tensor([1, 64, 208, 208], device);
        group.bench_function(
            format!("mish (composed tensor ops) 64x208x208 {backend}"),
            |bench| bench.iter(|| composed(x.clone(), Activation::Mish).into_data()),
        );
        let x = tensor([1, 512, 13, 13], device);
        group.bench_function(
            format!("SPP max-pools 5/9/13 on 512x13x13 {backend}"),
            |bench| {
                bench.iter(|| {
                    for size in [5, 9, 13] {
                        let p = size / 2;
                        let _ = max_pool2d(
                            x.clone(),
                            MaxPoolOptions::new([size, size])
                                .with_stride([1, 1])
                                .with_padding([p, p]),
                        )
                        .into_data();
                    }
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, backends);
criterion_main!(benches);

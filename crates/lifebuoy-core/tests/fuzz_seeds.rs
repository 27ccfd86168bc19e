//! Writes the committed fuzz seeds of lifebuoy-core's targets into `fuzz/seeds/<target>/`:
//! `cargo test -p lifebuoy-core --test fuzz_seeds -- --ignored`. Seeds are small synthetic
//! files (no copy of `../shared`, which `fuzz/seed.sh` adds to the local corpus instead).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

#[path = "hostile/harness.rs"]
mod harness;

#[path = "hostile/png.rs"]
mod png;

use std::path::{Path, PathBuf};

use lifebuoy_core::darknet::NetworkSpec;
use lifebuoy_core::darknet::random::random_weights_file;
use lifebuoy_core::npy::write_npy;

/// A cfg with every layer kind the parser knows, 32 x 16 input.
pub const ALL_KINDS_CFG: &str = "[net]\nwidth=32\nheight=16\nchannels=3\n\
[convolutional]\nbatch_normalize=1\nfilters=8\nsize=3\nstride=2\npad=1\nactivation=leaky\n\
[maxpool]\nsize=2\nstride=2\n\
[upsample]\nstride=2\n\
[route]\nlayers=-1,0\n\
[route]\nlayers=3\ngroups=2\ngroup_id=1\n\
[shortcut]\nfrom=-3\nactivation=linear\n\
[avgpool]\n\
[scale_channels]\nfrom=-2\n\
[sam]\nfrom=-3\n\
[activation]\nactivation=mish\n\
[dropout]\nprobability=.1\n\
[upsample]\nstride=-2\n\
[convolutional]\nfilters=21\nsize=1\ngroups=1\ndilation=1\nactivation=swish\n\
[yolo]\nmask=0,1,2\nanchors=1,2,3,4,5,6,7,8\nnum=4\nclasses=2\nnms_kind=greedynms\nscale_x_y=1.05\n";

fn seeds_dir(target: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/seeds")
        .join(target);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write(target: &str, name: &str, bytes: &[u8]) {
    std::fs::write(seeds_dir(target).join(name), bytes).unwrap();
}

#[test]
fn all_kinds_cfg_parses() {
    NetworkSpec::from_cfg(ALL_KINDS_CFG).unwrap();
}

#[test]
#[ignore = "writes fuzz/seeds; run by hand"]
fn write_fuzz_seeds() {
    let cfgs = [
        ("all_kinds.cfg", ALL_KINDS_CFG),
        ("weights_target.cfg", harness::WEIGHTS_CFG),
        (
            "letterbox.cfg",
            "[net]\nwidth=8\nheight=8\nchannels=3\nletter_box=1\n\
             [convolutional]\nfilters=18\nsize=3\npad=1\ndilation=2\nactivation=relu6\n\
             [yolo]\nmask=0,1,2\nanchors=1,1,2,2,3,3\nnum=3\nclasses=1\nnew_coords=1\n",
        ),
    ];
    for (name, text) in cfgs {
        write("cfg", name, text.as_bytes());
        write("cfg_forward", name, text.as_bytes());
        let spec = NetworkSpec::from_cfg(text).unwrap();
        let weights = random_weights_file(&spec, 7);
        for flags in [0u8, 1] {
            let mut input = vec![flags];
            input.extend_from_slice(&(text.len() as u16).to_le_bytes());
            input.extend_from_slice(text.as_bytes());
            input.extend_from_slice(&weights);
            write("cfg_weights", &format!("{name}.{flags}.bin"), &input);
        }
    }
    let spec = NetworkSpec::from_cfg(harness::WEIGHTS_CFG).unwrap();
    let weights = random_weights_file(&spec, 1);
    assert_eq!(weights.len(), harness::WEIGHTS_LEN);
    write("weights", "valid.weights", &weights);
    let mut narrow = weights.clone();
    narrow[4..8].copy_from_slice(&1i32.to_le_bytes());
    narrow.drain(16..20);
    write("weights", "version_0_1.weights", &narrow);
    write("weights", "truncated.weights", &weights[..500]);

    // Images: every PNG colour type and bit depth, and JPEGs, each behind the 3-byte prefix
    // of the `image` target (network 16 x 12, stretch; 20 x 20, letterbox).
    let plte = png::chunk(b"PLTE", &[255, 0, 0, 0, 255, 0, 0, 0, 255, 9, 9, 9]);
    let pngs: Vec<(&str, Vec<u8>)> = vec![
        (
            "grey1",
            png::png(
                &png::ihdr(7, 5, 1, 0),
                &[],
                &png::rows(5, 1, |r, _| 0x5a ^ r as u8),
            ),
        ),
        (
            "grey8",
            png::png(
                &png::ihdr(7, 5, 8, 0),
                &[],
                &png::rows(5, 7, |r, b| (r * 40 + b) as u8),
            ),
        ),
        (
            "grey16",
            png::png(
                &png::ihdr(7, 5, 16, 0),
                &[],
                &png::rows(5, 14, |r, b| (r * 9 + b) as u8),
            ),
        ),
        (
            "greya8",
            png::png(
                &png::ihdr(7, 5, 8, 4),
                &[],
                &png::rows(5, 14, |r, b| (r + b * 17) as u8),
            ),
        ),
        (
            "rgb8",
            png::png(
                &png::ihdr(7, 5, 8, 2),
                &[],
                &png::rows(5, 21, |r, b| (r * 31 + b * 7) as u8),
            ),
        ),
        (
            "rgb16",
            png::png(
                &png::ihdr(7, 5, 16, 2),
                &[],
                &png::rows(5, 42, |r, b| (r * 3 + b * 5) as u8),
            ),
        ),
        (
            "rgba8",
            png::png(
                &png::ihdr(7, 5, 8, 6),
                &[],
                &png::rows(5, 28, |r, b| (r + b) as u8),
            ),
        ),
        (
            "rgba16",
            png::png(
                &png::ihdr(7, 5, 16, 6),
                &[],
                &png::rows(5, 56, |r, b| (r ^ b) as u8),
            ),
        ),
        (
            "palette4",
            png::png(
                &png::ihdr(7, 5, 4, 3),
                std::slice::from_ref(&plte),
                &png::rows(5, 4, |_, b| (b % 4) as u8 * 0x11),
            ),
        ),
        (
            "palette8",
            png::png(
                &png::ihdr(7, 5, 8, 3),
                &[plte],
                &png::rows(5, 7, |r, b| ((r + b) % 4) as u8),
            ),
        ),
        (
            "wide",
            png::png(
                &png::ihdr(300, 1, 8, 0),
                &[],
                &png::rows(1, 300, |_, b| b as u8),
            ),
        ),
    ];
    let mut jpegs = Vec::new();
    for (name, image) in [
        (
            "rgb",
            image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(23, 17, |x, y| {
                image::Rgb([(x * 11) as u8, (y * 15) as u8, ((x + y) * 5) as u8])
            })),
        ),
        (
            "grey",
            image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(9, 30, |x, y| {
                image::Luma([(x * y) as u8])
            })),
        ),
    ] {
        let mut bytes = Vec::new();
        image
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Jpeg,
            )
            .unwrap();
        jpegs.push((name, bytes));
    }
    for (name, bytes) in pngs.iter().chain(&jpegs) {
        for (prefix, tag) in [([15u8, 11, 0], "stretch"), ([19, 19, 1], "letterbox")] {
            let mut input = prefix.to_vec();
            input.extend_from_slice(bytes);
            let ext = if jpegs.iter().any(|(n, _)| n == name) {
                "jpg"
            } else {
                "png"
            };
            write("image", &format!("{name}.{tag}.{ext}.bin"), &input);
        }
    }

    for (name, shape) in [
        ("scalar", vec![]),
        ("empty", vec![0]),
        ("vector", vec![5]),
        ("head", vec![1, 18, 4, 4]),
    ] {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n).map(|i| i as f32 * 0.5 - 3.0).collect();
        write("npy", &format!("{name}.npy"), &write_npy(&shape, &data));
    }
}

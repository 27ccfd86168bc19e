//! Depthwise convolution on blocks of 16 channels with AVX-512.
//!
//! The plane-at-a-time kernel in [`super::cpu_conv`] fills 16-column registers with one
//! channel's output row: on the narrow maps of a small model's last stages (yolo-fastest-1.1's
//! 224 x 10 x 10 and 136 x 20 x 20 layers) most of each vector is past the row's end, and the
//! per-plane set-up outweighs the arithmetic (224 x 10 x 10 took 32 us on one Zen 4 core, about
//! 470 cycles a plane of 100 outputs; 20 us this way). Here a job transposes the input rows of
//! 16 channels into a padded band of pixels, each pixel one register of its 16 channels (a 16 x
//! 16 transpose per 16 pixels), takes every output pixel as `k * k` fused multiply-adds of whole
//! registers, and transposes the band's outputs back into the 16 planes: the bias, then the
//! taps in `(ky, kx)` order, fused, then darknet's leaky where it is asked for (the plane
//! kernel's sums in another order, equal to a few roundings). Only small output planes go this
//! way (see [`MAX_PIXELS`]).

use std::arch::x86_64::*;
use std::cell::RefCell;

use rayon::prelude::*;

use crate::darknet::Activation;
use crate::nn::buffers::buffer;
use crate::nn::cpu::activate_slice;
use crate::nn::cpu_conv::{
    ConvGeometry, OutPtr, depthwise_operands_fit, fused_leaky, leaky_avx512,
};

/// Channels per block: one AVX-512 register of f32.
const LANES: usize = 16;

/// Jobs a layer is cut into at least (blocks of channels times bands of output rows), so that
/// two to four threads share a layer of a few channel blocks evenly.
const MIN_JOBS: usize = 8;

/// Output pixels accumulated at once along a row (independent FMA chains).
const PIXELS: usize = 8;

/// Per-thread buffers: the padded input band and the band's output rows, a register (16
/// channels) per pixel (so every pixel is one aligned 64-byte load or store).
#[derive(Default)]
struct Scratch {
    band: Vec<__m512>,
    outs: Vec<__m512>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// Output planes of at most this many pixels go in blocks of channels. On larger ones the
/// plane kernel's set-up is a small part of a plane, and the two transposes cost more than it
/// (one Zen 4 core, yolo-fastest-1.1: 48 x 40 x 40 took 47 us blocked, 35 by planes; 136 x 20
/// x 20 37 and 36; 224 x 10 x 10 20 and 32).
const MAX_PIXELS: usize = 20 * 20;

/// Whether [`depthwise_into`] takes a layer of `channels` channels and `g` on this CPU:
/// AVX-512F, output planes of at most [`MAX_PIXELS`], and blocks of 16 at least three quarters
/// full (24 channels in two blocks: yes; 8: no).
fn applies(channels: usize, g: &ConvGeometry) -> bool {
    let filled = channels * 4 >= channels.div_ceil(LANES) * LANES * 3;
    channels >= LANES
        && filled
        && g.out_h.saturating_mul(g.out_w) <= MAX_PIXELS
        && std::arch::is_x86_feature_detected!("avx512f")
}

/// [`super::cpu_conv::depthwise_into`] on blocks of 16 channels (same contract): `input` is
/// `planes` planes of `in_h x in_w`, plane `p` of channel `p % channels`, `weight` `[channels,
/// 1, k, k]`, `bias` `[channels]`. `None`, before any work, where [`applies`] does not or the
/// operands disagree with the geometry.
pub(super) fn depthwise_into(
    input: &[f32],
    planes: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
) -> Option<Vec<f32>> {
    let channels = bias.len();
    if !applies(channels, g) || !depthwise_operands_fit(input, planes, g, weight, bias) {
        return None;
    }
    let (in_len, out_len) = (g.in_h * g.in_w, g.out_h * g.out_w);
    let total = planes.checked_mul(out_len)?;
    if total == 0 {
        return Some(Vec::new());
    }
    let (leaky, activation) = fused_leaky(activation);
    let images = planes / channels;
    let blocks = channels.div_ceil(LANES);
    let bands = MIN_JOBS.div_ceil(images * blocks).clamp(1, g.out_h);
    let band_rows = g.out_h.div_ceil(bands);
    let bands = g.out_h.div_ceil(band_rows);
    let mut out = buffer(total);
    let base = OutPtr(out.as_mut_ptr());
    (0..images * blocks * bands)
        .into_par_iter()
        .for_each(|job| {
            let (image, block, band) = (job / (blocks * bands), job / bands % blocks, job % bands);
            let c0 = block * LANES;
            let job = Job {
                g,
                channels: c0..(c0 + LANES).min(channels),
                rows: band * band_rows..((band + 1) * band_rows).min(g.out_h),
                leaky,
            };
            let first_plane = image * channels + c0;
            let src = &input[first_plane * in_len..(first_plane + job.channels.len()) * in_len];
            SCRATCH.with_borrow_mut(|scratch| {
                // SAFETY: AVX-512F (`applies`); the planes of this image and block, rows
                // `job.rows`, are written by this job alone (jobs are distinct (image, block, band)
                // triples) and lie inside `out` (its `planes * out_len` floats).
                unsafe {
                    band_avx512(
                        &job,
                        src,
                        (weight, bias),
                        base.offset(first_plane * out_len),
                        scratch,
                    )
                }
            });
            if activation != Activation::Linear {
                for c in 0..job.channels.len() {
                    // SAFETY: rows `job.rows` of this job's plane c, written just above, and
                    // nobody else's.
                    let rows = unsafe {
                        std::slice::from_raw_parts_mut(
                            base.offset((first_plane + c) * out_len + job.rows.start * g.out_w)
                                .0,
                            job.rows.len() * g.out_w,
                        )
                    };
                    activate_slice(rows, activation);
                }
            }
        });
    // SAFETY: the jobs cover every (image, block, band), and each wrote every output of its
    // planes' rows.
    unsafe { out.set_len(total) };
    Some(out)
}

/// One job: output rows `rows` of the channels `channels` (at most 16) of one image.
struct Job<'a> {
    g: &'a ConvGeometry,
    channels: std::ops::Range<usize>,
    rows: std::ops::Range<usize>,
    leaky: bool,
}

/// Lanes `0..n` (`n <= 16`).
fn lanes(n: usize) -> __mmask16 {
    ((1u32 << n.min(LANES)) - 1) as u16
}

/// Computes one [`Job`]: `src` holds the job's `channels.len()` input planes, `out` points to
/// the first of its output planes (`out_h * out_w` floats apart), of which it writes rows
/// `job.rows`. The band's input rows, and then its output rows, are contiguous in each plane,
/// so both transposes take 16 consecutive pixels of that run at a time, across row ends (a
/// 10-wide map fills whole registers too).
///
/// # Safety
/// The CPU must support AVX-512F; `job.channels` at most 16 channels of `weight` and `bias`
/// (`[channels, 1, k, k]`, `[channels]`), `src` as many planes of `in_h x in_w`; `out` writable
/// at rows `job.rows` of as many planes of `out_h x out_w`.
#[target_feature(enable = "avx512f")]
unsafe fn band_avx512(
    job: &Job,
    src: &[f32],
    (weight, bias): (&[f32], &[f32]),
    out: OutPtr,
    scratch: &mut Scratch,
) {
    let g = job.g;
    let (k, p, [sy, sx]) = (g.k, g.pad, g.stride);
    let (in_len, n_c) = (g.in_h * g.in_w, job.channels.len());
    assert!(n_c <= LANES && src.len() >= n_c * in_len);
    let padded_w = g.in_w + 2 * p;
    // Padded rows top .. top + local_rows; padded row y + p holds image row y.
    let top = job.rows.start * sy;
    let local_rows = (job.rows.len() - 1) * sy + k;
    let Scratch { band, outs } = scratch;
    let zero = _mm512_setzero_ps();
    band.resize(local_rows * padded_w, zero);
    outs.resize(job.rows.len() * g.out_w, zero);

    // Padding: whole rows above and below the image, the columns left and right of it.
    let y_lo = top.saturating_sub(p).min(g.in_h);
    let y_hi = (top + local_rows).saturating_sub(p).min(g.in_h);
    for ly in 0..local_rows {
        let dst = &mut band[ly * padded_w..(ly + 1) * padded_w];
        if (y_lo..y_hi).contains(&(top + ly).wrapping_sub(p)) {
            dst[..p].fill(zero);
            dst[p + g.in_w..].fill(zero);
        } else {
            dst.fill(zero);
        }
    }
    // Image rows y_lo..y_hi, 16 pixels of the run at a time.
    let (end, mut at) = (y_hi * g.in_w, y_lo * g.in_w);
    let (mut y, mut x) = (y_lo, 0);
    while at < end {
        let n = (end - at).min(LANES);
        let channel_runs: [__m512; LANES] = std::array::from_fn(|c| {
            if c < n_c {
                // SAFETY: plane c's floats at..at + n (end <= in_len); the mask keeps the load
                // to them.
                unsafe { _mm512_maskz_loadu_ps(lanes(n), src.as_ptr().add(c * in_len + at)) }
            } else {
                _mm512_setzero_ps()
            }
        });
        for pixel in transpose(channel_runs).iter().take(n) {
            // Padded row y + p - top < local_rows (y < y_hi), pixel p + x < padded_w.
            band[(y + p - top) * padded_w + p + x] = *pixel;
            x += 1;
            if x == g.in_w {
                (y, x) = (y + 1, 0);
            }
        }
        at += n;
    }

    // Each tap's 16 weights and the bias, zeros past n_c.
    let taps: Vec<__m512> = (0..k * k)
        .map(|t| {
            let w: [f32; LANES] = std::array::from_fn(|c| {
                if c < n_c {
                    weight[(job.channels.start + c) * k * k + t]
                } else {
                    0.0
                }
            });
            // SAFETY: 16 floats.
            unsafe { _mm512_loadu_ps(w.as_ptr()) }
        })
        .collect();
    let bias: [f32; LANES] = std::array::from_fn(|c| {
        if c < n_c {
            bias[job.channels.start + c]
        } else {
            0.0
        }
    });
    // SAFETY: 16 floats.
    let bias = unsafe { _mm512_loadu_ps(bias.as_ptr()) };

    for i in 0..job.rows.len() {
        let rows = &band[i * sy * padded_w..];
        let row = &mut outs[i * g.out_w..(i + 1) * g.out_w];
        let (geometry, weights) = ((padded_w, sx, k), (&taps[..], bias));
        // SAFETY: AVX-512F (this function's); `rows` holds the k padded rows output row oy
        // reads (local_rows = (rows - 1) * sy + k), `row` its out_w pixels.
        unsafe {
            match (k, sx) {
                (3, 1) => row_avx512::<3, 1>(rows, geometry, weights, job.leaky, row),
                (3, 2) => row_avx512::<3, 2>(rows, geometry, weights, job.leaky, row),
                (5, 1) => row_avx512::<5, 1>(rows, geometry, weights, job.leaky, row),
                (5, 2) => row_avx512::<5, 2>(rows, geometry, weights, job.leaky, row),
                _ => row_avx512::<0, 0>(rows, geometry, weights, job.leaky, row),
            }
        }
    }

    // The band's outputs back into the planes, 16 pixels of the run at a time.
    let (first, count) = (job.rows.start * g.out_w, job.rows.len() * g.out_w);
    for at in (0..count).step_by(LANES) {
        let n = (count - at).min(LANES);
        let pixels: [__m512; LANES] =
            std::array::from_fn(|j| if j < n { outs[at + j] } else { zero });
        for (c, v) in transpose(pixels).iter().enumerate().take(n_c) {
            // SAFETY: (the caller guarantees) plane c's outputs first + at .. + n, inside rows
            // `job.rows`, are this job's to write; the mask keeps the store to them.
            unsafe {
                let to = out.0.add(c * g.out_h * g.out_w + first + at);
                if n == LANES {
                    _mm512_storeu_ps(to, *v);
                } else {
                    _mm512_mask_storeu_ps(to, lanes(n), *v);
                }
            }
        }
    }
}

/// Output pixels `ox..ox + P` of one row into `row`: `bias`, then for each tap in `(ky, kx)`
/// order its weights times the band's pixel `(ky, (ox + i) * sx + kx)`, fused; then leaky
/// where asked. `K` and `SX` are the kernel size and column stride where known at compile
/// time (0: read from `geometry`): then each padded row's pixels are loaded once for all the
/// taps and outputs that read them (a stride-1 3 x 3 block of 8: 10 loads a row for 24
/// multiply-adds).
///
/// # Safety
/// The CPU must support AVX-512F; `rows` holds `k` padded rows of `padded_w` pixels from its
/// start, `ox + P <= out_w` with `(out_w - 1) * sx + k <= padded_w`, `taps` holds `k * k`
/// registers and `row` at least `ox + P` pixels (slicing checks all of them).
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn pixels_avx512<const P: usize, const K: usize, const SX: usize>(
    rows: &[__m512],
    ox: usize,
    (padded_w, sx, k): (usize, usize, usize),
    (taps, bias): (&[__m512], __m512),
    leaky: bool,
    row: &mut [__m512],
) {
    let k = if K > 0 { K } else { k };
    let sx = if SX > 0 { SX } else { sx };
    let mut acc = [bias; P];
    let taps = &taps[..k * k];
    for ky in 0..k {
        let start = ky * padded_w + ox * sx;
        let pixels = &rows[start..start + (P - 1) * sx + k];
        for kx in 0..k {
            let w = taps[ky * k + kx];
            for (i, a) in acc.iter_mut().enumerate() {
                *a = _mm512_fmadd_ps(w, pixels[i * sx + kx], *a);
            }
        }
    }
    for (d, a) in row[ox..ox + P].iter_mut().zip(acc) {
        *d = if leaky { leaky_avx512(a) } else { a };
    }
}

/// A band's output row in blocks of [`PIXELS`], then one pixel at a time, with `K` and `SX`
/// as [`pixels_avx512`] takes them.
///
/// # Safety
/// As [`pixels_avx512`]'s, for every pixel of a row of `out_w`.
#[target_feature(enable = "avx512f")]
unsafe fn row_avx512<const K: usize, const SX: usize>(
    rows: &[__m512],
    geometry: (usize, usize, usize),
    weights: (&[__m512], __m512),
    leaky: bool,
    row: &mut [__m512],
) {
    let out_w = row.len();
    let mut ox = 0;
    while ox + PIXELS <= out_w {
        // SAFETY: (the caller guarantees) pixels ox.. + PIXELS of the row.
        unsafe { pixels_avx512::<PIXELS, K, SX>(rows, ox, geometry, weights, leaky, row) };
        ox += PIXELS;
    }
    while ox < out_w {
        // SAFETY: as above, one pixel.
        unsafe { pixels_avx512::<1, K, SX>(rows, ox, geometry, weights, leaky, row) };
        ox += 1;
    }
}

/// The 16 x 16 transpose: lane `i` of output `j` is lane `j` of input `i`.
#[target_feature(enable = "avx512f")]
#[inline]
fn transpose(r: [__m512; LANES]) -> [__m512; LANES] {
    // Pairs of rows interleaved by 32 bits, then by 64: b[4 * i + c] holds, in its 128-bit
    // lane l, column 4 * l + c of rows 4 * i .. 4 * i + 4.
    let a: [__m512; LANES] = std::array::from_fn(|i| {
        let (x, y) = (r[i & !1], r[i | 1]);
        if i % 2 == 0 {
            _mm512_unpacklo_ps(x, y)
        } else {
            _mm512_unpackhi_ps(x, y)
        }
    });
    let b: [__m512; LANES] = std::array::from_fn(|i| {
        let (group, c) = (i / 4 * 4, i % 4);
        let (x, y) = (
            _mm512_castps_pd(a[group + c / 2]),
            _mm512_castps_pd(a[group + c / 2 + 2]),
        );
        _mm512_castpd_ps(if c % 2 == 0 {
            _mm512_unpacklo_pd(x, y)
        } else {
            _mm512_unpackhi_pd(x, y)
        })
    });
    // Output 4 * l + c gathers lane l of b[c], b[4 + c], b[8 + c], b[12 + c].
    let mut out = [_mm512_setzero_ps(); LANES];
    for c in 0..4 {
        let low = _mm512_shuffle_f32x4::<0x44>(b[c], b[4 + c]);
        let high = _mm512_shuffle_f32x4::<0xEE>(b[c], b[4 + c]);
        let low2 = _mm512_shuffle_f32x4::<0x44>(b[8 + c], b[12 + c]);
        let high2 = _mm512_shuffle_f32x4::<0xEE>(b[8 + c], b[12 + c]);
        out[c] = _mm512_shuffle_f32x4::<0x88>(low, low2);
        out[4 + c] = _mm512_shuffle_f32x4::<0xDD>(low, low2);
        out[8 + c] = _mm512_shuffle_f32x4::<0x88>(high, high2);
        out[12 + c] = _mm512_shuffle_f32x4::<0xDD>(high, high2);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_equal_the_plane_kernel() {
        use crate::nn::cpu_conv::depthwise_planes_into;
        if !std::arch::is_x86_feature_detected!("avx512f") {
            return;
        }
        // (images, channels, k, stride, pad, h, w, activation): partial blocks (24, 45, 136
        // channels), rows of 1-47 pixels (tails of the 8-pixel and 16-pixel steps), strides
        // 1-3 and unequal ones, pads 0-3, kernels 1-7, more bands than rows, and every
        // activation path (leaky in the stores, the others after).
        for (images, c, k, s, pad, h, w, act) in [
            (1, 16, 3, [1, 1], 1, 10, 10, Activation::Leaky),
            (2, 24, 3, [1, 1], 1, 9, 17, Activation::Linear),
            (1, 45, 5, [1, 1], 2, 13, 30, Activation::Leaky),
            (1, 136, 3, [1, 1], 1, 20, 20, Activation::Leaky),
            (1, 32, 3, [2, 2], 1, 40, 40, Activation::Leaky),
            (1, 96, 3, [2, 2], 1, 19, 21, Activation::Relu),
            (1, 16, 3, [2, 1], 0, 8, 47, Activation::Mish),
            (1, 16, 5, [1, 3], 3, 6, 16, Activation::Linear),
            (1, 16, 1, [1, 1], 0, 3, 1, Activation::Leaky),
            (1, 16, 7, [1, 1], 3, 2, 5, Activation::Leaky),
            (3, 16, 3, [3, 3], 1, 1, 1, Activation::Leaky),
        ] {
            let g = ConvGeometry::new(1, h, w, 1, k, s, pad).unwrap_or_else(|| unreachable!());
            let v = |seed, n: usize| -> Vec<f32> {
                crate::darknet::random::uniform_f32(seed, n)
                    .iter()
                    .map(|x| x - 0.5)
                    .collect()
            };
            let (x, weight, bias) = (v(5, images * c * h * w), v(6, c * k * k), v(7, c));
            let planes = images * c;
            let Some(blocked) = depthwise_into(&x, planes, &g, &weight, &bias, act) else {
                panic!("c{c} k{k} s{s:?}: the blocked kernel declined");
            };
            let Some(reference) = depthwise_planes_into(&x, planes, &g, &weight, &bias, act) else {
                unreachable!()
            };
            // The same fused multiply-adds in another order ((ky, kx) here, (kx, ky) there):
            // a few float roundings of sums of at most 49 terms of magnitude below 1.
            let worst = lifebuoy_test_support::max_rel_diff(&blocked, &reference);
            assert!(
                worst <= 1e-6,
                "c{c} k{k} s{s:?} pad {pad} {h}x{w} {act:?}: {worst}"
            );
        }
    }

    #[test]
    fn declines_what_it_does_not_cover() {
        let g = ConvGeometry::new(1, 4, 4, 1, 3, [1, 1], 1).unwrap_or_else(|| unreachable!());
        let ok = |planes: usize, c: usize, x: usize, w: usize| {
            depthwise_into(
                &vec![0.0; x],
                planes,
                &g,
                &vec![0.0; w],
                &vec![0.0; c],
                Activation::Leaky,
            )
            .is_some()
        };
        if std::arch::is_x86_feature_detected!("avx512f") {
            assert!(ok(16, 16, 16 * 16, 16 * 9));
        }
        // Too few channels for a block, blocks under three quarters full, operands that
        // disagree with the geometry.
        assert!(!ok(8, 8, 8 * 16, 8 * 9));
        assert!(!ok(17, 17, 17 * 16, 17 * 9));
        assert!(!ok(16, 16, 16 * 16 - 1, 16 * 9));
        assert!(!ok(16, 16, 16 * 16, 16 * 9 + 1));
        assert!(!ok(24, 16, 24 * 16, 16 * 9));
        // Output planes over 400 pixels go by planes.
        let big = ConvGeometry::new(1, 21, 20, 1, 3, [1, 1], 1).unwrap_or_else(|| unreachable!());
        let n = 16 * 21 * 20;
        let x = vec![0.0; n];
        assert!(depthwise_into(&x, 16, &big, &[0.0; 144], &[0.0; 16], Activation::Leaky).is_none());
        let bad = ConvGeometry { out_h: 5, ..g };
        assert!(
            depthwise_into(
                &[0.0; 256],
                16,
                &bad,
                &[0.0; 144],
                &[0.0; 16],
                Activation::Leaky
            )
            .is_none()
        );
    }

    #[test]
    fn transpose_moves_every_lane() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            return;
        }
        let m: Vec<f32> = (0..256).map(|i| i as f32).collect();
        #[target_feature(enable = "avx512f")]
        fn run(m: &[f32]) -> Vec<f32> {
            // SAFETY: 16 rows of 16 floats.
            let rows = std::array::from_fn(|i| unsafe { _mm512_loadu_ps(m[i * 16..].as_ptr()) });
            let mut out = vec![0.0; 256];
            for (j, v) in transpose(rows).iter().enumerate() {
                // SAFETY: 16 floats.
                unsafe { _mm512_storeu_ps(out[j * 16..].as_mut_ptr(), *v) };
            }
            out
        }
        // SAFETY: AVX-512F was detected above.
        let t = unsafe { run(&m) };
        for i in 0..16 {
            for j in 0..16 {
                assert_eq!(t[j * 16 + i], m[i * 16 + j], "row {i} column {j}");
            }
        }
    }
}

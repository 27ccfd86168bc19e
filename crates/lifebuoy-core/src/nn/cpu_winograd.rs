//! Stride-1 3x3 convolutions by Winograd's minimal filtering F(2x2, 3x3) (Lavin and Gray,
//! "Fast Algorithms for Convolutional Neural Networks", 2016).
//!
//! Each 2 x 2 block of output positions ("tile") is computed from the 4 x 4 block of input
//! around it: `Y = Aᵀ [ Σ_c (G g_c Gᵀ) ⊙ (Bᵀ d_c B) ] A`, where `g_c` is the 3 x 3 kernel of input
//! channel `c` and `d_c` its 4 x 4 input block. For each of the 16 positions `ξ` of the
//! transformed 4 x 4 blocks, the sum over channels is a GEMM: `M_ξ (out_c x tiles) =
//! U_ξ (out_c x in_c) · V_ξ (in_c x tiles)`. That is 16 multiplications per tile and channel
//! pair where the direct (im2col) convolution takes 36: 2.25 times fewer, for a few additions
//! in the transforms. The transform matrices hold only 0, ±1 and ±1/2, so the transforms round
//! like a few additions: measured against the convolution's definition in f64, its error is
//! that of the im2col path (the unit tests hold both to the same bound), and OpenCV's heads are
//! matched as closely (`tests/opencv_parity.rs`, with a fixture large enough for this path).
//!
//! The work is divided as the im2col path divides its tiles of positions: jobs of consecutive
//! tiles (and, on small maps, blocks of output channels). A job transforms its tiles' inputs
//! into a per-thread buffer sized for L2, then, for each block of 6 output channels, runs the
//! 16 products in a 6 x 16 register-blocked AVX2 kernel (6 x 64 and 6 x 32 AVX-512 blocks
//! where the CPU has AVX-512F, the same sums in the same order) and transforms them into the NCHW
//! output, bias and activation included, while they are in cache. The weights are transformed
//! on every call (nothing is cached beside the block's own weights, so the memory use is that
//! of the im2col path and a changed weight tensor is never stale), which is why the path is
//! taken only where the products amortise that (see [`applies`]). Elsewhere, on CPUs without
//! AVX2 and FMA and on other architectures, the im2col path serves.
//!
//! In [`crate::nn::Precision::Bf16`] on AVX-512 BF16 ([`conv_into_bf16`]) the same transforms
//! run in f32 around bf16 products: each job rounds its transformed inputs `V_ξ` to bf16 pairs
//! of channels, the transformed kernels `U_ξ` are rounded once (made on a block's first
//! Winograd pass and kept with its bf16 weights), and the 16 products are `vdpbf16ps` dot
//! products in 6 x 64 register blocks, summed in f32. That is 2.25 times fewer products than
//! the direct bf16 tiles for the same accuracy on whole networks (the heads of yolov4, its
//! 4-head variant and yolov4-tiny with random weights: relative RMS error against f32 within
//! 2% of the direct tiles'); per output the worst error is about twice the direct tiles',
//! since the rounded transformed values are sums of up to 4 inputs or 9 weights (the unit test
//! bounds it). The direct tiles still run the convolutions [`applies_bf16`] leaves (such as
//! the 13 x 13 maps of yolov4 at 416) and every convolution on AMX.

use super::cpu_conv::{ConvGeometry, checked_sizes, l2_bytes, partition, shifted_values};
use super::cpu_maps::{MapData, OutRows, Values};
use crate::darknet::Activation;
use crate::nn::buffers::{buffer, give_back};
use crate::nn::cpu::activate_slice_biased;
use rayon::prelude::*;

/// Positions of a transformed 4 x 4 block.
const XI: usize = 16;
/// Output channels per register block of the product kernel.
const MR: usize = 6;
/// Tiles per register block of the product kernel (two AVX vectors).
const NR: usize = 16;

/// Per-thread buffers of a job: transformed inputs, products, staged rows.
type Scratch = (Vec<f32>, Vec<f32>, Vec<f32>);

thread_local! {
    /// Each thread's [`Scratch`], kept from one convolution to the next (up to half of L2 for
    /// the transformed inputs, as much again for the products), so that no job allocates or
    /// faults in fresh pages. Grown with zeros, never cleared: every value a job reads is one
    /// it wrote, or (past the job's last tile, in lanes nothing is taken from) an earlier
    /// job's value or a zero, never uninitialised memory.
    static SCRATCH: std::cell::RefCell<Scratch> =
        const { std::cell::RefCell::new((Vec::new(), Vec::new(), Vec::new())) };
}

/// Whether [`conv_into`] applies to `g` here: a 3x3 stride-1 convolution on a CPU with AVX2
/// and FMA, with at least 64 tiles per image and at least one tile per 1024 kernels. The
/// weights are transformed on every call (16 floats per 3 x 3 kernel, written and read back
/// once), which the products amortise only over enough tiles. Measured on the Zen 3 VM
/// (2 threads, a harness allocating the transformed weights afresh each call, alternating
/// with im2col): 512 -> 1024 channels at 13 x 13 (49 tiles) 38 ms against im2col's 10 (the
/// transform alone 25), 256 -> 512 at 19 x 19 (100 tiles, 1311 kernels per tile) 4.7 against
/// 5.4, 128 -> 256 at 38 x 38 3.4 against 5.3.
pub(crate) fn applies(g: &ConvGeometry) -> bool {
    let tiles = g.out_h.div_ceil(2) * g.out_w.div_ceil(2);
    let kernels = g.in_c.saturating_mul(g.out_c);
    g.k == 3
        && g.stride == [1, 1]
        && g.in_c >= 8
        && g.out_c >= 8
        && tiles >= 64
        && kernels <= tiles.saturating_mul(1024)
        && simd()
}

/// Whether the AVX2 + FMA kernel can run.
fn simd() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// The transformed kernels `U_ξ = G g Gᵀ` of an `out_c x in_c x 3 x 3` weight: 16 row-major
/// matrices of `ceil(out_c / 6) * 6` rows (zero past `out_c`, so the product kernel's register
/// blocks are whole) by `in_c`, `u[(ξ * rows + o) * in_c + c] = U_ξ[o][c]`. `None` if the
/// weight's length is not that. The output channels are transformed in parallel, 8 input
/// channels per step where AVX2 is available.
pub(crate) fn transform_weights(weight: &[f32], out_c: usize, in_c: usize) -> Option<Vec<f32>> {
    if weight.len() != out_c.checked_mul(in_c)?.checked_mul(9)? || in_c == 0 {
        return None;
    }
    let rows = out_c.div_ceil(MR) * MR;
    let len = XI * rows * in_c;
    let mut u = buffer(len);
    u.resize(len, 0.0);
    // Row o of every U_ξ, for each output channel o.
    let mut by_channel: Vec<Vec<&mut [f32]>> = (0..rows).map(|_| Vec::with_capacity(XI)).collect();
    for (i, row) in u.chunks_exact_mut(in_c).enumerate() {
        by_channel[i % rows].push(row);
    }
    by_channel
        .into_par_iter()
        .take(out_c)
        .enumerate()
        .for_each(|(o, mut dst)| {
            let kernels = &weight[o * in_c * 9..(o + 1) * in_c * 9];
            let mut c = 0;
            if simd() {
                // SAFETY: AVX2 and FMA checked; kernels holds in_c kernels, dst 16 rows of in_c.
                c = unsafe { transform_kernels_avx2(kernels, &mut dst) };
            }
            for c in c..in_c {
                for (xi, value) in transformed_kernel(&kernels[9 * c..9 * c + 9])
                    .into_iter()
                    .enumerate()
                {
                    dst[xi][c] = value;
                }
            }
        });
    Some(u)
}

/// [`transformed_kernel`] of the kernels `8 q .. 8 q + 8` of `kernels` (`9 in_c` floats) into
/// columns `8 q ..` of the 16 rows `dst`, for every whole group of 8; returns the channels done.
///
/// # Safety
/// The CPU supports AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn transform_kernels_avx2(kernels: &[f32], dst: &mut [&mut [f32]]) -> usize {
    use std::arch::x86_64::*;
    let in_c = kernels.len() / 9;
    let groups = in_c / 8;
    let stride = _mm256_setr_epi32(0, 9, 18, 27, 36, 45, 54, 63);
    let half = _mm256_set1_ps(0.5);
    let combine = |a: __m256, b: __m256, c: __m256| {
        [
            a,
            _mm256_mul_ps(half, _mm256_add_ps(_mm256_add_ps(a, b), c)),
            _mm256_mul_ps(half, _mm256_add_ps(_mm256_sub_ps(a, b), c)),
            c,
        ]
    };
    for q in 0..groups {
        let base = kernels[72 * q..72 * q + 72].as_ptr();
        // SAFETY: lane j reads kernels[72 q + 9 j + k], k < 9: inside the 72 floats above.
        let g: [__m256; 9] =
            std::array::from_fn(|k| unsafe { _mm256_i32gather_ps::<4>(base.add(k), stride) });
        let cols: [[__m256; 4]; 3] = std::array::from_fn(|x| combine(g[x], g[3 + x], g[6 + x]));
        for r in 0..4 {
            let row = combine(cols[0][r], cols[1][r], cols[2][r]);
            for (s, value) in row.into_iter().enumerate() {
                let out = &mut dst[4 * r + s][8 * q..8 * q + 8];
                // SAFETY: 8 floats of the row.
                unsafe { _mm256_storeu_ps(out.as_mut_ptr(), value) };
            }
        }
    }
    8 * groups
}

/// `G g Gᵀ` of one 3 x 3 kernel (row-major), row-major 4 x 4.
#[inline(always)]
fn transformed_kernel(g: &[f32]) -> [f32; XI] {
    // G g: 4 x 3, rows (g0, (g0 + g1 + g2) / 2, (g0 - g1 + g2) / 2, g2) per column; then the
    // same combination along each row.
    let combine = |a: f32, b: f32, c: f32| [a, 0.5 * (a + b + c), 0.5 * (a - b + c), c];
    let cols: [[f32; 4]; 3] = std::array::from_fn(|x| combine(g[x], g[3 + x], g[6 + x]));
    let mut u = [0.0f32; XI];
    for r in 0..4 {
        let row = combine(cols[0][r], cols[1][r], cols[2][r]);
        u[4 * r..4 * r + 4].copy_from_slice(&row);
    }
    u
}

/// At least `len` floats in `v`, without rewriting the ones it holds.
fn grow(v: &mut Vec<f32>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
}

/// Floats from one `ξ`'s `rows x rs` block of transformed inputs or products to the next: one
/// cache line more than the block, so that the 16 rows a transform reads or writes together
/// (one per `ξ`) do not all fall in one L1 set, as they would at a power-of-two distance.
fn xi_stride(rows: usize, rs: usize) -> usize {
    rows * rs + NR
}

/// One job's tiles `q0..q0 + tn` of an image with `tw` tiles per row.
#[derive(Clone, Copy)]
struct TileRange {
    q0: usize,
    tn: usize,
    tw: usize,
}

impl TileRange {
    /// The tile rows the range touches, as `(tile row, first tile column, tiles, local index of
    /// the first)`.
    fn segments(self) -> impl Iterator<Item = (usize, usize, usize, usize)> {
        let TileRange { q0, tn, tw } = self;
        let end = q0 + tn;
        (q0 / tw..end.div_ceil(tw)).map(move |i| {
            let a = (i * tw).max(q0);
            let b = ((i + 1) * tw).min(end);
            (i, a - i * tw, b - a, a - q0)
        })
    }
}

/// `Bᵀ d B` of the range's tiles for every input channel of one image (`x`, `in_c x in_h x
/// in_w`) into `v` (`16 x in_c` rows of `v_rs` floats, `v_rs >= tn`: `ξ`, then channel; tile
/// `l` of the range in column `l`), 8 tiles per step. `rows` is scratch.
///
/// # Safety
/// The CPU supports AVX2 and FMA; `v` holds `16 xi_stride(in_c, v_rs)` floats; the range lies
/// inside the image's tiles and `x` holds the image.
#[target_feature(enable = "avx2,fma")]
unsafe fn transform_inputs(
    x: Values,
    g: &ConvGeometry,
    range: TileRange,
    (v, v_rs): (&mut [f32], usize),
    rows: &mut Vec<f32>,
) {
    use std::arch::x86_64::*;
    let (in_h, in_w, pad) = (g.in_h as isize, g.in_w, g.pad as isize);
    let plane = g.in_h * g.in_w;
    let stride_xi = xi_stride(g.in_c, v_rs);
    let vp = v.as_mut_ptr();
    for (i, j0, len, l0) in range.segments() {
        // Input columns 2 j0 - pad .. 2 (j0 + len) - pad + 2 of 4 rows, zero outside the image,
        // with room for the last step's whole vectors.
        let steps = len.div_ceil(8);
        let width = 16 * steps + 16;
        rows.clear();
        rows.resize(4 * width, 0.0);
        let x0 = 2 * j0 as isize - pad;
        for c in 0..g.in_c {
            let channel = x
                .get(c * plane..(c + 1) * plane)
                .unwrap_or_else(|| panic!("image of {} values has no channel {c}", x.len()));
            for r in 0..4 {
                let y = 2 * i as isize - pad + r as isize;
                let row = &mut rows[r * width..r * width + 2 * len + 2];
                if y < 0 || y >= in_h {
                    row.fill(0.0);
                } else {
                    let src = channel.get(y as usize * in_w..(y as usize + 1) * in_w);
                    shifted_values(row, src.unwrap_or(Values::F32(&[])), x0);
                }
            }
            let d = rows.as_ptr();
            for step in 0..steps {
                let k = 8 * step;
                // SAFETY: columns 2k .. 2k + 18 of each row lie inside its `width` floats.
                let cols: [[__m256; 4]; 4] = std::array::from_fn(|r| unsafe {
                    let at = d.add(r * width + 2 * k);
                    let (even0, odd0) =
                        deinterleave(_mm256_loadu_ps(at), _mm256_loadu_ps(at.add(8)));
                    let (even2, odd2) =
                        deinterleave(_mm256_loadu_ps(at.add(2)), _mm256_loadu_ps(at.add(10)));
                    [even0, odd0, even2, odd2]
                });
                // Bᵀ d (rows d0 - d2, d1 + d2, d2 - d1, d1 - d3 of each column s), then the
                // same along each row.
                let t: [[__m256; 4]; 4] = std::array::from_fn(|r| {
                    std::array::from_fn(|s| {
                        let (d0, d1, d2, d3) = (cols[0][s], cols[1][s], cols[2][s], cols[3][s]);
                        match r {
                            0 => _mm256_sub_ps(d0, d2),
                            1 => _mm256_add_ps(d1, d2),
                            2 => _mm256_sub_ps(d2, d1),
                            _ => _mm256_sub_ps(d1, d3),
                        }
                    })
                });
                let n = (len - k).min(8);
                // A segment's last step stores all 8 lanes where they stay in the row: the
                // lanes past its tiles are the next segment's first columns, which that
                // segment (later, for every channel) overwrites, or columns past the range's
                // tiles, which nothing reads. A masked store (`vmaskmovps`), slow on AMD CPUs,
                // only where they would reach the next row.
                let whole = n == 8 || l0 + k + 8 <= v_rs;
                let mask = lanes_below(n);
                for (r, &[a, b, cc, dd]) in t.iter().enumerate() {
                    let out = [
                        _mm256_sub_ps(a, cc),
                        _mm256_add_ps(b, cc),
                        _mm256_sub_ps(cc, b),
                        _mm256_sub_ps(b, dd),
                    ];
                    for (s, value) in out.into_iter().enumerate() {
                        // SAFETY: row (ξ, c) of v, columns l0 + k .. l0 + k + n <= tn <= v_rs
                        // (all 8 lanes only where l0 + k + 8 <= v_rs).
                        unsafe {
                            let at = vp.add((4 * r + s) * stride_xi + c * v_rs + l0 + k);
                            if whole {
                                _mm256_storeu_ps(at, value);
                            } else {
                                _mm256_maskstore_ps(at, mask, value);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The even and odd elements of `[a, b]`, in order.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn deinterleave(
    a: std::arch::x86_64::__m256,
    b: std::arch::x86_64::__m256,
) -> (std::arch::x86_64::__m256, std::arch::x86_64::__m256) {
    use std::arch::x86_64::*;
    let order =
        |v: __m256| _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(v)));
    (
        order(_mm256_shuffle_ps::<0b10_00_10_00>(a, b)),
        order(_mm256_shuffle_ps::<0b11_01_11_01>(a, b)),
    )
}

/// A mask of the first `n` (at most 8) lanes.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn lanes_below(n: usize) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    _mm256_cmpgt_epi32(
        _mm256_set1_epi32(n as i32),
        _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
    )
}

/// `Aᵀ m A` of the products `m` of the range's tiles (16 blocks, one per `ξ`, at
/// [`xi_stride`]`(xi_rows, m_rs)`, of `xi_rows` rows of `m_rs` floats: output channel
/// `rows.start + r`, tile `l` of the range in column `l`), plus bias and activation, into
/// output channels `rows` (`rows.len() <= xi_rows`) of one image's NCHW output `out`, 8 tiles
/// per step (the last step of a segment reads up to 7 floats past it, inside the block's
/// padding; those lanes are not stored). `stage` is scratch.
///
/// # Safety
/// The CPU supports AVX2 and FMA; `m` holds `16 xi_stride(xi_rows, m_rs)` floats, `m_rs >= tn`;
/// `out` points to `out_c * out_h * out_w` writable floats of which no other thread
/// writes the range's tiles in channels `rows`; `rows.end <= out_c`, the range inside the
/// image's tiles.
#[target_feature(enable = "avx2,fma")]
unsafe fn transform_outputs(
    (m, m_rs, xi_rows): (&[f32], usize, usize),
    g: &ConvGeometry,
    range: TileRange,
    rows: std::ops::Range<usize>,
    (bias, activation): (&[f32], Activation),
    out: OutRows,
    stage: &mut Vec<f32>,
) {
    use std::arch::x86_64::*;
    let n = g.out_h * g.out_w;
    for (r, o) in rows.enumerate() {
        let mp = m.as_ptr();
        for (i, j0, len, l0) in range.segments() {
            let steps = len.div_ceil(8);
            // Not cleared: the steps write all 16 * steps floats of each half, of which the
            // rows below read at most 2 * len. (Zeroing it for every channel and segment had taken
            // half of this function's samples on yolov4-tiny.)
            grow(stage, 32 * steps);
            let (top, bottom) = stage[..32 * steps].split_at_mut(16 * steps);
            for step in 0..steps {
                let k = l0 + 8 * step;
                // SAFETY: row (ξ, r) of m, columns k .. k + 8 <= m_rs.
                let mm: [__m256; XI] = std::array::from_fn(|xi| unsafe {
                    _mm256_loadu_ps(mp.add(xi * xi_stride(xi_rows, m_rs) + r * m_rs + k))
                });
                // Aᵀ m: rows (m0 + m1 + m2, m1 - m2 - m3) of each column s; then along the rows.
                let col = |s: usize| {
                    let (a, b, c, d) = (mm[s], mm[4 + s], mm[8 + s], mm[12 + s]);
                    (
                        _mm256_add_ps(_mm256_add_ps(a, b), c),
                        _mm256_sub_ps(_mm256_sub_ps(b, c), d),
                    )
                };
                let (t0, b0) = col(0);
                let (t1, b1) = col(1);
                let (t2, b2) = col(2);
                let (t3, b3) = col(3);
                let pairs = [
                    (
                        _mm256_add_ps(_mm256_add_ps(t0, t1), t2),
                        _mm256_sub_ps(_mm256_sub_ps(t1, t2), t3),
                    ),
                    (
                        _mm256_add_ps(_mm256_add_ps(b0, b1), b2),
                        _mm256_sub_ps(_mm256_sub_ps(b1, b2), b3),
                    ),
                ];
                for ((y0, y1), staged) in pairs.into_iter().zip([&mut *top, &mut *bottom]) {
                    // Interleaved: output columns 2j, 2j + 1 of the 8 tiles.
                    let (lo, hi) = (_mm256_unpacklo_ps(y0, y1), _mm256_unpackhi_ps(y0, y1));
                    let at = staged[16 * step..16 * step + 16].as_mut_ptr();
                    // SAFETY: 16 floats of the stage.
                    unsafe {
                        _mm256_storeu_ps(at, _mm256_permute2f128_ps::<0x20>(lo, hi));
                        _mm256_storeu_ps(at.add(8), _mm256_permute2f128_ps::<0x31>(lo, hi));
                    }
                }
            }
            let x0 = 2 * j0;
            let width = (2 * len).min(g.out_w - x0);
            for (dy, staged) in [&mut *top, &mut *bottom].into_iter().enumerate() {
                let y = 2 * i + dy;
                if y >= g.out_h {
                    continue;
                }
                let staged = &mut staged[..width];
                activate_slice_biased(staged, bias[o], activation);
                // SAFETY: row y < out_h of channel o < out_c, columns x0..x0 + width <= out_w:
                // inside the output, and only this job writes this range's tiles of channel o.
                // A bf16 output comes from `conv_into_bf16` alone, whose CPU has AVX-512F.
                unsafe {
                    match out.add(o * n + y * g.out_w + x0) {
                        OutRows::F32(p) => std::ptr::copy_nonoverlapping(staged.as_ptr(), p, width),
                        bits => crate::nn::cpu_bf16::write_out(bits, staged),
                    }
                }
            }
        }
    }
}

/// `m[r][0..16] = Σ_c u[r][c] v[c][0..16]` for `r < 6`: one 6 x 16 register block of a product
/// `U_ξ V_ξ`, over `depth` channels (`u` 6 rows of `depth`, `v` `depth` rows at stride `v_rs`,
/// `m` 6 rows at stride `m_rs`), the sums in channel order.
///
/// # Safety
/// The CPU supports AVX2 and FMA; `u` holds `6 depth` floats, `v` `(depth - 1) v_rs + 16`,
/// `m` `5 m_rs + 16` writable ones.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn product_block(
    depth: usize,
    u: *const f32,
    v: *const f32,
    v_rs: usize,
    m: *mut f32,
    m_rs: usize,
) {
    use std::arch::x86_64::*;
    let mut acc = [[_mm256_setzero_ps(); 2]; MR];
    for c in 0..depth {
        // SAFETY: channel c < depth of each operand, in bounds by the function's contract.
        unsafe {
            let row = v.add(c * v_rs);
            let (v0, v1) = (_mm256_loadu_ps(row), _mm256_loadu_ps(row.add(8)));
            for (r, acc) in acc.iter_mut().enumerate() {
                let b = _mm256_broadcast_ss(&*u.add(r * depth + c));
                acc[0] = _mm256_fmadd_ps(b, v0, acc[0]);
                acc[1] = _mm256_fmadd_ps(b, v1, acc[1]);
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        // SAFETY: row r < 6 of m, 16 floats.
        unsafe {
            _mm256_storeu_ps(m.add(r * m_rs), acc[0]);
            _mm256_storeu_ps(m.add(r * m_rs + 8), acc[1]);
        }
    }
}

/// Whether the products run [`product_block_avx512`] (CPUs with AVX-512F).
fn wide() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
}

/// A product block's signature (see [`product_block`]), over f32 operands or (`T = u32`, see
/// [`crate::nn::cpu_bf16::product_block_bf16`]) bf16 pairs of them.
type ProductBlock<T = f32> = unsafe fn(usize, *const T, *const T, usize, *mut f32, usize);

/// The product blocks a job runs along a row of tiles, widest first, with their widths in
/// columns: the AVX-512 ones where the CPU has AVX-512F, then the AVX2 one (whose 16 columns
/// every row of `rs` floats ends on).
fn product_blocks() -> &'static [(usize, ProductBlock)] {
    if wide() {
        &[
            (4 * NR, product_block_avx512::<4>),
            (2 * NR, product_block_avx512::<2>),
            (NR, product_block),
        ]
    } else {
        &[(NR, product_block)]
    }
}

/// [`product_block`] over `16 G` columns with AVX-512 (`G` registers per row: 24 accumulators
/// for `G = 4`), the sums in the same order, so the products are bit for bit the AVX2 kernel's.
/// Zen 4 runs a 512-bit FMA as two 256-bit halves, so the gain is in the instructions around
/// them: per channel one broadcast per row for 4 registers instead of 2, one address for 64
/// columns. On the Zen 4 VM (yolov4 at 416, f32, 2 threads, per-layer medians of 6 x 5
/// passes in fresh processes, both start orders) its 28 Winograd layers took 0.83 of the AVX2
/// kernel's time with blocks of 64 columns, 0.97 of the 32-column blocks' time (which took
/// 0.73-0.93 of the AVX2 kernel's in three runs); whole passes 0.92 and 0.95 (20 alternating
/// passes in each start order).
///
/// # Safety
/// The CPU supports AVX-512F; `u` holds `6 depth` floats, `v` `(depth - 1) v_rs + 16 G`,
/// `m` `5 m_rs + 16 G` writable ones.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn product_block_avx512<const G: usize>(
    depth: usize,
    u: *const f32,
    v: *const f32,
    v_rs: usize,
    m: *mut f32,
    m_rs: usize,
) {
    use std::arch::x86_64::*;
    let mut acc = [[_mm512_setzero_ps(); G]; MR];
    for c in 0..depth {
        // SAFETY: channel c < depth of each operand, in bounds by the function's contract.
        unsafe {
            let row = v.add(c * v_rs);
            let mut x = [_mm512_setzero_ps(); G];
            for (j, x) in x.iter_mut().enumerate() {
                *x = _mm512_loadu_ps(row.add(16 * j));
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                let b = _mm512_set1_ps(*u.add(r * depth + c));
                for (a, x) in acc.iter_mut().zip(&x) {
                    *a = _mm512_fmadd_ps(b, *x, *a);
                }
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        for (j, a) in acc.iter().enumerate() {
            // SAFETY: row r < 6 of m, 16 G floats.
            unsafe { _mm512_storeu_ps(m.add(r * m_rs + 16 * j), *a) };
        }
    }
}

/// `batch` images of `input` (NCHW) through the 3x3 stride-1 convolution of `weight`
/// (`out_c x in_c x 3 x 3`) and `bias`, plus `activation`; `None`, before any work, when
/// [`applies`] is false for `g` or a length disagrees with it.
pub(crate) fn conv_into(
    input: &[f32],
    batch: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
) -> Option<Vec<f32>> {
    if !applies(g) {
        return None;
    }
    let (_, in_len, out_len, total) = checked_sizes(input.len(), batch, g, weight, bias)?;
    let u = transform_weights(weight, g.out_c, g.in_c)?;
    let u_rows = g.out_c.div_ceil(MR) * MR;
    let job = |b: usize, range: TileRange, rows: std::ops::Range<usize>, out: OutRows| {
        let x = Values::F32(&input[b * in_len..(b + 1) * in_len]);
        // SAFETY: `applies` checked AVX2 and FMA; image b's output starts at
        // b * out_len < total, and this job alone writes its tiles in channels `rows`.
        SCRATCH.with_borrow_mut(|scratch| unsafe {
            job_avx2(
                x,
                g,
                range,
                rows,
                (&u, u_rows),
                (bias, activation),
                out.add(b * out_len),
                scratch,
            );
        });
    };
    // SAFETY: `job_avx2` writes all of the job's tiles in its channels (`transform_outputs`).
    let out = unsafe { run_jobs(g, batch, total, false, job) };
    give_back(u);
    Some(out)
}

/// Runs `job(image, tiles, output channels, output)` for every job of a Winograd convolution
/// `g` of `batch` images (`total` output values) on rayon's threads and returns the output:
/// f32 values, or with `bf16_out` bf16 ones in pairs (`total` even, checked by the caller). The
/// work is divided as the im2col path divides its tiles: jobs of consecutive tiles (and, on
/// small maps, blocks of output channels, each starting on a register block), the job's
/// transformed inputs (16 x in_c floats per tile) in half of L2. On the Zen 3 VM (512 KiB L2)
/// that took 2 threads from 0.60-0.68 of im2col's time to 0.52-0.63 against 4x as many tiles
/// (V_ξ alone in a quarter of L2, the products' weight panels reused over more tiles), on
/// 64-256 channels at 26 x 26 to 208 x 208. Where that would also split channels, the jobs
/// take fewer tiles instead ([`job_partition`]).
///
/// # Safety
/// Every job must write all of its tiles in its channels of its image's output, and nothing
/// else of it: the output is returned as initialised.
unsafe fn run_jobs(
    g: &ConvGeometry,
    batch: usize,
    total: usize,
    bf16_out: bool,
    job: impl Fn(usize, TileRange, std::ops::Range<usize>, OutRows) + Sync,
) -> Vec<f32> {
    let tw = g.out_w.div_ceil(2);
    let tiles_per_image = g.out_h.div_ceil(2) * tw;
    let l2 = l2_bytes().clamp(1 << 18, 1 << 20);
    let max_tiles = (l2 / 2 / (4 * XI * g.in_c)).clamp(NR, 1024) / NR * NR;
    let threads = rayon::current_num_threads().max(1);
    let part = job_partition(tiles_per_image, g.out_c, batch, threads, max_tiles);
    let (tiles, splits) = (part.tiles, part.splits);
    // Channel blocks of whole register blocks.
    let block = g.out_c.div_ceil(splits).next_multiple_of(MR);
    let floats = if bf16_out { total / 2 } else { total };
    let mut out = buffer(floats);
    let base = if bf16_out {
        OutRows::Bf16(out.as_mut_ptr().cast::<u16>())
    } else {
        OutRows::F32(out.as_mut_ptr())
    };
    (0..batch * tiles * splits).into_par_iter().for_each(|i| {
        let (b, rest) = (i / (tiles * splits), i % (tiles * splits));
        let (q, s) = (rest / splits, rest % splits);
        let rows = (s * block).min(g.out_c)..((s + 1) * block).min(g.out_c);
        if rows.is_empty() {
            return;
        }
        let (q0, tn) = part.tile(q);
        job(b, TileRange { q0, tn, tw }, rows, base);
    });
    // SAFETY: the jobs' tile ranges and channel blocks cover every output value once, and
    // (the caller guarantees) each job writes all of its own: `floats` floats.
    unsafe { out.set_len(floats) };
    out
}

/// The jobs of [`run_jobs`]: [`partition`] of `tiles` tiles per image into chunks of at most
/// `max_tiles`, unless that splits the output channels too and chunks of a whole register
/// block (16 tiles) or more give every thread two jobs without splitting: then those. Each
/// channel block of a chunk transforms the chunk's inputs again (16 x in_c values a tile), and
/// each product runs on that block's rows only. yolov4-tiny's 128 -> 128 3x3 layers at
/// 26 x 26 (169 tiles, at most 64 a chunk at 128 input channels, so three chunks in two
/// channel blocks) took 0.71-0.78 of their time in bf16 as four chunks of 48 tiles (Zen 4 VM,
/// 2 threads, per-layer medians of persistent processes alternating, both start orders),
/// 0.93-0.95 in f32.
fn job_partition(
    tiles: usize,
    out_c: usize,
    batch: usize,
    threads: usize,
    max_tiles: usize,
) -> super::cpu_conv::Partition {
    let part = partition(tiles, out_c, batch, threads, max_tiles);
    if part.splits == 1 {
        return part;
    }
    let chunks = (2 * threads).div_ceil(batch.max(1));
    let smaller = tiles.div_ceil(chunks).next_multiple_of(NR);
    if smaller >= max_tiles {
        return part;
    }
    let unsplit = partition(tiles, out_c, batch, threads, smaller);
    if unsplit.splits == 1 { unsplit } else { part }
}

/// One job of [`conv_into`]: tiles `range` of image `x`, output channels `rows` (starting on a
/// register block), with the transformed weights `u` of `u_rows` rows per `ξ`.
///
/// # Safety
/// The CPU supports AVX2 and FMA; `out` and `rows` as [`transform_outputs`] requires; `u` is
/// [`transform_weights`] of this geometry's weight.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn job_avx2(
    x: Values,
    g: &ConvGeometry,
    range: TileRange,
    rows: std::ops::Range<usize>,
    (u, u_rows): (&[f32], usize),
    epilogue: (&[f32], Activation),
    out: OutRows,
    (v, m, stage): &mut Scratch,
) {
    let rs = range.tn.next_multiple_of(NR);
    let depth = g.in_c;
    // Not cleared: the transform writes every column below tn; the kernel also multiplies the
    // columns past it (some earlier job's values, or zeros), but nothing reads those products.
    grow(v, XI * xi_stride(depth, rs));
    // SAFETY: AVX2 and FMA (the caller); v holds 16 xi_stride(depth, rs) floats.
    unsafe { transform_inputs(x, g, range, (v, rs), stage) };
    // The products of every ξ for all the job's channels (in whole register blocks), each
    // U_ξ panel of 6 channels used for all the job's tiles while it is in L1.
    let xi_rows = rows.len().next_multiple_of(MR);
    grow(m, XI * xi_stride(xi_rows, rs));
    // SAFETY: the blocks' CPU features (`product_blocks` checked those past the caller's AVX2
    // and FMA).
    unsafe {
        products(
            product_blocks(),
            (u, u_rows),
            (v, depth),
            (rows.start, xi_rows, rs),
            m,
        )
    };
    // SAFETY: as the caller guarantees.
    unsafe { transform_outputs((m, rs, xi_rows), g, range, rows, epilogue, out, stage) };
}

/// The 16 products `M_ξ = U_ξ V_ξ` of a job, for the job's output channels from `first` (on a
/// register block) in `xi_rows` rows (whole register blocks), each `U_ξ` panel of 6 channels
/// used for all the job's `rs` tiles (a multiple of 16) while it is in L1, in `blocks` (widest
/// first, the last 16 columns wide). Operands of `depth` elements per channel (`T = f32`) or
/// channel pair (`T = u32`, bf16 pairs): `u` the transformed weights, `u_rows` rows per `ξ`;
/// `v` the transformed inputs and `m` the products, one [`xi_stride`] block per `ξ`.
///
/// # Safety
/// The CPU supports every block of `blocks`. (Slicing checks the operands' lengths.)
unsafe fn products<T>(
    blocks: &[(usize, ProductBlock<T>)],
    (u, u_rows): (&[T], usize),
    (v, depth): (&[T], usize),
    (first, xi_rows, rs): (usize, usize, usize),
    m: &mut [f32],
) {
    for xi in 0..XI {
        let vx = &v[xi * xi_stride(depth, rs)..][..depth * rs];
        for ob in 0..xi_rows / MR {
            let panel = &u[(xi * u_rows + first + ob * MR) * depth..][..MR * depth];
            let mx = &mut m[xi * xi_stride(xi_rows, rs) + ob * MR * rs..][..MR * rs];
            let mut l = 0;
            for &(width, block) in blocks {
                while l + width <= rs {
                    // SAFETY: the block's CPU features (the caller); panel holds 6 rows of depth
                    // elements, vx depth rows of rs >= l + width, mx 6 rows of rs.
                    unsafe {
                        block(
                            depth,
                            panel.as_ptr(),
                            vx.as_ptr().add(l),
                            rs,
                            mx.as_mut_ptr().add(l),
                            rs,
                        )
                    };
                    l += width;
                }
            }
        }
    }
}

/// Whether [`conv_into_bf16`] applies to `g` here: where [`applies`] does (a 3x3 stride-1
/// convolution with at least 64 tiles and at most 1024 kernels per tile), on a CPU whose bf16
/// kernel is AVX-512 BF16 (AMX, whose tiles do 16 times the work of a `vdpbf16ps` per
/// instruction, keeps the direct tiles; Winograd there is not measured). The bf16 weights are
/// transformed once, not per call, but the transformed ones are 16/9 as many bytes to stream
/// per pass, which few tiles do not amortise either. On the Zen 4 VM (2 threads, per-layer
/// medians of persistent processes alternating): yolov4 at 416, its 27 layers of 26 x 26 to
/// 208 x 208 (at most 776 kernels per tile) took 0.70 of the direct bf16 tiles' time, its
/// nine 13 x 13 layers (49 tiles, 10,700 kernels per tile) 1.01 with Winograd; the 4-head
/// model at 608, its 38 x 38 layers 0.73-0.79, its 19 x 19 ones (100 tiles) 0.94-0.99 at 512
/// -> 512 channels (2621 kernels per tile) and 1.07-1.08 at 512 -> 1024 (5243).
pub(crate) fn applies_bf16(g: &ConvGeometry) -> bool {
    applies(g)
        && wide()
        && crate::nn::cpu_bf16::kernel() == Some(crate::nn::cpu_bf16::Kernel::Avx512)
}

/// [`transform_weights`] rounded to bf16 pairs of input channels:
/// `up[(ξ * rows + o) * pairs + p] = (U_ξ[o][2p], U_ξ[o][2p + 1])` (the even channel in the low
/// half, zero past `in_c`), `rows = ceil(out_c / 6) * 6`, `pairs = ceil(in_c / 2)`.
pub(crate) fn transform_weights_bf16(
    weight: &[f32],
    out_c: usize,
    in_c: usize,
) -> Option<Vec<u32>> {
    let u = transform_weights(weight, out_c, in_c)?;
    let rows = out_c.div_ceil(MR) * MR;
    let pairs = in_c.div_ceil(2);
    let mut up = vec![0u32; XI * rows * pairs];
    for (dst, src) in up.chunks_exact_mut(pairs).zip(u.chunks_exact(in_c)) {
        for (p, d) in dst.iter_mut().enumerate() {
            let lo = crate::nn::cpu_bf16::bf16(src[2 * p]);
            let hi = src
                .get(2 * p + 1)
                .map_or(0, |&x| crate::nn::cpu_bf16::bf16(x));
            *d = u32::from(lo) | u32::from(hi) << 16;
        }
    }
    give_back(u);
    Some(up)
}

thread_local! {
    /// Each thread's transformed inputs in bf16 pairs, for [`conv_into_bf16`].
    static PAIRS: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// [`conv_into`] with bf16 products: the transformed inputs `Bᵀ d B` and kernels `G g Gᵀ`
/// rounded to bf16, the 16 products summed in f32 by `vdpbf16ps`, the output transform in f32.
/// The input may be a bf16 map (widened as the transform reads it); with `bf16_out` (an even
/// output count, checked by the caller) the output is one (rounded after the activation).
pub(crate) fn conv_into_bf16(
    input: Values,
    batch: usize,
    g: &ConvGeometry,
    (weight, bias, activation): (&[f32], &[f32], Activation),
    reduced: &crate::nn::cpu_bf16::PackedBf16,
    bf16_out: bool,
) -> Option<MapData> {
    if !applies_bf16(g) {
        return None;
    }
    let (_, in_len, out_len, total) = checked_sizes(input.len(), batch, g, weight, bias)?;
    let up = reduced.winograd(|| transform_weights_bf16(weight, g.out_c, g.in_c))?;
    let u_rows = g.out_c.div_ceil(MR) * MR;
    if up.len() != XI * u_rows * g.in_c.div_ceil(2) {
        return None;
    }
    let job = |b: usize, range: TileRange, rows: std::ops::Range<usize>, out: OutRows| {
        let x = input
            .get(b * in_len..(b + 1) * in_len)
            .unwrap_or_else(|| unreachable!("sizes checked the input"));
        SCRATCH.with_borrow_mut(|scratch| {
            PAIRS.with_borrow_mut(|pairs| {
                // SAFETY: `applies_bf16` checked AVX2, FMA, AVX-512F and AVX-512 BF16; image
                // b's output starts at b * out_len < total, and this job alone writes its
                // tiles in channels `rows`; `up` holds the 16 x u_rows x pairs weights.
                unsafe {
                    job_bf16(
                        x,
                        g,
                        range,
                        rows,
                        (up, u_rows),
                        (bias, activation),
                        out.add(b * out_len),
                        (scratch, pairs),
                    )
                };
            })
        });
    };
    // SAFETY: `job_bf16` writes all of the job's tiles in its channels (`transform_outputs`).
    let out = unsafe { run_jobs(g, batch, total, bf16_out, job) };
    Some(if bf16_out {
        MapData::Bf16(out)
    } else {
        MapData::F32(out)
    })
}

/// One job of [`conv_into_bf16`]: as [`job_avx2`], with the transformed inputs rounded to bf16
/// pairs of channels (`vp`: for each `ξ`, `ceil(in_c / 2)` rows of pairs) before the products,
/// which run [`crate::nn::cpu_bf16::product_block_bf16`] on the bf16 weights `up` of `u_rows`
/// rows per `ξ`.
///
/// # Safety
/// The CPU supports AVX2, FMA, AVX-512F and AVX-512 BF16; `out` and `rows` as
/// [`transform_outputs`] requires; `up` is [`transform_weights_bf16`] of this geometry's weight.
#[target_feature(enable = "avx2,fma,avx512f,avx512bf16")]
#[allow(clippy::too_many_arguments)]
unsafe fn job_bf16(
    x: Values,
    g: &ConvGeometry,
    range: TileRange,
    rows: std::ops::Range<usize>,
    (up, u_rows): (&[u32], usize),
    epilogue: (&[f32], Activation),
    out: OutRows,
    ((v, m, stage), vp): (&mut Scratch, &mut Vec<u32>),
) {
    use crate::nn::cpu_bf16::{product_block_bf16, round_pairs};
    let rs = range.tn.next_multiple_of(NR);
    let depth = g.in_c;
    let pairs = depth.div_ceil(2);
    grow(v, XI * xi_stride(depth, rs));
    // SAFETY: AVX2 and FMA (the caller); v holds 16 xi_stride(depth, rs) floats.
    unsafe { transform_inputs(x, g, range, (v, rs), stage) };
    // Grown, never cleared: the rounding writes all rs pairs of every row the products read.
    let p_stride = xi_stride(pairs, rs);
    if vp.len() < XI * p_stride {
        vp.resize(XI * p_stride, 0);
    }
    for xi in 0..XI {
        let vx = &v[xi * xi_stride(depth, rs)..][..depth * rs];
        let px = &mut vp[xi * p_stride..][..pairs * rs];
        for (p, dst) in px.chunks_exact_mut(rs).enumerate() {
            let even = &vx[2 * p * rs..][..rs];
            let odd = (2 * p + 1 < depth).then(|| &vx[(2 * p + 1) * rs..][..rs]);
            // SAFETY: AVX-512F (the caller); the three rows hold rs values each.
            unsafe { round_pairs(even, odd, dst) };
        }
    }
    let xi_rows = rows.len().next_multiple_of(MR);
    grow(m, XI * xi_stride(xi_rows, rs));
    // Along a row of rs (a multiple of 16) tiles, widest first.
    let blocks: [(usize, ProductBlock<u32>); 3] = [
        (4 * NR, product_block_bf16::<4>),
        (2 * NR, product_block_bf16::<2>),
        (NR, product_block_bf16::<1>),
    ];
    // SAFETY: AVX-512F and AVX-512 BF16 (the caller).
    unsafe {
        products(
            &blocks,
            (up, u_rows),
            (vp, pairs),
            (rows.start, xi_rows, rs),
            m,
        )
    };
    // SAFETY: as the caller guarantees.
    unsafe { transform_outputs((m, rs, xi_rows), g, range, rows, epilogue, out, stage) };
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(seed: u64, n: usize) -> Vec<f32> {
        crate::darknet::random::uniform_f32(seed, n)
            .iter()
            .map(|x| x - 0.5)
            .collect()
    }

    /// The convolution in f64, straight from its definition: `(sums, sums of |terms|)`.
    fn direct_f64(
        x: &[f32],
        batch: usize,
        g: &ConvGeometry,
        w: &[f32],
        b: &[f32],
    ) -> (Vec<f64>, Vec<f64>) {
        let (mut sums, mut mags) = (Vec::new(), Vec::new());
        for n in 0..batch {
            for o in 0..g.out_c {
                for oy in 0..g.out_h {
                    for ox in 0..g.out_w {
                        let (mut s, mut a) = (f64::from(b[o]), f64::from(b[o].abs()));
                        for c in 0..g.in_c {
                            for ky in 0..3 {
                                for kx in 0..3 {
                                    let (y, xx) = (
                                        (oy + ky) as isize - g.pad as isize,
                                        (ox + kx) as isize - g.pad as isize,
                                    );
                                    if y < 0
                                        || xx < 0
                                        || y >= g.in_h as isize
                                        || xx >= g.in_w as isize
                                    {
                                        continue;
                                    }
                                    let xv = x[((n * g.in_c + c) * g.in_h + y as usize) * g.in_w
                                        + xx as usize];
                                    let t = f64::from(xv)
                                        * f64::from(w[((o * g.in_c + c) * 3 + ky) * 3 + kx]);
                                    s += t;
                                    a += t.abs();
                                }
                            }
                        }
                        sums.push(s);
                        mags.push(a);
                    }
                }
            }
        }
        (sums, mags)
    }

    /// The bf16 Winograd path against the convolution's definition in f64 (unrounded input and
    /// weights), beside the direct bf16 tiles on the same cases: odd and even sizes, paddings
    /// 0-2, an odd channel count (a pair with a zero channel), channels not a multiple of 6,
    /// several jobs and channel splits, a batch, an activation. Each output's error is taken
    /// relative to the sum of its terms' magnitudes.
    #[test]
    fn bf16_winograd_is_as_close_to_the_definition_as_the_direct_bf16_tiles() {
        // (batch, in_c, out_c, h, w, pad, activation)
        let cases = [
            (1, 8, 8, 15, 15, 1, Activation::Linear),
            (1, 33, 70, 17, 15, 1, Activation::Linear),
            (2, 19, 13, 16, 21, 0, Activation::Linear),
            (1, 24, 30, 18, 18, 2, Activation::Linear),
            (1, 64, 64, 52, 52, 1, Activation::Linear),
            (1, 130, 20, 40, 9, 1, Activation::Linear),
            (1, 16, 200, 16, 16, 1, Activation::Linear),
            (1, 40, 36, 26, 26, 1, Activation::Leaky),
        ];
        for (batch, cin, cout, h, w, pad, activation) in cases {
            let g = ConvGeometry::new(cin, h, w, cout, 3, [1, 1], pad)
                .unwrap_or_else(|| unreachable!());
            assert!(applies(&g), "{g:?}");
            if !applies_bf16(&g) {
                // No AVX-512 BF16 here (or AMX, whose direct tiles serve): nothing to compare.
                return;
            }
            let (x, wt, b) = (
                values(1, batch * cin * h * w),
                values(2, cout * cin * 9),
                values(3, cout),
            );
            let reduced = crate::nn::cpu_bf16::PackedBf16::new(&wt, cout, cin, 3)
                .unwrap_or_else(|| unreachable!());
            let operands = (&wt[..], &b[..], activation);
            let run = |input: Values, bf16_out: bool| {
                conv_into_bf16(input, batch, &g, operands, &reduced, bf16_out)
                    .unwrap_or_else(|| unreachable!())
            };
            let MapData::F32(ours) = run(Values::F32(&x), false) else {
                panic!("an f32 output was asked for")
            };
            // From a bf16 map of the rounded input: the f32 run on the rounded values, bit for
            // bit, and as a bf16 map, those outputs rounded.
            use crate::nn::cpu_maps::{bf16_bits, bf16_value};
            let bits: Vec<u16> = x.iter().map(|&v| bf16_bits(v)).collect();
            let rounded: Vec<f32> = bits.iter().map(|&b| bf16_value(b)).collect();
            let (MapData::F32(on_rounded), MapData::F32(from_bits), MapData::Bf16(map)) = (
                run(Values::F32(&rounded), false),
                run(Values::Bf16(&bits), false),
                run(Values::Bf16(&bits), true),
            ) else {
                panic!("outputs of the kinds asked for")
            };
            assert_eq!(on_rounded, from_bits, "{g:?}");
            let map: Vec<u16> = map
                .iter()
                .flat_map(|f| {
                    let b = f.to_bits();
                    [b as u16, (b >> 16) as u16]
                })
                .collect();
            let want: Vec<u16> = from_bits.iter().map(|&v| bf16_bits(v)).collect();
            assert_eq!(map, want, "{g:?}");
            let direct =
                super::super::cpu_conv::conv_bf16_direct(&x, batch, &g, operands, &reduced)
                    .unwrap_or_else(|| unreachable!());
            let (mut exact, mags) = direct_f64(&x, batch, &g, &wt, &b);
            if activation == Activation::Leaky {
                exact
                    .iter_mut()
                    .for_each(|e| *e = if *e > 0.0 { *e } else { 0.1 * *e });
            }
            let worst = |got: &[f32]| {
                got.iter()
                    .zip(exact.iter().zip(&mags))
                    .map(|(&v, (&e, &a))| (f64::from(v) - e).abs() / a)
                    .fold(0f64, f64::max)
            };
            let (wino, tiles) = (worst(&ours), worst(&direct));
            eprintln!(
                "{batch} x {cin}->{cout} {h}x{w} pad {pad}: bf16 winograd {wino:.2e}, direct {tiles:.2e}"
            );
            // The direct tiles round each input and weight once (each product within 2^-7 of
            // its term, so every output within 2^-7 of the sum of |terms|); Winograd rounds the
            // transformed values, each a sum of up to 4 inputs or 9 weights, so an output's
            // error also holds the cross terms of those sums. Measured: 1.7-2.4x the direct
            // tiles' worst error, 6.5e-4 to 3.0e-3 of the sum of |terms|. Held to both: within
            // 4x of the direct tiles' worst error and within the direct tiles' own bound.
            assert!(
                wino <= 4.0 * tiles && wino <= 2f64.powi(-7),
                "{g:?}: {wino} ({tiles})"
            );
        }
    }

    /// Winograd's outputs against the convolution's definition in f64, over odd and even
    /// sizes, paddings 0-2, partial register blocks (channels not a multiple of 6, tiles not
    /// of 16), several jobs and channel splits, and a batch: every output within `4e-7` of
    /// the sum of its terms' magnitudes. That is a few f32 ulps (6e-8) of the largest
    /// intermediate value: the transforms add up to 4 inputs (and 9 products), the sums over
    /// channels round once per channel as any f32 dot product does. The im2col path is held
    /// to the same bound on the same cases, so the two are equally exact.
    #[test]
    fn winograd_equals_the_definition() {
        if !simd() {
            return;
        }
        // (batch, in_c, out_c, h, w, pad)
        for (batch, cin, cout, h, w, pad) in [
            (1, 8, 8, 15, 15, 1),
            (1, 32, 70, 17, 15, 1),
            (2, 19, 13, 16, 21, 0),
            (1, 24, 30, 18, 18, 2),
            (1, 64, 64, 52, 52, 1),
            (1, 130, 20, 40, 9, 1),
            (1, 16, 200, 16, 16, 1),
        ] {
            let g = ConvGeometry::new(cin, h, w, cout, 3, [1, 1], pad)
                .unwrap_or_else(|| unreachable!());
            assert!(applies(&g), "{g:?}");
            let (x, wt, b) = (
                values(1, batch * cin * h * w),
                values(2, cout * cin * 9),
                values(3, cout),
            );
            // On 2 and on 8 threads: the jobs differ (with 8, the smaller maps' channels are
            // split into blocks, `job_partition`), the outputs must not.
            let on = |threads: usize| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap_or_else(|e| panic!("a pool of {threads}: {e}"))
                    .install(|| conv_into(&x, batch, &g, &wt, &b, Activation::Linear))
                    .unwrap_or_else(|| unreachable!())
            };
            let ours = on(2);
            assert_eq!(ours, on(8), "{g:?}");
            let im2col =
                super::super::cpu_conv::conv_im2col(&x, batch, &g, &wt, &b, Activation::Linear)
                    .unwrap_or_else(|| unreachable!());
            let (exact, mags) = direct_f64(&x, batch, &g, &wt, &b);
            assert_eq!(ours.len(), exact.len());
            let worst = |got: &[f32]| {
                got.iter()
                    .zip(exact.iter().zip(&mags))
                    .map(|(&v, (&e, &a))| (f64::from(v) - e).abs() / a)
                    .fold(0f64, f64::max)
            };
            let (wino, direct) = (worst(&ours), worst(&im2col));
            eprintln!(
                "{batch} x {cin}->{cout} {h}x{w} pad {pad}: winograd {wino:.2e}, im2col {direct:.2e}"
            );
            assert!(wino <= 4e-7, "{g:?}: {wino}");
            assert!(direct <= 4e-7, "{g:?}: {direct}");
        }
    }

    /// Chunks of fewer tiles before channel blocks; the channel blocks where the tiles are too
    /// few for that.
    #[test]
    fn jobs_take_fewer_tiles_before_they_split_channels() {
        // yolov4-tiny's 128 -> 128 layers at 26 x 26 on two threads: [`partition`] gives three
        // chunks of at most 64 tiles in two channel blocks; four chunks of 48, unsplit.
        let split = partition(169, 128, 1, 2, 64);
        assert_eq!((split.tiles, split.splits), (3, 2));
        let p = job_partition(169, 128, 1, 2, 64);
        assert_eq!((p.tiles, p.splits), (4, 1));
        // Enough tiles (32 -> 32 at 104 x 104): as partition.
        assert_eq!(
            job_partition(2704, 32, 1, 2, 256),
            partition(2704, 32, 1, 2, 256)
        );
        // 64 tiles on 8 threads, 16-tile chunks still too few: the channel blocks stay.
        assert_eq!(
            job_partition(64, 256, 1, 8, 64),
            partition(64, 256, 1, 8, 64)
        );
        assert!(partition(64, 256, 1, 8, 64).splits > 1);
        // Two images give as many jobs as one image's two chunks.
        let p = job_partition(169, 128, 2, 2, 64);
        assert_eq!(p.splits, 1);
    }

    /// The AVX-512 product blocks give the AVX2 block's sums bit for bit (64 and 32 columns
    /// against four and two AVX2 blocks), over depths of 1 to a few hundred channels, with
    /// row strides wider than the block.
    #[test]
    fn wide_product_blocks_equal_the_avx2_block() {
        if !(simd() && wide()) {
            return;
        }
        for depth in [1, 5, 64, 130, 300] {
            let (v_rs, m_rs) = (80, 72);
            let u = values(4, MR * depth);
            let v = values(5, (depth - 1) * v_rs + 64);
            let mut want = vec![f32::NAN; (MR - 1) * m_rs + 64];
            let (mut wide4, mut wide2) = (want.clone(), want.clone());
            // SAFETY: AVX2, FMA and AVX-512F checked; u holds 6 depth floats, v depth rows of
            // v_rs (the last one 64 floats), the outputs 6 rows of m_rs (the last 64 floats),
            // every block within 64 columns.
            unsafe {
                for l in (0..64).step_by(NR) {
                    product_block(
                        depth,
                        u.as_ptr(),
                        v.as_ptr().add(l),
                        v_rs,
                        want.as_mut_ptr().add(l),
                        m_rs,
                    );
                }
                product_block_avx512::<4>(
                    depth,
                    u.as_ptr(),
                    v.as_ptr(),
                    v_rs,
                    wide4.as_mut_ptr(),
                    m_rs,
                );
                for l in [0, 32] {
                    product_block_avx512::<2>(
                        depth,
                        u.as_ptr(),
                        v.as_ptr().add(l),
                        v_rs,
                        wide2.as_mut_ptr().add(l),
                        m_rs,
                    );
                }
            }
            let bits = |m: &[f32]| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&wide4), bits(&want), "depth {depth}, 64 columns");
            assert_eq!(bits(&wide2), bits(&want), "depth {depth}, 32 columns");
        }
    }

    /// The epilogue: bias and activation as the im2col path applies them.
    #[test]
    fn winograd_applies_bias_and_activation() {
        if !simd() {
            return;
        }
        let g = ConvGeometry::new(40, 20, 19, 44, 3, [1, 1], 1).unwrap_or_else(|| unreachable!());
        let (x, wt, b) = (
            values(4, 40 * 20 * 19),
            values(5, 44 * 40 * 9),
            values(6, 44),
        );
        for activation in [Activation::Leaky, Activation::Mish, Activation::Logistic] {
            let ours = conv_into(&x, 1, &g, &wt, &b, activation).unwrap_or_else(|| unreachable!());
            let im2col = super::super::cpu_conv::conv_im2col(&x, 1, &g, &wt, &b, activation)
                .unwrap_or_else(|| unreachable!());
            let worst = lifebuoy_test_support::max_abs_diff(&ours, &im2col);
            assert!(worst < 1e-5, "{activation:?}: {worst}");
        }
    }

    /// The AVX2 weight transform (8 input channels per step) equals the scalar one, bit for
    /// bit, and leaves the padding rows of the last register block zero.
    #[test]
    fn weight_transform_steps_equal_the_scalar_kernel() {
        if !simd() {
            return;
        }
        let (out_c, in_c) = (7, 21); // 2 steps of 8 and 5 channels by the scalar code
        let w = values(9, out_c * in_c * 9);
        let u = transform_weights(&w, out_c, in_c).unwrap_or_else(|| unreachable!());
        let rows = 12;
        assert_eq!(u.len(), XI * rows * in_c);
        for o in 0..rows {
            for c in 0..in_c {
                let expected = if o < out_c {
                    transformed_kernel(&w[(o * in_c + c) * 9..][..9])
                } else {
                    [0.0; XI]
                };
                for (xi, e) in expected.into_iter().enumerate() {
                    let got = u[(xi * rows + o) * in_c + c];
                    assert_eq!(got.to_bits(), e.to_bits(), "o {o} c {c} xi {xi}");
                }
            }
        }
        assert!(transform_weights(&w[1..], out_c, in_c).is_none());
    }

    /// Geometries it does not take are left to the im2col path; lengths that disagree are
    /// refused before any work.
    #[test]
    fn winograd_refuses_what_it_does_not_apply_to() {
        let g = |k, s, h| {
            ConvGeometry::new(16, h, h, 16, k, [s, s], k / 2).unwrap_or_else(|| unreachable!())
        };
        assert!(!applies(&g(1, 1, 32)));
        assert!(!applies(&g(3, 2, 32)));
        assert!(!applies(&g(5, 1, 32)));
        assert!(!applies(&g(3, 1, 8))); // 16 tiles
        let ok = g(3, 1, 16);
        let (x, wt, b) = (values(1, 16 * 256), values(2, 16 * 16 * 9), values(3, 16));
        assert!(conv_into(&x[1..], 1, &ok, &wt, &b, Activation::Linear).is_none());
        assert!(conv_into(&x, 1, &ok, &wt[1..], &b, Activation::Linear).is_none());
        assert!(conv_into(&x, 1, &ok, &wt, &b[1..], Activation::Linear).is_none());
        assert!(conv_into(&x, 2, &ok, &wt, &b, Activation::Linear).is_none());
    }
}

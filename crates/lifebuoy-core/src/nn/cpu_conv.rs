//! Convolution + bias + activation on flex CPU tensors, as one pass per output tile.
//!
//! The output of a conv layer is computed in tiles of output positions: the tile's im2col
//! columns are gathered from the NCHW input (skipped for 1x1 stride-1 convs, whose input already
//! is the column matrix), one GEMM (the `gemm` crate, AVX-512/AVX2 kernels chosen at run time)
//! writes `bias + W · cols` straight into the NCHW output, and the activation is applied to the
//! tile while it is still in cache. On AVX-512 CPUs the 1x1 tiles (and the layers run as 1x1
//! convolutions over their columns) take an own kernel instead, which reads the input and the
//! weights in place and adds the bias in its registers (`pointwise_avx512`). Tiles run in parallel; when there are too few of them (small
//! feature maps with many channels), their output channels are split into blocks too. Where the
//! weights outweigh the columns (more output channels than output positions), the image's
//! columns are gathered once and the convolution runs as the 1x1 convolution they form. This
//! avoids the NHWC round trip, the small per-tile GEMMs and the separate bias and activation
//! passes of a generic convolution, which dominate darknet networks' time on CPU. Stride-1 3x3
//! convolutions on large enough maps go to the Winograd kernel of `cpu_winograd` instead, on
//! x86-64 CPUs with AVX2 and FMA. In [`crate::nn::Precision::Bf16`] the tiles run the bf16
//! kernels of `cpu_bf16` on an image packed once per layer (no f32 columns, no Winograd).

use std::mem::MaybeUninit;

use burn::tensor::{DType, Tensor};
use burn_flex::{Flex, FlexTensor};
use rayon::prelude::*;

use crate::darknet::Activation;
use crate::nn::buffers::{buffer, recycle};
use crate::nn::cpu::{activate_slice, activate_slice_biased, leaky_slice};
use crate::nn::cpu_maps::{MapData, OutRows, Values};

/// A conv block's weights in reduced precision ([`crate::nn::Precision::Bf16`]); uninhabited
/// where there is no bf16 kernel (off x86-64).
#[cfg(target_arch = "x86_64")]
pub use crate::nn::cpu_bf16::PackedBf16 as ReducedWeights;
/// A conv block's weights in reduced precision; uninhabited where there is no bf16 kernel.
#[cfg(not(target_arch = "x86_64"))]
#[derive(Debug)]
pub enum ReducedWeights {}

/// Whether [`ReducedWeights`] can be used on this CPU (AMX or AVX-512 BF16).
#[cfg(target_arch = "x86_64")]
fn reduced_available() -> bool {
    crate::nn::cpu_bf16::available()
}

/// Per-thread buffers of a conv job: im2col columns, phase-split rows, bf16-packed columns.
/// (The last two are the bf16 GEMM's: its packed columns and the f32 sums of a bf16 output.)
type TileScratch = (Vec<f32>, Vec<f32>, (Vec<u32>, Vec<f32>));

thread_local! {
    /// Each thread's [`TileScratch`], kept from one convolution to the next (a tile's columns
    /// are sized to L2, see [`tile_positions`]), so that no job allocates and faults in fresh
    /// pages, as the Winograd kernel's scratch (no change measurable in whole passes of yolov4
    /// at 416 on the Zen 4 VM: 0.97 and 1.04 of the old time in f32 and bf16, 15 alternating
    /// passes). Every value a job reads from it is one the job wrote.
    static TILE_SCRATCH: std::cell::RefCell<TileScratch> =
        const { std::cell::RefCell::new((Vec::new(), Vec::new(), (Vec::new(), Vec::new()))) };
}

/// Shape of one convolution (groups = 1, dilation = 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Input channels.
    pub in_c: usize,
    /// Input height.
    pub in_h: usize,
    /// Input width.
    pub in_w: usize,
    /// Output channels.
    pub out_c: usize,
    /// Kernel size.
    pub k: usize,
    /// Strides `[y, x]`.
    pub stride: [usize; 2],
    /// Zero padding on every side.
    pub pad: usize,
    /// Output height.
    pub out_h: usize,
    /// Output width.
    pub out_w: usize,
}

impl ConvGeometry {
    /// The geometry, or `None` if the kernel is empty, a stride is zero, the kernel does not
    /// fit the padded input or a size overflows.
    pub fn new(
        in_c: usize,
        in_h: usize,
        in_w: usize,
        out_c: usize,
        k: usize,
        stride: [usize; 2],
        pad: usize,
    ) -> Option<Self> {
        if k == 0 || stride[0] == 0 || stride[1] == 0 {
            return None;
        }
        let padded = |side: usize| side.checked_add(pad.checked_mul(2)?);
        let out_h = padded(in_h)?.checked_sub(k)? / stride[0] + 1;
        let out_w = padded(in_w)?.checked_sub(k)? / stride[1] + 1;
        // Every buffer size the kernels compute must fit in usize.
        in_c.checked_mul(in_h)?.checked_mul(in_w)?;
        out_c.checked_mul(out_h)?.checked_mul(out_w)?;
        in_c.checked_mul(k)?
            .checked_mul(k)?
            .checked_mul(out_c.max(1))?;
        Some(Self {
            in_c,
            in_h,
            in_w,
            out_c,
            k,
            stride,
            pad,
            out_h,
            out_w,
        })
    }

    /// Whether this is the geometry [`ConvGeometry::new`] gives for its own inputs (the output
    /// size follows from the rest, nothing overflows). The kernels check it once per call.
    pub(super) fn is_consistent(&self) -> bool {
        Self::new(
            self.in_c,
            self.in_h,
            self.in_w,
            self.out_c,
            self.k,
            self.stride,
            self.pad,
        )
        .as_ref()
            == Some(self)
    }

    fn is_pointwise(&self) -> bool {
        self.k == 1 && self.stride == [1, 1] && self.pad == 0
    }

    /// Rows of the column matrix: `in_c * k * k`.
    fn depth(&self) -> usize {
        self.in_c * self.k * self.k
    }
}

/// `*mut f32` that may cross threads: every job writes a disjoint part of the output.
#[derive(Clone, Copy)]
pub(super) struct OutPtr(pub(super) *mut f32);
// SAFETY: jobs write disjoint regions (distinct (image, tile, channel block)), see `conv_into`.
unsafe impl Send for OutPtr {}
// SAFETY: as above.
unsafe impl Sync for OutPtr {}

impl OutPtr {
    /// The pointer `offset` floats further (a method, so closures capture the whole `OutPtr`).
    ///
    /// # Safety
    /// `offset` floats past the pointer must stay inside (or one past the end of) the
    /// allocation it points into.
    pub(super) unsafe fn offset(self, offset: usize) -> OutPtr {
        // SAFETY: the caller keeps the result inside the allocation.
        OutPtr(unsafe { self.0.add(offset) })
    }
}

/// Copies `dst[i] = src[i + offset]` where that index exists in `src`, 0 elsewhere.
#[inline]
pub(super) fn shifted_copy(dst: &mut [f32], src: &[f32], offset: isize) {
    shifted_values(dst, Values::F32(src), offset)
}

/// [`shifted_copy`] from f32 values or bf16 ones (widened).
#[inline]
pub(super) fn shifted_values(dst: &mut [f32], src: Values, offset: isize) {
    let lo = (-offset).clamp(0, dst.len() as isize) as usize;
    let hi = (src.len() as isize - offset).clamp(lo as isize, dst.len() as isize) as usize;
    dst[..lo].fill(0.0);
    dst[hi..].fill(0.0);
    if hi > lo {
        let start = (lo as isize + offset) as usize;
        match src {
            Values::F32(src) => dst[lo..hi].copy_from_slice(&src[start..start + (hi - lo)]),
            Values::Bf16(src) => {
                for (d, &b) in dst[lo..hi].iter_mut().zip(&src[start..start + (hi - lo)]) {
                    *d = crate::nn::cpu_maps::bf16_value(b);
                }
            }
        }
    }
}

/// The phase of a row split by [`split_phases`] that a kernel tap at column shift `shift`
/// reads, and where output column 0 falls in it: output column `ox` reads
/// `row[ox * stride + shift] = phase[ox + offset]` (indices outside the phase are padding).
/// A row narrower than the phase index gives an empty phase.
fn tap_phase(
    phases: &[f32],
    phase_len: usize,
    in_w: usize,
    stride: usize,
    shift: isize,
) -> (&[f32], isize) {
    let phase = shift.rem_euclid(stride as isize) as usize;
    let len = in_w.saturating_sub(phase).div_ceil(stride);
    (
        &phases[phase * phase_len..phase * phase_len + len],
        shift.div_euclid(stride as isize),
    )
}

/// The `stride` phases of a row that has `pad` zeros before `line` (padded column `i + pad`
/// holds `line[i]`): `phases[r * phase_len + q] = line[q * stride + r - pad]` for the columns
/// that hold the line's values; the padding positions are left as they are (zero in the
/// callers' buffers). `phase_len` is at least `(line.len() + pad).div_ceil(stride)` (slicing
/// checks it).
fn split_phases(line: &[f32], pad: usize, stride: usize, phase_len: usize, phases: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if stride == 2 && std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU supports AVX-512F (checked just above).
        return unsafe { split_halves_avx512(line, pad, phase_len, phases) };
    }
    split_phases_portable(line, pad, stride, phase_len, phases);
}

/// [`split_phases`] in portable code, a phase at a time.
fn split_phases_portable(
    line: &[f32],
    pad: usize,
    stride: usize,
    phase_len: usize,
    phases: &mut [f32],
) {
    for r in 0..stride {
        // The line's first column in phase r: (i0 + pad) % stride == r.
        let i0 = (r + stride - pad % stride) % stride;
        let start = (r * phase_len + (i0 + pad) / stride).min((r + 1) * phase_len);
        let values = line.iter().skip(i0).step_by(stride);
        for (d, v) in phases[start..(r + 1) * phase_len].iter_mut().zip(values) {
            *d = *v;
        }
    }
}

/// [`split_phases`] for stride 2 with AVX-512: 32 columns at a time are two loads, two
/// permutes (the even and the odd columns) and two stores. The scalar split of a row of
/// pairs had taken more time than the stride-2 depthwise convs' arithmetic (yolo-fastest-1.1's
/// 160 x 160 planes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn split_halves_avx512(line: &[f32], pad: usize, phase_len: usize, phases: &mut [f32]) {
    use std::arch::x86_64::*;
    let n = line.len();
    let (first, second) = phases.split_at_mut(phase_len);
    // Line column i + 2m (i even) is padded column i + 2m + pad: phase pad % 2, position
    // i / 2 + m + pad / 2; column i + 2m + 1 is in the other phase at i / 2 + m + (pad + 1) / 2.
    let (even, odd) = if pad.is_multiple_of(2) {
        (first, second)
    } else {
        (second, first)
    };
    let even = &mut even[pad / 2..pad / 2 + n.div_ceil(2)];
    let odd = &mut odd[pad.div_ceil(2)..pad.div_ceil(2) + n / 2];
    let pick_even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let pick_odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    let mut i = 0;
    while i + 32 <= n {
        // SAFETY: line[i..i + 32] exists, and even[i / 2..] and odd[i / 2..] hold at least 16
        // floats each ((n - i).div_ceil(2) and (n - i) / 2 of them, i even).
        unsafe {
            let a = _mm512_loadu_ps(line.as_ptr().add(i));
            let b = _mm512_loadu_ps(line.as_ptr().add(i + 16));
            _mm512_storeu_ps(
                even.as_mut_ptr().add(i / 2),
                _mm512_permutex2var_ps(a, pick_even, b),
            );
            _mm512_storeu_ps(
                odd.as_mut_ptr().add(i / 2),
                _mm512_permutex2var_ps(a, pick_odd, b),
            );
        }
        i += 32;
    }
    if i < n {
        let left = n - i;
        let lanes = |count: usize| -> __mmask16 { ((1u32 << count.min(16)) - 1) as u16 };
        // SAFETY: the masks keep the loads to line[i..n] and the stores to the halves' columns
        // of those: even[i / 2..] holds left.div_ceil(2) floats, odd[i / 2..] left / 2 (at
        // most one past its end when that is 0).
        unsafe {
            let a = _mm512_maskz_loadu_ps(lanes(left), line.as_ptr().add(i));
            let b = _mm512_maskz_loadu_ps(
                lanes(left.saturating_sub(16)),
                line.as_ptr().wrapping_add(i + 16),
            );
            let e = _mm512_permutex2var_ps(a, pick_even, b);
            let o = _mm512_permutex2var_ps(a, pick_odd, b);
            _mm512_mask_storeu_ps(even.as_mut_ptr().add(i / 2), lanes(left.div_ceil(2)), e);
            _mm512_mask_storeu_ps(odd.as_mut_ptr().add(i / 2), lanes(left / 2), o);
        }
    }
}

/// Gathers the im2col columns of output positions `p0..p0 + t` of one image into `cols`
/// (`depth x t`, row-major). For each input channel, kernel row and output row, the input row
/// is split once into its `stride` phases (`phase[q] = row[q * stride + r]`), after which every
/// kernel column is a shifted contiguous copy of one phase, with zeros where it leaves the
/// image.
fn gather(
    input: &[f32],
    g: &ConvGeometry,
    p0: usize,
    t: usize,
    cols: &mut [f32],
    phases: &mut Vec<f32>,
) {
    let rows = g.k * g.k * t;
    for (c, block) in cols.chunks_exact_mut(rows).enumerate().take(g.in_c) {
        let plane = &input[c * g.in_h * g.in_w..(c + 1) * g.in_h * g.in_w];
        gather_channel(plane, g, p0, t, block, phases);
    }
}

/// [`gather`] for one input channel: its `k * k` rows of columns (`block`, `k * k x t`).
fn gather_channel(
    plane: &[f32],
    g: &ConvGeometry,
    p0: usize,
    t: usize,
    block: &mut [f32],
    phases: &mut Vec<f32>,
) {
    let (k, pad, sx) = (g.k, g.pad as isize, g.stride[1]);
    let phase_len = g.in_w.div_ceil(sx);
    phases.resize(sx * phase_len, 0.0);
    for ky in 0..k {
        let mut j = 0;
        while j < t {
            let p = p0 + j;
            let (oy, ox0) = (p / g.out_w, p % g.out_w);
            let run = (g.out_w - ox0).min(t - j);
            let iy = (oy * g.stride[0] + ky)
                .checked_sub(g.pad)
                .filter(|&iy| iy < g.in_h);
            let src = iy.map(|iy| &plane[iy * g.in_w..(iy + 1) * g.in_w]);
            if let (true, Some(src)) = (sx > 1, src) {
                split_phases(src, 0, sx, phase_len, phases);
            }
            for kx in 0..k {
                let r = ky * k + kx;
                let dst = &mut block[r * t + j..r * t + j + run];
                let Some(src) = src else {
                    dst.fill(0.0);
                    continue;
                };
                // Input column of output column ox: ox * sx + kx - pad.
                let shift = kx as isize - pad;
                if sx == 1 {
                    shifted_copy(dst, src, ox0 as isize + shift);
                } else {
                    let (from, offset) = tap_phase(phases, phase_len, g.in_w, sx, shift);
                    shifted_copy(dst, from, ox0 as isize + offset);
                }
            }
            j += run;
        }
    }
}

/// The per-core L2 size that sizes the conv tiles: Linux's sysfs entry for cpu0's level-2
/// cache, 1 MiB where there is none (read once).
pub(super) fn l2_bytes() -> usize {
    static L2: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *L2.get_or_init(|| {
        let dir = std::path::Path::new("/sys/devices/system/cpu/cpu0/cache/index2");
        let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
        let size = read("size");
        let kib = size
            .trim()
            .strip_suffix('K')
            .and_then(|k| k.parse::<usize>().ok());
        match (read("level").trim(), kib) {
            ("2", Some(kib)) if kib > 0 => kib.saturating_mul(1024),
            _ => 1 << 20,
        }
    })
}

/// Output positions per tile: the tile's columns should stay in L2 (the per-core L2 size,
/// clamped to 256 KiB-1 MiB), at least 64. A 1x1 conv reads its input in place, 2048
/// positions per tile where L2 holds 1 MiB or more (measured against 1024, 4096 and 8192 on the
/// 4-head YOLOv4 at 608 on the Intel VM with 2 MiB: its 1x1 layers took 150 ms at 2048, 160 ms
/// at 4096), 1024 below that. On the AMD VM (512 KiB L2), 512 KiB of columns and 1024
/// positions took yolov4 at 416 from 493 to 459 ms and yolov4-tiny from 82 to 79 ms against
/// 1 MiB and 2048 (alternating passes); 256 KiB and 512 were slower again.
fn tile_positions(g: &ConvGeometry) -> usize {
    let n = g.out_h * g.out_w;
    let l2 = l2_bytes().clamp(1 << 18, 1 << 20);
    if g.is_pointwise() {
        return n.clamp(1, if l2 >= 1 << 20 { 2048 } else { 1024 });
    }
    let budget = l2 / 4 / g.depth().max(1);
    let t = budget.clamp(64, 8192) / 16 * 16;
    t.min(n).max(1)
}

/// The smallest tile [`partition`] cuts a map into to give every thread a job.
const MIN_SPLIT_TILE: usize = 128;

/// How [`conv_into`] divides a convolution into jobs: `tiles` tiles of output positions per
/// image ([`Partition::tile`]) and `splits` blocks of output channels per tile.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Partition {
    pub(super) tiles: usize,
    pub(super) splits: usize,
    /// Output positions per image.
    n: usize,
}

impl Partition {
    /// The first position and the length of tile `i < tiles`: the map's blocks of 16 positions
    /// shared out as evenly as they go, so the tiles are whole blocks (but the map's last
    /// position) and within one block of each other. Tiles of one length `t` with the rest in
    /// the last one had left a 26 x 26 map as seven tiles of 96 positions and one of 4, whose
    /// jobs two threads took four apiece (384 positions against 292).
    pub(super) fn tile(&self, i: usize) -> (usize, usize) {
        let blocks = self.n.div_ceil(16);
        let edge = |i: usize| (i * blocks / self.tiles.max(1) * 16).min(self.n);
        (edge(i), edge(i + 1) - edge(i))
    }

    /// The longest tile's length rounded up to a block of 16 (at most the map).
    #[cfg(test)]
    fn t(&self) -> usize {
        self.n
            .div_ceil(16)
            .div_ceil(self.tiles.max(1))
            .saturating_mul(16)
            .min(self.n)
    }
}

/// The jobs of a convolution over `n` output positions and `out_c` channels, `batch` images,
/// on `threads` threads, with tiles of at most `max_t` positions. The tiles are of equal size
/// (a 40 x 40 map in tiles of at most 1024 is two tiles of 800, not 1024 and 576, which left
/// one thread idle for a fifth of the layer), and as many for every thread where up to twice
/// as many tiles allow it. When there are fewer tiles than two per thread,
/// each tile's channels are split into blocks (of at least 16) too: the split whose slowest
/// thread has the least work, counted in rows rounded up to the GEMM's 8-row register blocks,
/// among those giving two jobs per thread if any does (48 channels on two threads: two blocks
/// of 24, where three blocks of 16 took two rounds on one thread).
pub(super) fn partition(
    n: usize,
    out_c: usize,
    batch: usize,
    threads: usize,
    max_t: usize,
) -> Partition {
    let n = n.max(1);
    let images = batch.max(1);
    let threads = threads.max(1);
    let equal = |tiles: usize| n.div_ceil(tiles).next_multiple_of(16).min(n);
    let mut t = equal(n.div_ceil(max_t.max(1)));
    let mut tiles = n.div_ceil(t);
    // A few more, smaller tiles when that lets every thread take as many (7 tiles of an 80 x 80
    // map on two threads: 8 of 800 positions).
    if images * tiles >= 2 * threads
        && images * tiles < 16 * threads
        && let Some(even) = (tiles..2 * tiles)
            .map(equal)
            .find(|&e| (images * n.div_ceil(e)).is_multiple_of(threads))
    {
        t = even;
        tiles = n.div_ceil(t);
    }
    let most = out_c.div_ceil(16).max(1);
    // Fewer jobs than threads even with the channels in blocks of 16: smaller tiles, of at
    // least MIN_SPLIT_TILE positions (a 1x1 projection to 16 channels of a 40 x 40 map was one
    // 1600-position tile where L2 allows 2048, and ran on one of two threads).
    if images * tiles * most < threads {
        let wanted = threads.div_ceil(images * most).min(n / MIN_SPLIT_TILE);
        if wanted > tiles {
            t = equal(wanted);
            tiles = n.div_ceil(t);
        }
    }
    let mut splits = 1;
    if images * tiles < 2 * threads {
        let jobs = |s: usize| images * tiles * s;
        let enough = jobs(most) >= 2 * threads;
        let slowest = |s: usize| jobs(s).div_ceil(threads) * out_c.div_ceil(s).next_multiple_of(8);
        splits = (1..=most)
            .filter(|&s| !enough || jobs(s) >= 2 * threads)
            .min_by_key(|&s| (slowest(s), s))
            .unwrap_or(1);
    }
    Partition { tiles, splits, n }
}

/// One tile: `out[rows, p0..p0+t] = act(bias + weight · cols)` for image `x`, output channels
/// `rows`, in f32.
///
/// # Safety
/// `g` must be consistent ([`ConvGeometry::is_consistent`]), `x` hold `in_c * in_h * in_w`
/// floats, `weight` `out_c * in_c * k * k` and `bias` `out_c`; `rows.end <= out_c` and
/// `p0 + t <= out_h * out_w`. `out` must point to `out_c * out_h * out_w` writable floats of
/// this image that no other thread writes in rows `rows`, columns `p0..p0 + t`.
#[allow(clippy::too_many_arguments)]
unsafe fn tile(
    x: &[f32],
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
    out: OutPtr,
    (p0, t): (usize, usize),
    rows: std::ops::Range<usize>,
    (cols, phases, _): &mut TileScratch,
) {
    let n = g.out_h * g.out_w;
    let depth = g.depth();
    let (rhs, rhs_rs) = if g.is_pointwise() {
        (x[p0..].as_ptr(), n as isize)
    } else {
        cols.resize(depth * t, 0.0);
        gather(x, g, p0, t, cols, phases);
        (cols.as_ptr(), t as isize)
    };
    #[cfg(target_arch = "x86_64")]
    if let Some(kernel) = g.is_pointwise().then(|| pointwise_kernel(depth)).flatten() {
        // SAFETY: `pointwise_kernel` checked the kernel's CPU features; rhs is x from p0,
        // depth rows of n floats (x holds in_c * n), of which the kernel reads columns 0..t;
        // the caller owns rows `rows`, columns p0..p0 + t of `out` (row stride n), all of
        // which the kernel writes; weight holds out_c rows of depth and bias out_c.
        unsafe {
            kernel(
                std::slice::from_raw_parts(rhs, (depth - 1) * n + t),
                n,
                (depth, t),
                weight,
                bias,
                activation,
                out.0.add(p0),
                n,
                rows.clone(),
            );
        }
        return;
    }
    // SAFETY: lhs is rows of the out_c x depth weight (row-major), rhs depth x t with
    // row stride rhs_rs, dst rows x t with row stride n; all in bounds by construction
    // of the geometry. The output may not be initialised yet (see `conv_into`): with
    // `read_dst = false` the GEMM only writes it (alpha is then 0, and every path of
    // gemm 0.19 tests alpha for 0 before reading dst), so no bias fill comes first.
    unsafe {
        gemm::gemm(
            rows.len(),
            t,
            depth,
            out.0.add(rows.start * n + p0),
            1,
            n as isize,
            false,
            weight[rows.start * depth..].as_ptr(),
            1,
            depth as isize,
            rhs,
            1,
            rhs_rs,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
    // SAFETY: (the caller guarantees) rows `rows` of the tile, written by the GEMM above.
    unsafe { finish_rows(out, n, (p0, t), rows, bias, activation) };
}

/// `row = act(row + bias[o])` for rows `rows` of columns `p0..p0 + t` of an output at row
/// stride `n`.
///
/// # Safety
/// Those rows and columns of `out` are initialised and this thread's alone.
unsafe fn finish_rows(
    out: OutPtr,
    n: usize,
    (p0, t): (usize, usize),
    rows: std::ops::Range<usize>,
    bias: &[f32],
    activation: Activation,
) {
    for o in rows {
        // SAFETY: (the caller guarantees) row o of the tile.
        let row = unsafe { std::slice::from_raw_parts_mut(out.0.add(o * n + p0), t) };
        activate_slice_biased(row, bias[o], activation);
    }
}

/// One tile of the bf16 convolution `g` of `columns` (see [`tile`]): the kernel adds the bias
/// and applies the activation.
///
/// # Safety
/// [`reduced_available`] and `weight.fits(g)` (else the output is not written); `columns` are
/// `g`'s (a packed image of `g`, or the input image of a pointwise `g`), `bias` holds `out_c`
/// floats; the rest as [`tile`]'s.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_bf16(
    columns: crate::nn::cpu_bf16::Columns,
    g: &ConvGeometry,
    weight: &ReducedWeights,
    bias: &[f32],
    activation: Activation,
    out: OutRows,
    (p0, t): (usize, usize),
    rows: std::ops::Range<usize>,
    packed: &mut crate::nn::cpu_bf16::Bf16Scratch,
) {
    let n = g.out_h * g.out_w;
    // SAFETY: (the caller guarantees) a bf16 kernel, the weights' shape, the tile in the
    // output and its rows and columns owned by this job, all of which the kernel writes.
    unsafe {
        crate::nn::cpu_bf16::gemm_bf16(
            weight,
            rows.clone(),
            columns,
            (p0, t),
            (bias, activation),
            out.add(p0),
            n,
            packed,
        );
    }
}

/// Reductions up to this depth run [`pointwise_avx2`] instead of the GEMM (on AVX2 CPUs
/// without AVX-512; those with it run [`pointwise_avx512`] at every depth). On the Zen 1 VM yolo-fastest-1.1's
/// expansions from 8 channels took 6-28% less time that way (three alternating runs), while
/// those from 16-48 channels to 96-224 took 12-50% more: past a few channels the GEMM's packed,
/// L1-blocked panels win over re-reading the input rows for every 4 output channels.
#[cfg(target_arch = "x86_64")]
const POINTWISE_DIRECT_MAX_DEPTH: usize = 8;

/// Whether a 1x1 convolution over `depth` input channels takes [`pointwise_avx2`].
#[cfg(target_arch = "x86_64")]
fn pointwise_direct(depth: usize) -> bool {
    (1..=POINTWISE_DIRECT_MAX_DEPTH).contains(&depth)
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
        && !std::arch::is_x86_feature_detected!("avx512f")
}

/// A 1x1 convolution tile with a short reduction (MobileNet-style expand and project layers):
/// `out[o, 0..t] = act(bias[o] + sum_c weight[o, c] * x[c, 0..t])` for `o` in `rows`, in
/// register blocks of 4 channels by 3 vectors (each input vector loaded once for the 4
/// channels, each weight broadcast once for the 3 vectors), the sums in channel order; each
/// block of 4 rows gets its bias and activation while it is still in L1, instead of a pass over
/// the whole tile after a GEMM (which also packs both operands, for a reduction of only a few).
///
/// # Safety
/// The CPU must support AVX2 and FMA. `x` holds `depth` rows at stride `x_stride` of which
/// columns `0..t` are read (`x.len() >= (depth - 1) * x_stride + t`, `depth >= 1`; slicing
/// checks it), `weight` at least `rows.end * depth` floats, `bias` at least `rows.end`, and `out` points to rows
/// `rows` (at stride `out_stride`) of `t` writable floats that no other thread writes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn pointwise_avx2(
    x: &[f32],
    x_stride: usize,
    (depth, t): (usize, usize),
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
    out: *mut f32,
    out_stride: usize,
    rows: std::ops::Range<usize>,
) {
    use std::arch::x86_64::*;

    /// The operands every block reads (see the kernel's arguments).
    struct Operands<'a> {
        x: &'a [f32],
        x_stride: usize,
        depth: usize,
        t: usize,
        w: &'a [f32],
        out: *mut f32,
        out_stride: usize,
    }

    /// Channels `o0..o0 + R`, columns `p..p + 8 G` (the last vector masked to `t`).
    ///
    /// # Safety
    /// As the kernel's, with `o0 + R <= rows.end` and `p + 8 (G - 1) < t`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn block<const R: usize, const G: usize>(op: &Operands, o0: usize, p: usize) {
        let Operands {
            x,
            x_stride,
            depth,
            t,
            w,
            out,
            out_stride,
        } = *op;
        let tail = (t - p).min(8 * G) - 8 * (G - 1);
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(tail as i32), lanes);
        let mut acc = [[_mm256_setzero_ps(); G]; R];
        for c in 0..depth {
            let from = x[c * x_stride + p..].as_ptr();
            let mut v = [_mm256_setzero_ps(); G];
            for (j, v) in v.iter_mut().enumerate() {
                // SAFETY: columns p + 8 j .. of row c: a whole vector below t, or the masked
                // last one (lanes at or past t are not read).
                *v = unsafe {
                    if j + 1 < G || tail == 8 {
                        _mm256_loadu_ps(from.add(8 * j))
                    } else {
                        _mm256_maskload_ps(from.add(8 * j), mask)
                    }
                };
            }
            for (i, row) in acc.iter_mut().enumerate() {
                let wv = _mm256_set1_ps(w[(o0 + i) * depth + c]);
                for (a, v) in row.iter_mut().zip(&v) {
                    *a = _mm256_fmadd_ps(wv, *v, *a);
                }
            }
        }
        for (i, row) in acc.iter().enumerate() {
            // SAFETY: row o0 + i of the caller's rows, columns p..p + 8 G clipped to t.
            let dst = unsafe { out.add((o0 + i) * out_stride + p) };
            for (j, a) in row.iter().enumerate() {
                if j + 1 < G || tail == 8 {
                    // SAFETY: a whole vector below t.
                    unsafe { _mm256_storeu_ps(dst.add(8 * j), *a) };
                } else {
                    let mut lanes = [0.0f32; 8];
                    // SAFETY: `lanes` holds 8 floats; `tail` of them are below t.
                    unsafe {
                        _mm256_storeu_ps(lanes.as_mut_ptr(), *a);
                        std::ptr::copy_nonoverlapping(lanes.as_ptr(), dst.add(8 * j), tail);
                    }
                }
            }
        }
    }

    /// Channels `o0..o0 + R` over all `t` columns.
    ///
    /// # Safety
    /// As the kernel's, with `o0 + R <= rows.end`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn band<const R: usize>(op: &Operands, o0: usize) {
        let mut p = 0;
        // SAFETY: (all calls) the blocks' columns start below t, as `block` requires.
        unsafe {
            while p + 24 <= op.t {
                block::<R, 3>(op, o0, p);
                p += 24;
            }
            while p < op.t {
                block::<R, 1>(op, o0, p);
                p += 8;
            }
        }
    }

    let op = Operands {
        x,
        x_stride,
        depth,
        t,
        w: weight,
        out,
        out_stride,
    };
    let mut o0 = rows.start;
    while o0 < rows.end {
        let done = if rows.end - o0 >= 4 { 4 } else { 1 };
        // SAFETY: o0 + done <= rows.end, the caller's guarantees otherwise.
        unsafe {
            match done {
                4 => band::<4>(&op, o0),
                _ => band::<1>(&op, o0),
            }
        }
        for (o, &b) in bias.iter().enumerate().skip(o0).take(done) {
            // SAFETY: row o of the caller's rows, just written over columns 0..t.
            let row = unsafe { std::slice::from_raw_parts_mut(out.add(o * out_stride), t) };
            activate_slice_biased(row, b, activation);
        }
        o0 += done;
    }
}

/// Whether 1x1 convolution tiles run [`pointwise_avx512`] (CPUs with AVX-512F).
#[cfg(target_arch = "x86_64")]
fn pointwise_wide() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
}

/// A pointwise kernel's signature (see [`pointwise_avx2`]).
#[cfg(target_arch = "x86_64")]
type PointwiseKernel = unsafe fn(
    &[f32],
    usize,
    (usize, usize),
    &[f32],
    &[f32],
    Activation,
    *mut f32,
    usize,
    std::ops::Range<usize>,
);

/// The direct kernel a 1x1 convolution tile over `depth` input channels runs on this CPU, if
/// any ([`pointwise_avx512`] at every depth with AVX-512F, else [`pointwise_avx2`] for short
/// reductions); `None`: the GEMM.
#[cfg(target_arch = "x86_64")]
fn pointwise_kernel(depth: usize) -> Option<PointwiseKernel> {
    if pointwise_wide() {
        Some(pointwise_avx512)
    } else if pointwise_direct(depth) {
        Some(pointwise_avx2)
    } else {
        None
    }
}

/// Output channels per register block of [`pointwise_avx512`].
#[cfg(target_arch = "x86_64")]
const WIDE_ROWS: usize = 6;
/// Vectors of 16 columns per register block of [`pointwise_avx512`].
#[cfg(target_arch = "x86_64")]
const WIDE_VECTORS: usize = 4;
/// Input channels [`pointwise_avx512`] sums over before it moves to the next block of output
/// channels: 512 rows of 64 columns are 128 KiB of input, which stay in L2 while every block of
/// output channels reads them. Without this limit the 13 x 13 3x3 layers that run as 1x1
/// convolutions over 4608 channels (yolov4 at 416) took 1.20-1.24x the `gemm` crate's time,
/// reading 1.2 MB of input per block from L3; with it a 512 -> 1024 one took 9.35 ms against
/// 9.47 (4 alternating fresh processes, Zen 4 VM), and 384, 512 and 1024 channels were within
/// 1% of each other (256: 1% slower).
#[cfg(target_arch = "x86_64")]
const WIDE_CHANNELS: usize = 512;
/// Columns [`pointwise_avx512`] runs every block of output channels over before it moves on:
/// the weights are read once per span (the deep layers' run as 1x1 convolutions hold 4.7 MB
/// per job), the span's input (with [`WIDE_CHANNELS`], 512 KiB) is read from L2 by each
/// block. Against one 64-column block per span, the 13 x 13 3x3 layers of one-layer networks
/// took 0.95 and 0.98 of the time (512 -> 1024), 0.80 and 1.01 (512 -> 512) in two start
/// orders of 40 alternating passes on the Zen 4 VM, and yolov4 416's 1x1 layers 0.98 and 1.05
/// (within this VM's noise).
#[cfg(target_arch = "x86_64")]
const WIDE_SPAN: usize = 256;

/// A 1x1 convolution tile with AVX-512: `out[o, 0..t] = act(bias[o] + sum_c weight[o, c] *
/// x[c, 0..t])` for `o` in `rows`, read from the NCHW input and the row-major weights in place
/// (the `gemm` crate packs both operands for every tile, then a second pass adds the bias and
/// applies the activation). Register blocks of 6 channels by 64 columns (24 accumulators; per
/// input channel 4 vector loads and 6 broadcast weights); the input channels in runs of
/// [`WIDE_CHANNELS`], the partial sums kept in the output between runs, so every sum is taken
/// in channel order as one f32 accumulator would; the columns in spans of [`WIDE_SPAN`]; after
/// the last run the bias is added and leaky applied in the registers before the store, and
/// other activations run over each span of the tile's rows while they are in cache. On the Zen 4 VM (f32, 2 threads,
/// fresh processes in alternating order) yolov4 at 416's 1x1 layers took 0.79-0.97 of the
/// GEMM's time and its 13 x 13 3x3 layers (1x1 over their image's columns) 0.97-1.00, the
/// whole pass 0.98; yolo-fastest-1.1's passes 0.91-0.93 (2 x 300 alternating passes).
///
/// # Safety
/// The CPU must support AVX-512F; `out` as [`pointwise_avx2`]'s. The slices' lengths are
/// checked (a panic, as [`pointwise_avx2`]'s indexing).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn pointwise_avx512(
    x: &[f32],
    x_stride: usize,
    (depth, t): (usize, usize),
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
    out: *mut f32,
    out_stride: usize,
    rows: std::ops::Range<usize>,
) {
    use std::arch::x86_64::*;

    /// The operands every block reads (see the kernel's arguments).
    struct Operands {
        x: *const f32,
        x_stride: usize,
        depth: usize,
        w: *const f32,
        bias: *const f32,
        leaky: bool,
        out: *mut f32,
        out_stride: usize,
    }

    /// Channels `o0..o0 + R`, columns `p..p + 16 (G - 1) + tail`.
    ///
    /// # Safety
    /// As the kernel's, with `o0 + R <= rows.end`, `1 <= tail <= 16` and the columns below t.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn block<const R: usize, const G: usize>(
        op: &Operands,
        o0: usize,
        p: usize,
        tail: usize,
        channels: std::ops::Range<usize>,
    ) {
        let mask: __mmask16 = if tail >= 16 {
            0xffff
        } else {
            ((1u32 << tail) - 1) as u16
        };
        let (first, last) = (channels.start == 0, channels.end == op.depth);
        let mut acc = [[_mm512_setzero_ps(); G]; R];
        // SAFETY: (all pointer arithmetic and accesses below) columns p.. of rows c < depth of
        // x (the last vector masked to the tile), weights of rows o0 + i < rows.end, bias
        // and output rows likewise, as the caller guarantees; the output's partial sums are
        // read only after an earlier block of channels wrote them.
        unsafe {
            if !first {
                for (i, acc) in acc.iter_mut().enumerate() {
                    let dst = op.out.add((o0 + i) * op.out_stride + p);
                    for (j, a) in acc.iter_mut().enumerate() {
                        *a = if j + 1 < G {
                            _mm512_loadu_ps(dst.add(16 * j))
                        } else {
                            _mm512_maskz_loadu_ps(mask, dst.add(16 * j))
                        };
                    }
                }
            }
            let from = op.x.add(p);
            let w = op.w.add(o0 * op.depth);
            for c in channels {
                let row = from.add(c * op.x_stride);
                let mut v = [_mm512_setzero_ps(); G];
                for (j, v) in v.iter_mut().enumerate() {
                    *v = if j + 1 < G {
                        _mm512_loadu_ps(row.add(16 * j))
                    } else {
                        _mm512_maskz_loadu_ps(mask, row.add(16 * j))
                    };
                }
                for (i, acc) in acc.iter_mut().enumerate() {
                    let wv = _mm512_set1_ps(*w.add(i * op.depth + c));
                    for (a, v) in acc.iter_mut().zip(&v) {
                        *a = _mm512_fmadd_ps(wv, *v, *a);
                    }
                }
            }
            for (i, acc) in acc.iter().enumerate() {
                let b = _mm512_set1_ps(*op.bias.add(o0 + i));
                let dst = op.out.add((o0 + i) * op.out_stride + p);
                for (j, a) in acc.iter().enumerate() {
                    let mut a = *a;
                    if last {
                        a = _mm512_add_ps(a, b);
                    }
                    if last && op.leaky {
                        a = leaky_avx512(a);
                    }
                    if j + 1 < G {
                        _mm512_storeu_ps(dst.add(16 * j), a);
                    } else {
                        _mm512_mask_storeu_ps(dst.add(16 * j), mask, a);
                    }
                }
            }
        }
    }

    macro_rules! dispatch {
        ($op:expr, $o:expr, $p:expr, $tail:expr, $c:expr, $r:expr, $g:expr; $($rr:literal),*; $($gg:literal),*) => {
            dispatch!(@rows $op, $o, $p, $tail, $c, $r, $g; [$($rr),*]; [$($gg),*])
        };
        (@rows $op:expr, $o:expr, $p:expr, $tail:expr, $c:expr, $r:expr, $g:expr; [$($rr:literal),*]; $gs:tt) => {
            match $r {
                $($rr => dispatch!(@cols $op, $o, $p, $tail, $c, $rr, $g; $gs),)*
                _ => unreachable!(),
            }
        };
        (@cols $op:expr, $o:expr, $p:expr, $tail:expr, $c:expr, $rr:literal, $g:expr; [$($gg:literal),*]) => {
            match $g {
                $($gg => block::<$rr, $gg>($op, $o, $p, $tail, $c.clone()),)*
                _ => unreachable!(),
            }
        };
    }

    assert!(
        depth >= 1
            && x.len() >= (depth - 1) * x_stride + t
            && weight.len() >= rows.end * depth
            && bias.len() >= rows.end,
        "pointwise_avx512: operands shorter than the tile"
    );
    let (leaky, rest) = fused_leaky(activation);
    let op = Operands {
        x: x.as_ptr(),
        x_stride,
        depth,
        w: weight.as_ptr(),
        bias: bias.as_ptr(),
        leaky,
        out,
        out_stride,
    };
    let width = 16 * WIDE_VECTORS;
    let mut q = 0;
    while q < t {
        let span = (t - q).min(WIDE_SPAN);
        let mut c0 = 0;
        while c0 < depth {
            let channels = c0..(c0 + WIDE_CHANNELS).min(depth);
            let mut o = rows.start;
            while o < rows.end {
                let r = (rows.end - o).min(WIDE_ROWS);
                let mut p = q;
                while p < q + span {
                    let cols = (q + span - p).min(width);
                    let g = cols.div_ceil(16);
                    let tail = cols - 16 * (g - 1);
                    // SAFETY: o + r <= rows.end, columns p..p + cols below t, tail in 1..=16;
                    // the channels before c0 were summed into these rows and columns.
                    unsafe {
                        dispatch!(&op, o, p, tail, channels, r, g; 1, 2, 3, 4, 5, 6; 1, 2, 3, 4)
                    };
                    p += cols;
                }
                o += r;
            }
            c0 = channels.end;
        }
        if rest != Activation::Linear {
            for o in rows.clone() {
                // SAFETY: row o of the caller's rows, columns q..q + span just written.
                let row =
                    unsafe { std::slice::from_raw_parts_mut(out.add(o * out_stride + q), span) };
                activate_slice(row, rest);
            }
        }
        q += span;
    }
}

/// The sizes of a convolution's operands, checked: `(out_h * out_w, values per input image,
/// values per output image, output values)`, or `None` when the geometry is not one
/// [`ConvGeometry::new`] gives or a length (`input_len` values of input) disagrees with it.
/// Every pointer the conv kernels form is derived from these lengths.
pub(super) fn checked_sizes(
    input_len: usize,
    batch: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
) -> Option<(usize, usize, usize, usize)> {
    if !g.is_consistent() {
        return None;
    }
    let (n, in_len) = (g.out_h * g.out_w, g.in_c * g.in_h * g.in_w);
    let out_len = g.out_c * n;
    let total = batch.checked_mul(out_len)?;
    let fits = input_len == batch.checked_mul(in_len)?
        && weight.len() == g.out_c * g.depth()
        && bias.len() == g.out_c;
    fits.then_some((n, in_len, out_len, total))
}

/// `batch` images of `input` (NCHW, `batch x in_c x in_h x in_w`) through the convolution of
/// `weight` (`out_c x in_c x k x k`) and `bias` (`out_c`); returns the NCHW output floats.
///
/// `None`, before any work, when the slices' lengths disagree with the geometry or the
/// geometry is not one [`ConvGeometry::new`] gives: every pointer the tiles form is derived
/// from these checked lengths. `reduced` weights are used only when their shape matches and
/// a bf16 kernel is usable; otherwise the f32 weights serve.
pub fn conv_into(
    input: &[f32],
    batch: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
    reduced: Option<&ReducedWeights>,
) -> Option<Vec<f32>> {
    let operands = (weight, bias, activation);
    match conv_map_into(Values::F32(input), batch, g, operands, reduced, false)? {
        MapData::F32(out) => Some(out),
        MapData::Bf16(_) => None,
    }
}

/// [`conv_into`] of an f32 or a bf16 map (bf16 read by the bf16 kernels as it is, widened for
/// the f32 ones); with `bf16_out`, the bf16 kernels write a bf16 map (rounded after bias and
/// activation, see `cpu_maps`), which only they do: a convolution that runs in f32 gives f32.
pub(crate) fn conv_map_into(
    input: Values,
    batch: usize,
    g: &ConvGeometry,
    (weight, bias, activation): ConvOperands,
    reduced: Option<&ReducedWeights>,
    bf16_out: bool,
) -> Option<MapData> {
    // A bf16 map has an even number of values (`cpu_maps`): whole floats of pairs.
    let bf16_out = bf16_out && (g.out_c * g.out_h * g.out_w * batch).is_multiple_of(2);
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(reduced) = reduced.filter(|w| w.fits(g) && reduced_available()) {
            // Stride-1 3x3 convolutions by Winograd's F(2x2, 3x3) with bf16 products where
            // it applies (AVX-512 BF16), else the direct bf16 tiles.
            if let Some(out) = crate::nn::cpu_winograd::conv_into_bf16(
                input,
                batch,
                g,
                (weight, bias, activation),
                reduced,
                bf16_out,
            ) {
                return Some(out);
            }
            let sizes = checked_sizes(input.len(), batch, g, weight, bias)?;
            let operands = (reduced, bias, activation);
            if let Some(out) = conv_bf16(input, batch, g, operands, sizes, bf16_out) {
                return Some(out);
            }
        }
    }
    let _ = (reduced, bf16_out);
    let input = input.to_f32();
    #[cfg(target_arch = "x86_64")]
    {
        // Stride-1 3x3 convolutions in f32 by Winograd's F(2x2, 3x3) where it applies.
        if let Some(out) =
            crate::nn::cpu_winograd::conv_into(&input, batch, g, weight, bias, activation)
        {
            return Some(MapData::F32(out));
        }
    }
    im2col_into(&input, batch, g, (weight, bias, activation)).map(MapData::F32)
}

/// [`conv_into`] by im2col + GEMM (no Winograd): the operands checked the same way.
fn im2col_into(
    input: &[f32],
    batch: usize,
    g: &ConvGeometry,
    operands: ConvOperands,
) -> Option<Vec<f32>> {
    let (weight, bias) = (operands.0, operands.1);
    let sizes = checked_sizes(input.len(), batch, g, weight, bias)?;
    if sizes.3 == 0 {
        return Some(Vec::new());
    }
    via_image_columns(input, batch, g, operands)
        .or_else(|| Some(conv_tiles(input, batch, g, operands, sizes)))
}

/// [`conv_into`] in f32 by im2col + GEMM, for comparing the Winograd kernel with.
#[cfg(all(test, target_arch = "x86_64"))]
pub(super) fn conv_im2col(
    input: &[f32],
    batch: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
) -> Option<Vec<f32>> {
    im2col_into(input, batch, g, (weight, bias, activation))
}

/// [`conv_into`] by the direct bf16 tiles (no Winograd), for comparing the bf16 Winograd path
/// with: `None` where there is no bf16 kernel or the weights do not fit `g`.
#[cfg(all(test, target_arch = "x86_64"))]
pub(super) fn conv_bf16_direct(
    input: &[f32],
    batch: usize,
    g: &ConvGeometry,
    (weight, bias, activation): ConvOperands,
    reduced: &ReducedWeights,
) -> Option<Vec<f32>> {
    let sizes = checked_sizes(input.len(), batch, g, weight, bias)?;
    let operands = (reduced, bias, activation);
    match (reduced.fits(g) && reduced_available())
        .then(|| conv_bf16(Values::F32(input), batch, g, operands, sizes, false))??
    {
        MapData::F32(out) => Some(out),
        MapData::Bf16(_) => None,
    }
}

/// A convolution's weights, bias and activation.
type ConvOperands<'a> = (&'a [f32], &'a [f32], Activation);

/// [`conv_into`] in f32, in tiles of output positions (see the module doc), for operands
/// whose `sizes` [`checked_sizes`] gave (at least one output float).
fn conv_tiles(
    input: &[f32],
    batch: usize,
    g: &ConvGeometry,
    (weight, bias, activation): ConvOperands,
    sizes: (usize, usize, usize, usize),
) -> Vec<f32> {
    let in_len = sizes.1;
    let job = |b: usize, out: OutRows, tile_range, rows, scratch: &mut TileScratch| {
        let x = &input[b * in_len..(b + 1) * in_len];
        let OutRows::F32(out) = out else {
            unreachable!("run_tiles gives an f32 output where it was asked for one")
        };
        // SAFETY: (run_tiles guarantees) the job's part of image b's output; x, weight and
        // bias have the geometry's lengths (checked by the caller).
        unsafe {
            tile(
                x,
                g,
                weight,
                bias,
                activation,
                OutPtr(out),
                tile_range,
                rows,
                scratch,
            )
        };
    };
    // SAFETY: `tile` writes all of its rows and columns.
    unsafe { run_tiles(g, batch, sizes, tile_positions(g), false, job) }
}

/// Output positions per tile of a bf16 convolution `g`, for [`partition`] on `threads`
/// threads: at most the f32 path's ([`tile_positions`]), and no more than two tiles per thread
/// need, so that the channels are split only where those tiles would be under 128 positions
/// (13 x 13 maps, which then are one tile). Every job rounds (1x1) or copies (k x k) its own
/// columns, once for each block of channels its tile is split into, and the bf16 kernels pack
/// them 64 to 256 positions at a time whatever the tile. The f32 tiles had split a 52 x 52 1x1 conv
/// to 128 channels into two tiles of two channel blocks, each block rounding its tile's 1352
/// positions of input, and a 13 x 13 3x3 conv into three tiles (64, 64 and 41 positions) of
/// two channel blocks.
#[cfg(target_arch = "x86_64")]
fn bf16_tile_positions(g: &ConvGeometry, threads: usize) -> usize {
    let n = g.out_h * g.out_w;
    let per_job = n.div_ceil(2 * threads.max(1));
    if per_job < 128 {
        return n;
    }
    per_job.next_multiple_of(16).min(tile_positions(g))
}

/// [`conv_into`] in bf16 (for operands whose `sizes` [`checked_sizes`] gave, and weights that
/// fit `g`, on a CPU with a bf16 kernel): each image packed once
/// ([`crate::nn::cpu_bf16::PackedImage`]) and its tiles' columns copied from it, or, for a
/// pointwise `g`, the columns rounded (or, from a bf16 map, interleaved) from the image itself
/// tile by tile; a bf16 map out with `bf16_out` (an even output count, checked by the caller).
/// `None` where an image cannot be packed (a CPU without AVX-512F, which no bf16 kernel's CPU
/// is).
#[cfg(target_arch = "x86_64")]
fn conv_bf16(
    input: Values,
    batch: usize,
    g: &ConvGeometry,
    (weight, bias, activation): (&ReducedWeights, &[f32], Activation),
    sizes: (usize, usize, usize, usize),
    bf16_out: bool,
) -> Option<MapData> {
    use crate::nn::cpu_bf16::{Columns, PackedImage};
    let (n, in_len) = (sizes.0, sizes.1);
    let image = |b: usize| input.get(b * in_len..(b + 1) * in_len);
    let images: Vec<PackedImage> = if g.is_pointwise() {
        Vec::new()
    } else {
        (0..batch)
            .filter_map(|b| PackedImage::from_values(image(b)?, g))
            .collect()
    };
    let out = (g.is_pointwise() || images.len() == batch).then(|| {
        let job = |b: usize, out, tile_range, rows, scratch: &mut TileScratch| {
            let columns = match images.get(b) {
                Some(image) => Columns::Image(image),
                None => Columns::Matrix {
                    cols: image(b).unwrap_or_else(|| unreachable!("sizes checked the input")),
                    stride: n,
                },
            };
            // SAFETY: (run_tiles guarantees) the job's part of image b's output; the caller
            // checked the bf16 kernel, the weights' shape and the bias's length; the columns
            // are g's (a pointwise g's are its input).
            unsafe {
                tile_bf16(
                    columns,
                    g,
                    weight,
                    bias,
                    activation,
                    out,
                    tile_range,
                    rows,
                    &mut scratch.2,
                )
            };
        };
        let threads = rayon::current_num_threads();
        let max_t = bf16_tile_positions(g, threads);
        // SAFETY: `tile_bf16` writes all of its rows and columns (the caller checked the
        // kernel and the weights).
        let out = unsafe { run_tiles(g, batch, sizes, max_t, bf16_out, job) };
        if bf16_out {
            MapData::Bf16(out)
        } else {
            MapData::F32(out)
        }
    });
    for image in images {
        image.give_back();
    }
    out
}

/// Runs `job(image, output of that image, (p0, t), rows, scratch)` for every tile of
/// [`partition`] (tiles of at most `max_t` positions) over `batch` images of a convolution's
/// output (`sizes` from [`checked_sizes`]), on rayon's threads, each with its thread's
/// [`TileScratch`]; returns the output (empty, with no job run, when it has no value): f32
/// values, or with `bf16_out` bf16 ones in pairs (an even count, checked by the caller). The
/// jobs' rows and columns partition the output.
///
/// # Safety
/// Each job must write all of its rows and columns of the output (and nothing else of it):
/// the output is returned as initialised.
unsafe fn run_tiles(
    g: &ConvGeometry,
    batch: usize,
    (n, _, out_len, total): (usize, usize, usize, usize),
    max_t: usize,
    bf16_out: bool,
    job: impl Fn(usize, OutRows, (usize, usize), std::ops::Range<usize>, &mut TileScratch) + Sync,
) -> Vec<f32> {
    if total == 0 {
        return Vec::new();
    }
    // Not zeroed: every element is written by exactly one job before anything reads it.
    // Zeroing took ~4% of a small network's time, single-threaded.
    let floats = if bf16_out { total / 2 } else { total };
    let mut out = buffer(floats);
    let threads = rayon::current_num_threads().max(1);
    let part = partition(n, g.out_c, batch, threads, max_t);
    let (tiles, splits) = (part.tiles, part.splits);
    let base = if bf16_out {
        OutRows::Bf16(out.as_mut_ptr().cast::<u16>())
    } else {
        OutRows::F32(out.as_mut_ptr())
    };
    let block = g.out_c.div_ceil(splits);
    let jobs = batch * tiles * splits;
    (0..jobs).into_par_iter().for_each(|j| {
        let (b, rest) = (j / (tiles * splits), j % (tiles * splits));
        let (i, s) = (rest / splits, rest % splits);
        let rows = s * block..((s + 1) * block).min(g.out_c);
        if rows.is_empty() {
            return;
        }
        let (p0, len) = part.tile(i);
        // A job runs no rayon work, so the thread's scratch is borrowed once at a time.
        TILE_SCRATCH.with_borrow_mut(|scratch| {
            // SAFETY: image b's output starts at b * out_len < total; this job owns rows
            // `rows` of columns p0..p0 + len of it only, disjoint from every other job.
            let out = unsafe { base.add(b * out_len) };
            job(b, out, (p0, len), rows, scratch)
        });
    });
    // SAFETY: the jobs above initialised all `batch * out_len` values, `floats` floats (the
    // caller guarantees).
    unsafe { out.set_len(floats) };
    out
}

/// Largest column matrix [`via_image_columns`] gathers (floats; 8 MiB).
const IMAGE_COLUMNS_MAX: usize = 2 << 20;

/// Convolutions whose weights outweigh their columns (`out_c >= out_h * out_w`: the deep
/// layers of small maps, e.g. yolov4-tiny's 512-channel 3x3 convs at 13 x 13, 9.4 MB of
/// weights): the image's whole column matrix, gathered once (channels in parallel), then run
/// as the 1x1 convolution over `in_c * k * k` channels that it is (for an `input` and operands
/// [`conv_into`] checked). The tiled path would stream all the weights once per tile of
/// positions and, with fewer tiles than threads, gather each tile's columns once per block of
/// channels. On the Zen 1 VM this took yolov4-tiny's two 512 x 13 x 13 layers from 51-52 to
/// 36-39 ms (their per-pass medians, in a slow phase where a pass took ~240 ms; alternating
/// runs) and whole passes from 131.7 to 128.6 ms (medians of 30 alternating, faster phase);
/// the 4-head YOLOv4's 1024 x 19 x 19 layers changed by less than the noise. `None` (nothing
/// done) where it does not apply: 1x1 convs, batches, larger maps, columns over
/// [`IMAGE_COLUMNS_MAX`].
fn via_image_columns(
    input: &[f32],
    batch: usize,
    g: &ConvGeometry,
    (weight, bias, activation): ConvOperands,
) -> Option<Vec<f32>> {
    let (n, depth) = (g.out_h * g.out_w, g.depth());
    let len = depth.checked_mul(n)?;
    let plane = g.in_h * g.in_w;
    if g.is_pointwise() || batch != 1 || plane == 0 || g.out_c < n || len > IMAGE_COLUMNS_MAX {
        return None;
    }
    let flat = ConvGeometry::new(depth, g.out_h, g.out_w, g.out_c, 1, [1, 1], 0)?;
    let mut cols = buffer(len);
    cols.resize(len, 0.0);
    cols.par_chunks_mut(g.k * g.k * n)
        .zip(input.par_chunks(plane))
        .with_min_len(8)
        .for_each_init(Vec::new, |phases, (block, plane)| {
            gather_channel(plane, g, 0, n, block, phases);
        });
    let out = conv_into(&cols, 1, &flat, weight, bias, activation, None);
    crate::nn::buffers::give_back(cols);
    out
}

/// Per-thread buffers of the depthwise kernel.
#[derive(Default)]
struct DepthwiseScratch {
    /// The padded, phase-split plane (plus slack).
    plane: Vec<f32>,
    /// The taps: (offset in the plane from an output row's start, weight).
    taps: Vec<(usize, f32)>,
    /// The geometry `plane` was laid out for: its zero borders are still zero
    /// when the next plane has the same one, and only the interior is copied.
    layout: Option<ConvGeometry>,
}

thread_local! {
    /// Each thread's [`DepthwiseScratch`], kept from one plane and layer to the next, as the
    /// conv tiles' scratch is (one per rayon task, `for_each_init`, allocated and zeroed its
    /// bordered plane every few planes: yolo-fastest-1.1's depthwise layers at 320 took 0.87-1.00
    /// of their time with this one, eight alternating fresh-process rounds on the Zen 4 VM).
    static DEPTHWISE_SCRATCH: std::cell::RefCell<DepthwiseScratch> =
        std::cell::RefCell::new(DepthwiseScratch::default());
}

/// Floats of slack after the padded plane: a register block of [`depthwise_rows_avx512`]
/// reads fewer than one vector (16 floats) past the end of the last row's outputs.
const PLANE_SLACK: usize = 64;

/// Whether the depthwise kernels apply `activation` as they store (leaky), and what is then
/// left to apply in a pass of its own (`Linear`: nothing).
pub(super) fn fused_leaky(activation: Activation) -> (bool, Activation) {
    match activation {
        Activation::Leaky => (true, Activation::Linear),
        other => (false, other),
    }
}

/// One depthwise plane, `dst = bias + conv(src, w)` (every element of `dst` is written), and
/// leaky where asked (`w` is the weights, the bias and whether to apply darknet's leaky). The
/// input is copied once into a zero-bordered `(h + 2p) x (w + 2p)` scratch plane whose rows
/// are split into their `stride_x` phases, so that each kernel tap of an output row is one
/// contiguous multiply-add: output column `ox` of tap `(ky, kx)` reads row `oy * stride_y +
/// ky`, phase `kx % stride_x`, at `ox + kx / stride_x`.
fn depthwise_plane(
    src: &[f32],
    g: &ConvGeometry,
    w: (&[f32], f32, bool),
    dst: &mut [MaybeUninit<f32>],
    scratch: &mut DepthwiseScratch,
) {
    let rows = prepare_depthwise_plane(src, g, w, scratch);
    run_rows(&rows, dst);
}

/// [`DepthwiseRows`] into `dst` (every element of its `out_h` rows written) with the widest
/// SIMD this CPU has.
fn run_rows(rows: &DepthwiseRows, dst: &mut [MaybeUninit<f32>]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above); `rows` is in bounds by
            // construction.
            return unsafe { depthwise_rows_avx512(rows, dst) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above); `rows` is in bounds
            // by construction.
            return unsafe { depthwise_rows_avx2(rows, dst) };
        }
    }
    depthwise_rows(rows, dst);
}

/// Lays out one input plane for [`DepthwiseRows`] (see [`depthwise_plane`]).
fn prepare_depthwise_plane<'a>(
    src: &[f32],
    g: &ConvGeometry,
    (w, bias, leaky): (&[f32], f32, bool),
    scratch: &'a mut DepthwiseScratch,
) -> DepthwiseRows<'a> {
    let DepthwiseScratch {
        plane,
        taps,
        layout,
    } = scratch;
    let (k, p, [sy, sx]) = (g.k, g.pad, g.stride);
    let (ph, pw) = (g.in_h + 2 * p, g.in_w + 2 * p);
    let phase_len = pw.div_ceil(sx);
    let row_len = sx * phase_len;
    if *layout != Some(*g) {
        plane.clear();
        plane.resize(ph * row_len + PLANE_SLACK, 0.0);
        *layout = Some(*g);
    }
    if sx == 1 {
        copy_rows(
            src,
            (g.in_h, g.in_w),
            &mut plane[p * row_len + p..],
            row_len,
        );
    } else {
        for (y, line) in src.chunks_exact(g.in_w.max(1)).take(g.in_h).enumerate() {
            let padded = &mut plane[(y + p) * row_len..(y + p + 1) * row_len];
            split_phases(line, p, sx, phase_len, padded);
        }
    }
    taps.clear();
    taps.extend((0..k * k).map(|t| {
        let (ky, kx) = (t / k, t % k);
        (ky * row_len + (kx % sx) * phase_len + kx / sx, w[t])
    }));
    DepthwiseRows {
        plane,
        taps,
        k,
        row_len,
        stride_y: sy,
        row_step: sy * row_len,
        out_w: g.out_w,
        out_h: g.out_h,
        bias,
        leaky,
    }
}

/// Rows `src[y * w..(y + 1) * w]` to `dst[y * stride..]` for `y < h` (slicing checks both),
/// with vector moves rather than a `memcpy` call per row: a depthwise plane's rows are short
/// (10-160 floats in yolo-fastest-1.1), and the calls had taken 5-7% of its forward pass in
/// `perf` on the Zen 4 VM (this copy: 0.97-0.99 of the single-thread pass, both orders).
fn copy_rows(src: &[f32], (h, w): (usize, usize), dst: &mut [f32], stride: usize) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        #[target_feature(enable = "avx512f")]
        fn wide(src: &[f32], (h, w): (usize, usize), dst: &mut [f32], stride: usize) {
            use std::arch::x86_64::*;
            let src = &src[..h * w];
            for y in 0..h {
                let from = &src[y * w..(y + 1) * w];
                let to = &mut dst[y * stride..y * stride + w];
                let mut x = 0;
                while x + 16 <= w {
                    // SAFETY: 16 floats at x of both rows (x + 16 <= w).
                    unsafe {
                        let v = _mm512_loadu_ps(from.as_ptr().add(x));
                        _mm512_storeu_ps(to.as_mut_ptr().add(x), v);
                    }
                    x += 16;
                }
                if x < w {
                    let mask: __mmask16 = ((1u32 << (w - x)) - 1) as u16;
                    // SAFETY: the mask keeps both to the w - x < 16 floats left in the rows.
                    unsafe {
                        let v = _mm512_maskz_loadu_ps(mask, from.as_ptr().add(x));
                        _mm512_mask_storeu_ps(to.as_mut_ptr().add(x), mask, v);
                    }
                }
            }
        }
        // SAFETY: the CPU supports AVX-512F (checked just above).
        return unsafe { wide(src, (h, w), dst, stride) };
    }
    for (y, line) in src.chunks_exact(w.max(1)).take(h).enumerate() {
        dst[y * stride..y * stride + w].copy_from_slice(line);
    }
}

/// A prepared depthwise plane: output row `oy`, column `ox` is
/// `bias + sum(weight * plane[oy * row_step + offset + ox])` over `taps`. Every such index is
/// below `plane.len() - PLANE_SLACK`.
///
/// The taps are `channels x k x k` in that order (`channels = taps.len() / (k * k)`), and tap
/// `(c, ky, kx)`'s offset is tap `(c, 0, kx)`'s plus `ky * row_len`; `row_step` is
/// `stride_y * row_len`. So output rows `oy + i` and `oy + j` read the same plane row through
/// taps `ky` and `ky'` when `i * stride_y + ky = j * stride_y + ky'`, which the SIMD kernels
/// load once for both.
// The sizes are read by the x86 kernels only (the portable one follows `taps`).
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct DepthwiseRows<'a> {
    plane: &'a [f32],
    taps: &'a [(usize, f32)],
    k: usize,
    row_len: usize,
    stride_y: usize,
    row_step: usize,
    out_w: usize,
    out_h: usize,
    bias: f32,
    /// Darknet's leaky activation applied as the outputs are stored (as [`leaky_slice`]
    /// computes it, bit for bit), instead of in a second pass over the plane.
    leaky: bool,
}

/// [`DepthwiseRows`] in portable code: each output row accumulates its taps in place.
fn depthwise_rows(r: &DepthwiseRows, dst: &mut [MaybeUninit<f32>]) {
    for (oy, acc) in dst.chunks_exact_mut(r.out_w).take(r.out_h).enumerate() {
        acc.fill(MaybeUninit::new(r.bias));
        // SAFETY: just initialised.
        let acc = unsafe { acc.assume_init_mut() };
        for &(offset, weight) in r.taps {
            let start = oy * r.row_step + offset;
            for (a, v) in acc.iter_mut().zip(&r.plane[start..start + r.out_w]) {
                *a += weight * v;
            }
        }
        if r.leaky {
            leaky_slice(acc);
        }
    }
}

/// A [`DepthwiseRows`] kernel for one x86 vector width. A register block is `R` output rows
/// by `G` vectors of `$lanes` columns, all taps accumulated at once (`R * G` independent FMA
/// chains, up to 10, enough to cover the FMA latency of AVX2 and AVX-512 cores), `bias` first
/// and the taps in `(c, kx, ky)` order, so every width and every block shape gives the same
/// sums bit for bit. A block loads each plane row it reads once for all its output rows (a stride-1 3 x 3
/// block of `R` rows: `3 (R + 2)` vector loads per column instead of `9 R`; on Zen 1, whose
/// 256-bit loads take both load ports, the FMAs had waited on them). Rows of 6 vectors or
/// more go in strips of two rows, blocks of 2 x 4 vectors (an odd last row in blocks of
/// 1 x 8); narrower rows stack several rows in a block (1 vector wide: 8 rows; 2: 4; 3-5: 2),
/// so a 10- or 20-column map keeps as many chains busy as a wide one. Full vectors are stored
/// directly, a partial last one with a masked store (AVX-512) or through a stack buffer (AVX2).
macro_rules! depthwise_rows_simd {
    ($(#[$doc:meta])* $name:ident, $feature:literal, $lanes:literal,
     $set1:ident, $loadu:ident, $fmadd:ident, $storeu:ident, $store_first:ident,
     $leaky:ident) => {
        $(#[$doc])*
        ///
        /// # Safety
        #[doc = concat!("The CPU must support ", $feature, ", and `r` must satisfy its bounds invariant.")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name(r: &DepthwiseRows, dst: &mut [MaybeUninit<f32>]) {
            use std::arch::x86_64::*;
            const LANES: usize = $lanes;

            /// Output rows `oy..oy + R`, vectors `first..first + G` of each. The plane rows
            /// are walked once per kernel column: for each channel and kernel column `kx`
            /// (its `k` weights broadcast once), input row `d` of the block (plane row
            /// `oy * stride_y + d`) is loaded once, a vector at a time, and multiplied into
            /// every output row `i` that reads it (kernel row `ky = d - i * stride_y`). So
            /// each output takes its taps in `(c, kx, ky)` order, whatever the block. With the
            /// sizes only known at run time (`K = 0`) it goes tap by tap in the same order.
            ///
            /// # Safety
            /// As the kernel's, with `oy + R <= r.out_h`, `first + G` at most the row's
            /// vectors and `dst` holding `r.out_h` rows of `r.out_w`.
            #[target_feature(enable = $feature)]
            #[inline]
            unsafe fn block<const R: usize, const G: usize, const K: usize, const SY: usize>(
                r: &DepthwiseRows,
                dst: &mut [MaybeUninit<f32>],
                oy: usize,
                first: usize,
            ) {
                let plane = r.plane.as_ptr();
                // Compile-time kernel size and row stride where given (0: read them from `r`).
                let k = if K > 0 { K } else { r.k };
                let sy = if SY > 0 { SY } else { r.stride_y };
                let mut acc = [[$set1(r.bias); G]; R];
                let start = oy * r.row_step + first * LANES;
                for group in r.taps.chunks_exact((k * k).max(1)) {
                    for kx in 0..k {
                        if K == 0 {
                            // Sizes known only at run time: tap by tap, each row loading its
                            // own vectors (the loops below need the sizes to stay in
                            // registers), in the same order.
                            for ky in 0..k {
                                let (offset, weight) = group[ky * k + kx];
                                let wv = $set1(weight);
                                for (i, row) in acc.iter_mut().enumerate() {
                                    // SAFETY: row oy + i < out_h; the last lane read is at
                                    // most (oy + i) * row_step + offset + out_w - 1 rounded up
                                    // to a whole vector, i.e. fewer than LANES floats past an
                                    // in-bounds index, which PLANE_SLACK covers.
                                    let from = unsafe {
                                        plane.add((oy + i) * r.row_step + offset + first * LANES)
                                    };
                                    for (j, a) in row.iter_mut().enumerate() {
                                        // SAFETY: vector first + j of the same row, as above.
                                        *a = $fmadd(wv, unsafe { $loadu(from.add(LANES * j)) }, *a);
                                    }
                                }
                            }
                            continue;
                        }
                        // This column's weights, broadcast once.
                        let mut weights = [$set1(0.0); K];
                        for (ky, w) in weights.iter_mut().enumerate() {
                            *w = $set1(group[ky * k + kx].1);
                        }
                        for d in 0..(R - 1) * sy + k {
                            // The rows reading input row d: i * sy <= d < i * sy + k.
                            let lo = (d + 1).saturating_sub(k).div_ceil(sy);
                            if lo >= R || lo * sy > d {
                                continue;
                            }
                            // SAFETY: with i = lo (it reads this row, see above) and
                            // ky = d - lo * sy < k, this is the address block row i's tap
                            // (c, ky, kx) reads, (oy + i) * row_step + offset + first * LANES
                            // (see `DepthwiseRows`), and the G vectors from it are the ones
                            // it reads: within the plane and its PLANE_SLACK.
                            let from = unsafe { plane.add(start + group[kx].0 + d * r.row_len) };
                            for j in 0..G {
                                // SAFETY: vector j of the same row, covered as above.
                                let x = unsafe { $loadu(from.add(LANES * j)) };
                                for (i, row) in acc.iter_mut().enumerate() {
                                    if i * sy > d || d - i * sy >= k {
                                        continue;
                                    }
                                    row[j] = $fmadd(weights[d - i * sy], x, row[j]);
                                }
                            }
                        }
                    }
                }
                for (i, row) in acc.iter().enumerate() {
                    let out = &mut dst[(oy + i) * r.out_w..(oy + i + 1) * r.out_w];
                    for (j, &a) in row.iter().enumerate() {
                        let a = if r.leaky { $leaky(a) } else { a };
                        let ox = (first + j) * LANES;
                        let n = (r.out_w - ox).min(LANES);
                        if n == LANES {
                            // SAFETY: columns ox..ox + LANES of this output row exist.
                            unsafe { $storeu(out.as_mut_ptr().add(ox).cast(), a) };
                        } else {
                            // SAFETY: the CPU features (the kernel's); n < LANES lanes.
                            unsafe { $store_first(&mut out[ox..ox + n], a) };
                        }
                    }
                }
            }

            /// Every row in blocks of `R` rows by all `G` vectors of a row (`G` = the row's
            /// vectors), the rows left over one at a time.
            ///
            /// # Safety
            /// As the kernel's, with `G` the number of vectors of a row.
            #[target_feature(enable = $feature)]
            #[inline]
            unsafe fn stacked<const R: usize, const G: usize, const K: usize, const SY: usize>(
                r: &DepthwiseRows,
                dst: &mut [MaybeUninit<f32>],
            ) {
                let full = r.out_h - r.out_h % R;
                for oy in (0..full).step_by(R) {
                    // SAFETY: oy + R <= full <= out_h; G vectors are the whole row.
                    unsafe { block::<R, G, K, SY>(r, dst, oy, 0) };
                }
                for oy in full..r.out_h {
                    // SAFETY: as above, one row.
                    unsafe { block::<1, G, K, SY>(r, dst, oy, 0) };
                }
            }

            /// Rows `oy..oy + R` across their `vectors` vectors: blocks of `R x W`, then one
            /// block of the 1-7 vectors left (`W <= 8`).
            ///
            /// # Safety
            /// As the kernel's, with `oy + R <= r.out_h` and `vectors` the vectors of a row.
            #[target_feature(enable = $feature)]
            #[inline]
            unsafe fn strip<const R: usize, const W: usize, const K: usize, const SY: usize>(
                r: &DepthwiseRows,
                dst: &mut [MaybeUninit<f32>],
                oy: usize,
                vectors: usize,
            ) {
                let mut first = 0;
                while vectors - first >= W {
                    // SAFETY: vectors first..first + W exist; rows as the caller's.
                    unsafe { block::<R, W, K, SY>(r, dst, oy, first) };
                    first += W;
                }
                // SAFETY: (all arms) the remaining vectors, as above.
                unsafe {
                    match vectors - first {
                        1 => block::<R, 1, K, SY>(r, dst, oy, first),
                        2 => block::<R, 2, K, SY>(r, dst, oy, first),
                        3 => block::<R, 3, K, SY>(r, dst, oy, first),
                        4 => block::<R, 4, K, SY>(r, dst, oy, first),
                        5 => block::<R, 5, K, SY>(r, dst, oy, first),
                        6 => block::<R, 6, K, SY>(r, dst, oy, first),
                        7 => block::<R, 7, K, SY>(r, dst, oy, first),
                        _ => {}
                    }
                }
            }

            /// Every row of `r` in the block shapes for its width, with kernel size `K` and
            /// row stride `SY` known at compile time (0: read from `r`).
            ///
            /// # Safety
            /// As the kernel's, with `K` and `SY` each 0 or `r`'s.
            #[target_feature(enable = $feature)]
            #[inline]
            unsafe fn rows<const K: usize, const SY: usize>(
                r: &DepthwiseRows,
                dst: &mut [MaybeUninit<f32>],
            ) {
                let vectors = r.out_w.div_ceil(LANES);
                if r.out_w == 0 {
                    return;
                }
                // SAFETY: (all calls) the block shapes stay inside the rows and their vectors,
                // as each function requires.
                unsafe {
                    match vectors {
                        1 => stacked::<8, 1, K, SY>(r, dst),
                        2 => stacked::<4, 2, K, SY>(r, dst),
                        3 => stacked::<2, 3, K, SY>(r, dst),
                        4 => stacked::<2, 4, K, SY>(r, dst),
                        5 => stacked::<2, 5, K, SY>(r, dst),
                        _ => {
                            // Wide rows in strips of two rows (blocks of 2 x 4 vectors, which
                            // load each input row once for both), an odd last row alone
                            // (1 x 8).
                            let full = r.out_h - r.out_h % 2;
                            for oy in (0..full).step_by(2) {
                                strip::<2, 4, K, SY>(r, dst, oy, vectors);
                            }
                            for oy in full..r.out_h {
                                strip::<1, 8, K, SY>(r, dst, oy, vectors);
                            }
                        }
                    }
                }
            }

            // SAFETY: K and SY are r's where given.
            unsafe {
                match (r.k, r.stride_y) {
                    (3, 1) => rows::<3, 1>(r, dst),
                    (3, 2) => rows::<3, 2>(r, dst),
                    (5, 1) => rows::<5, 1>(r, dst),
                    (5, 2) => rows::<5, 2>(r, dst),
                    _ => rows::<0, 0>(r, dst),
                }
            }
        }
    };
}

/// The first `dst.len()` (< 16) lanes of `v` into `dst`, by a masked store.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn store_first_avx512(dst: &mut [MaybeUninit<f32>], v: std::arch::x86_64::__m512) {
    use std::arch::x86_64::*;
    let mask: __mmask16 = (1u32 << dst.len().min(16)).wrapping_sub(1) as u16;
    // SAFETY: the mask keeps the store to the dst.len() floats of `dst`.
    unsafe { _mm512_mask_storeu_ps(dst.as_mut_ptr().cast(), mask, v) };
}

/// The first `dst.len()` (< 8) lanes of `v` into `dst`, through a stack buffer.
///
/// # Safety
/// The CPU must support AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
unsafe fn store_first_avx2(dst: &mut [MaybeUninit<f32>], v: std::arch::x86_64::__m256) {
    use std::arch::x86_64::*;
    let mut lanes = [0.0f32; 8];
    // SAFETY: `lanes` holds 8 floats.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
    for (o, v) in dst.iter_mut().zip(lanes) {
        *o = MaybeUninit::new(v);
    }
}

/// Darknet's leaky on 16 lanes as [`leaky_slice`] computes it: `v` times 1 where `v > 0`,
/// else times 0.1 (NaN too).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) fn leaky_avx512(v: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let positive = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(v, _mm512_setzero_ps());
    let factor = _mm512_mask_blend_ps(positive, _mm512_set1_ps(0.1), _mm512_set1_ps(1.0));
    _mm512_mul_ps(v, factor)
}

/// [`leaky_avx512`] on 8 lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
fn leaky_avx2(v: std::arch::x86_64::__m256) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    let positive = _mm256_cmp_ps::<_CMP_GT_OQ>(v, _mm256_setzero_ps());
    let factor = _mm256_blendv_ps(_mm256_set1_ps(0.1), _mm256_set1_ps(1.0), positive);
    _mm256_mul_ps(v, factor)
}

depthwise_rows_simd!(
    /// [`DepthwiseRows`] with AVX-512: 16-column registers.
    depthwise_rows_avx512, "avx512f", 16,
    _mm512_set1_ps, _mm512_loadu_ps, _mm512_fmadd_ps, _mm512_storeu_ps, store_first_avx512,
    leaky_avx512
);

depthwise_rows_simd!(
    /// [`DepthwiseRows`] with AVX2 and FMA (CPUs without AVX-512: AMD Zen 1-3, Intel before
    /// Skylake-SP and its client chips): 8-column registers.
    depthwise_rows_avx2, "avx2,fma", 8,
    _mm256_set1_ps, _mm256_loadu_ps, _mm256_fmadd_ps, _mm256_storeu_ps, store_first_avx2,
    leaky_avx2
);

/// Depthwise convolution (`groups = in_c = out_c`), bias and activation fused: on blocks of 16
/// channels where the CPU has AVX-512 and the layer enough channels to fill them
/// ([`super::cpu_depthwise_blocked`]), else one channel plane per task
/// ([`depthwise_planes_into`]; the same sums, in another order). `geometry` describes one plane
/// (`in_c = out_c = 1`); `input` is `planes` planes of `in_h x in_w`, plane `p` of channel
/// `p % channels`; `weight` is `[channels, 1, k, k]` and `bias` `[channels]`.
///
/// `None`, before any work, when the slices' lengths disagree with the geometry, `planes` is
/// not a multiple of the channels, or the geometry is not one [`ConvGeometry::new`] gives.
pub fn depthwise_into(
    input: &[f32],
    planes: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
) -> Option<Vec<f32>> {
    #[cfg(target_arch = "x86_64")]
    if let Some(out) =
        super::cpu_depthwise_blocked::depthwise_into(input, planes, g, weight, bias, activation)
    {
        return Some(out);
    }
    depthwise_planes_into(input, planes, g, weight, bias, activation)
}

/// Whether depthwise operands fit `g`, as [`depthwise_into`]'s contract asks: a consistent
/// one-plane geometry, at least one channel, `planes` a multiple of the channels, and slices of
/// `planes` input planes and `channels` kernels.
pub(super) fn depthwise_operands_fit(
    input: &[f32],
    planes: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
) -> bool {
    let channels = bias.len();
    // After the geometry's check: its sizes do not overflow then.
    let lengths = || {
        Some((
            planes.checked_mul(g.in_h * g.in_w)?,
            channels.checked_mul(g.k * g.k)?,
        ))
    };
    g.is_consistent()
        && g.in_c == 1
        && g.out_c == 1
        && channels > 0
        && planes.is_multiple_of(channels)
        && lengths().is_some_and(|(x, w)| input.len() == x && weight.len() == w)
}

/// [`depthwise_into`] one channel plane per task.
pub(super) fn depthwise_planes_into(
    input: &[f32],
    planes: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
) -> Option<Vec<f32>> {
    if !depthwise_operands_fit(input, planes, g, weight, bias) {
        return None;
    }
    let k = g.k;
    let (in_len, out_len) = (g.in_h * g.in_w, g.out_h * g.out_w);
    let channels = bias.len();
    let total = planes.checked_mul(out_len)?;
    if total == 0 {
        return Some(Vec::new());
    }
    // Leaky goes into the kernel's stores; any other activation takes a pass over the plane.
    let (leaky, activation) = fused_leaky(activation);
    let mut out = buffer(total);
    out.spare_capacity_mut()[..total]
        .par_chunks_mut(out_len.max(1))
        .enumerate()
        .for_each(|(plane, dst)| {
            let c = plane % channels;
            let src = &input[plane * in_len..(plane + 1) * in_len];
            let w = &weight[c * k * k..(c + 1) * k * k];
            // A plane runs no rayon work, so the thread's scratch is borrowed once at a time.
            DEPTHWISE_SCRATCH.with_borrow_mut(|scratch| {
                depthwise_plane(src, g, (w, bias[c], leaky), dst, scratch)
            });
            // SAFETY: `depthwise_plane` wrote every element of `dst`.
            activate_slice(unsafe { dst.assume_init_mut() }, activation);
        });
    // SAFETY: the planes above cover out[..total], each fully written.
    unsafe { out.set_len(total) };
    Some(out)
}

/// The depthwise conv block on flex (`groups = in_c = out_c`, dilation 1): `x` `[b, c, h, w]`,
/// `weight` `[c, 1, k, k]`, `bias` `[c]`. `Err(x)` when not applicable.
pub fn depthwise_block(
    x: Tensor<4>,
    weight: &Tensor<4>,
    bias: &Tensor<1>,
    stride: [usize; 2],
    pad: usize,
    activation: Activation,
) -> Result<Tensor<4>, Tensor<4>> {
    let [batch, c, in_h, in_w] = x.dims();
    let [out_c, one, k, k2] = weight.dims();
    let Some(g) = ConvGeometry::new(1, in_h, in_w, 1, k, stride, pad) else {
        return Err(x);
    };
    if out_c != c || one != 1 || k != k2 || bias.dims() != [c] {
        return Err(x);
    }
    on_flex(
        x,
        weight,
        bias,
        [batch, c, g.out_h, g.out_w],
        |values, w, b| {
            // The buffers may be longer than the tensors (pooled storage): their heads serve.
            let Values::F32(values) = values else {
                return None;
            };
            let input = values.get(..batch.checked_mul(c * in_h * in_w)?)?;
            depthwise_into(
                input,
                batch * c,
                &g,
                w.get(..c * k * k)?,
                b.get(..c)?,
                activation,
            )
            .map(MapData::F32)
        },
    )
}

/// Runs `kernel` on the buffers of `x` (an f32 or bf16 map), `weight` and `bias` (f32) and
/// wraps its output as a map of `out_shape` on flex; `Err(x)` (untouched) when one of them is
/// not such a flex tensor or the kernel declines (`None`: the buffers disagree with the shapes,
/// or it takes no bf16 map).
fn on_flex(
    x: Tensor<4>,
    weight: &Tensor<4>,
    bias: &Tensor<1>,
    out_shape: [usize; 4],
    kernel: impl FnOnce(Values, &[f32], &[f32]) -> Option<MapData>,
) -> Result<Tensor<4>, Tensor<4>> {
    let Some([input, w, b]) = flex_operands(&x, weight, bias) else {
        return Err(x);
    };
    let (Some(values), Some(w), Some(b)) = (
        crate::nn::cpu_maps::values(&input),
        w.as_slice::<f32>(),
        b.as_slice::<f32>(),
    ) else {
        return Err(x);
    };
    let Some(out) = kernel(values, w, b) else {
        return Err(x);
    };
    drop(input);
    // The input's buffer serves later layers when this block was its last reader.
    recycle(x);
    Ok(crate::nn::cpu_maps::tensor(out, out_shape))
}

/// The flex buffers of a conv block's input (an f32 or bf16 map), weight and bias (f32), or
/// `None` when one of them is not such a flex tensor.
fn flex_operands(x: &Tensor<4>, weight: &Tensor<4>, bias: &Tensor<1>) -> Option<[FlexTensor; 3]> {
    if !crate::nn::cpu::is_flex(x) {
        return None;
    }
    Some([
        crate::nn::cpu_maps::map_primitive(x.clone())?,
        flex_primitive(weight.clone())?,
        flex_primitive(bias.clone())?,
    ])
}

/// The flex primitive of a float tensor, contiguous and at offset 0; `None` off flex.
pub(crate) fn flex_primitive<const D: usize>(t: Tensor<D>) -> Option<FlexTensor> {
    let p = t.try_into_primitive::<Flex>().ok()?;
    if p.dtype() != DType::F32 {
        return None;
    }
    Some(crate::nn::cpu_maps::contiguous(p))
}

/// Input channels up to which a convolution runs as sums of shifted rows ([`few_channels_into`]):
/// a network's first layer on RGB or grayscale frames.
const FEW_CHANNELS: usize = 4;
/// Output rows per job of [`few_channels_into`].
const FEW_CHANNELS_ROWS: usize = 8;

/// Output channels per register block of [`few_channels_rows_avx512`].
#[cfg(target_arch = "x86_64")]
const FEW_CHANNELS_BLOCK: usize = 4;

/// A job's padded input rows for [`few_channels_rows_avx512`]: output row `oy`, column `ox` of
/// a channel with weights `w` is `bias + sum(w[t] * plane[oy * row_step + offset + ox])` over
/// the `(offset, t)` of `taps`, in that order (`(c, kx, ky)`, as the plane kernel takes them),
/// for `oy < rows`, `ox < out_w`; every such index is below `plane.len() - PLANE_SLACK`.
#[cfg(target_arch = "x86_64")]
struct FewChannelsRows<'a> {
    plane: &'a [f32],
    taps: &'a [(usize, usize)],
    rows: usize,
    out_w: usize,
    row_step: usize,
    leaky: bool,
}

/// [`FewChannelsRows`] for [`FEW_CHANNELS_BLOCK`] output channels at once: a register block
/// is those channels by up to 4 vectors of 16 columns of one row, so each input vector is
/// loaded once for all of them (the plane kernel, a channel at a time, loaded one or two
/// vectors per multiply-add: YOLOv4-tiny's first layer, 3 -> 32 channels at stride 2, ran at
/// about half the multiply-add rate on the Zen 4 VM). The sums are the plane kernel's, bit for
/// bit (bias, then the taps in `(c, kx, ky)` order, fused; leaky in the store).
///
/// # Safety
/// The CPU must support AVX-512F; `weights` hold every tap's `t`; `out` points to
/// channel 0's row 0 of the block, and channel `i`'s rows are `channel_stride * i` floats
/// further: `rows` rows of `out_w` writable floats each.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn few_channels_rows_avx512(
    r: &FewChannelsRows,
    (weights, bias): ([&[f32]; FEW_CHANNELS_BLOCK], [f32; FEW_CHANNELS_BLOCK]),
    out: OutPtr,
    channel_stride: usize,
) {
    use std::arch::x86_64::*;
    const OC: usize = FEW_CHANNELS_BLOCK;
    let depth = r.taps.iter().map(|&(_, t)| t + 1).max().unwrap_or(0);
    for w in weights {
        assert!(w.len() >= depth);
    }

    /// One block: columns `x0..x0 + 16 * G` (the last vector partial where the row ends).
    ///
    /// # Safety
    /// As the caller's, with `x0 + 16 * (G - 1) < out_w`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn block<const G: usize>(
        r: &FewChannelsRows,
        (weights, bias): ([&[f32]; OC], [f32; OC]),
        (out, channel_stride): (OutPtr, usize),
        (oy, x0): (usize, usize),
    ) {
        let mut acc: [[__m512; G]; OC] = std::array::from_fn(|o| [_mm512_set1_ps(bias[o]); G]);
        let row = oy * r.row_step + x0;
        for &(offset, t) in r.taps {
            // SAFETY: (the caller guarantees) row oy, this tap, columns x0.. + 16 * G: below
            // plane.len() - PLANE_SLACK for the columns under out_w, fewer than 16 floats past
            // them in the last vector.
            let from = unsafe { r.plane.as_ptr().add(row + offset) };
            // SAFETY: as above, vector j.
            let x: [__m512; G] =
                std::array::from_fn(|j| unsafe { _mm512_loadu_ps(from.add(16 * j)) });
            for (acc, w) in acc.iter_mut().zip(weights) {
                let w = _mm512_set1_ps(w[t]);
                for (a, x) in acc.iter_mut().zip(x) {
                    *a = _mm512_fmadd_ps(w, x, *a);
                }
            }
        }
        for (o, acc) in acc.iter().enumerate() {
            for (j, &a) in acc.iter().enumerate() {
                let a = if r.leaky { leaky_avx512(a) } else { a };
                let ox = x0 + 16 * j;
                let n = (r.out_w - ox).min(16);
                // SAFETY: (the caller guarantees) channel o's row oy holds out_w floats; the
                // mask keeps the store to the n of them from ox.
                unsafe {
                    let to = out.0.add(o * channel_stride + oy * r.out_w + ox);
                    if n == 16 {
                        _mm512_storeu_ps(to, a);
                    } else {
                        _mm512_mask_storeu_ps(to, ((1u32 << n) - 1) as u16, a);
                    }
                }
            }
        }
    }

    let vectors = r.out_w.div_ceil(16);
    for oy in 0..r.rows {
        let mut v = 0;
        while v < vectors {
            let x0 = 16 * v;
            let pass = (weights, bias);
            let at = (out, channel_stride);
            // SAFETY: (all arms) vectors v.. of the row exist (x0 + 16 * (G - 1) < out_w).
            unsafe {
                match vectors - v {
                    1 => block::<1>(r, pass, at, (oy, x0)),
                    2 => block::<2>(r, pass, at, (oy, x0)),
                    3 => block::<3>(r, pass, at, (oy, x0)),
                    _ => block::<4>(r, pass, at, (oy, x0)),
                }
            }
            v += 4;
        }
    }
}

/// Per-thread buffers of [`few_channels_into`]: a block's padded input rows of every channel,
/// one output channel's taps.
#[derive(Default)]
struct FewChannelsScratch {
    rows: Vec<f32>,
    taps: Vec<(usize, f32)>,
}

/// A convolution with few input channels (at most [`FEW_CHANNELS`]) as the depthwise kernel
/// does it, summed over the channels: each job lays out the padded, phase-split input rows
/// that [`FEW_CHANNELS_ROWS`] output rows read (all channels, one after the other), and every
/// output channel's rows are then `bias + sum(weight * shifted input row)` over its
/// `in_c * k * k` taps, accumulated in registers (four channels at once with AVX-512,
/// [`few_channels_rows_avx512`]). A GEMM over such a layer has a reduction of
/// only 27 (3 x 3 x 3) and spends its time packing columns: on the 2-core AMD VM YOLOv4's
/// first layer at 416 took 7.9 ms that way. Same contract as [`conv_into`] (`None` before any
/// work when the operands disagree with the geometry).
pub fn few_channels_into(
    input: &[f32],
    batch: usize,
    g: &ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    activation: Activation,
) -> Option<Vec<f32>> {
    if g.in_c == 0 || g.in_c > FEW_CHANNELS {
        return None;
    }
    let (n, in_len, out_len, total) = checked_sizes(input.len(), batch, g, weight, bias)?;
    if total == 0 {
        return Some(Vec::new());
    }
    let (k, p, [sy, sx]) = (g.k, g.pad, g.stride);
    let pw = g.in_w + 2 * p;
    let phase_len = pw.div_ceil(sx);
    let row_len = sx * phase_len;
    let blocks = g.out_h.div_ceil(FEW_CHANNELS_ROWS);
    let (leaky, activation) = fused_leaky(activation);
    let mut out = buffer(total);
    let base = OutPtr(out.as_mut_ptr());
    (0..batch * blocks).into_par_iter().for_each_init(
        FewChannelsScratch::default,
        |scratch, job| {
            let (b, block) = (job / blocks, job % blocks);
            let r0 = block * FEW_CHANNELS_ROWS;
            let rows = FEW_CHANNELS_ROWS.min(g.out_h - r0);
            // Padded input rows r0 * sy .. (r0 + rows - 1) * sy + k of each channel.
            let local = (rows - 1) * sy + k;
            let region = local * row_len;
            let FewChannelsScratch { rows: buf, taps } = scratch;
            buf.clear();
            buf.resize(g.in_c * region + PLANE_SLACK, 0.0);
            // Where tap t = (c, ky, kx) of an output row's column 0 reads the job's rows.
            let offset = |t: usize| {
                let (c, ky, kx) = (t / (k * k), t / k % k, t % k);
                c * region + ky * row_len + (kx % sx) * phase_len + kx / sx
            };
            let x = &input[b * in_len..(b + 1) * in_len];
            for c in 0..g.in_c {
                for ly in 0..local {
                    let Some(y) = (r0 * sy + ly).checked_sub(p).filter(|&y| y < g.in_h) else {
                        continue; // a padding row: zeros
                    };
                    let line = &x[(c * g.in_h + y) * g.in_w..(c * g.in_h + y + 1) * g.in_w];
                    let dst = &mut buf[c * region + ly * row_len..c * region + (ly + 1) * row_len];
                    if sx == 1 {
                        dst[p..p + g.in_w].copy_from_slice(line);
                    } else {
                        split_phases(line, p, sx, phase_len, dst);
                    }
                }
            }
            // Output channels before this one are done (by blocks of four, with AVX-512).
            #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
            let mut first_scalar = 0;
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx512f") {
                // Four output channels at a time: each input vector loaded once for the four.
                // The taps in (c, kx, ky) order.
                let ordered: Vec<(usize, usize)> = (0..g.depth())
                    .map(|i| {
                        let (c, kx, ky) = (i / (k * k), i / k % k, i % k);
                        let t = c * k * k + ky * k + kx;
                        (offset(t), t)
                    })
                    .collect();
                let job = FewChannelsRows {
                    plane: buf,
                    taps: &ordered,
                    rows,
                    out_w: g.out_w,
                    row_step: sy * row_len,
                    leaky,
                };
                while first_scalar + FEW_CHANNELS_BLOCK <= g.out_c {
                    let o0 = first_scalar;
                    let weights: [&[f32]; FEW_CHANNELS_BLOCK] = std::array::from_fn(|i| {
                        &weight[(o0 + i) * g.depth()..(o0 + i + 1) * g.depth()]
                    });
                    let biases: [f32; FEW_CHANNELS_BLOCK] = std::array::from_fn(|i| bias[o0 + i]);
                    // SAFETY: AVX-512F (checked above); image b, channels o0..o0 + 4, rows
                    // r0..r0 + rows of the output are inside it (checked lengths above) and
                    // this job's alone (jobs are distinct (image, row block) pairs).
                    unsafe {
                        few_channels_rows_avx512(
                            &job,
                            (weights, biases),
                            base.offset(b * out_len + o0 * n + r0 * g.out_w),
                            n,
                        );
                        for i in 0..FEW_CHANNELS_BLOCK {
                            let rows_written = std::slice::from_raw_parts_mut(
                                base.offset(b * out_len + (o0 + i) * n + r0 * g.out_w).0,
                                rows * g.out_w,
                            );
                            activate_slice(rows_written, activation);
                        }
                    }
                    first_scalar += FEW_CHANNELS_BLOCK;
                }
            }
            for o in first_scalar..g.out_c {
                let w = &weight[o * g.depth()..(o + 1) * g.depth()];
                taps.clear();
                taps.extend((0..g.depth()).map(|t| (offset(t), w[t])));
                let spec = DepthwiseRows {
                    plane: buf,
                    taps,
                    k,
                    row_len,
                    stride_y: sy,
                    row_step: sy * row_len,
                    out_w: g.out_w,
                    out_h: rows,
                    bias: bias[o],
                    leaky,
                };
                // SAFETY: image b, channel o, rows r0..r0 + rows of the output: inside it
                // (checked lengths above) and written by this job alone (jobs are distinct
                // (image, row block) pairs).
                let dst = unsafe {
                    std::slice::from_raw_parts_mut(
                        base.offset(b * out_len + o * n + r0 * g.out_w)
                            .0
                            .cast::<MaybeUninit<f32>>(),
                        rows * g.out_w,
                    )
                };
                run_rows(&spec, dst);
                // SAFETY: `run_rows` wrote every element of `dst`.
                activate_slice(unsafe { dst.assume_init_mut() }, activation);
            }
        },
    );
    // SAFETY: the jobs above initialised all `batch * out_len` floats.
    unsafe { out.set_len(total) };
    Some(out)
}

/// The fused conv block on flex: `x` `[b, in_c, h, w]`, `weight` `[out_c, in_c, k, k]`, `bias`
/// `[out_c]`. Returns `Err(x)` (untouched) when a tensor is not an f32 flex tensor (`x` may
/// also be a bf16 map) or the shapes do not match `geometry`, so the caller can fall back to
/// Burn's convolution. With `reduced` weights and `bf16_out` the output is a bf16 map where
/// the convolution runs in bf16 (see [`conv_map_into`]).
#[allow(clippy::too_many_arguments)]
pub fn conv_block(
    x: Tensor<4>,
    weight: &Tensor<4>,
    bias: &Tensor<1>,
    stride: [usize; 2],
    pad: usize,
    activation: Activation,
    reduced: Option<&ReducedWeights>,
    bf16_out: bool,
) -> Result<Tensor<4>, Tensor<4>> {
    let [batch, in_c, in_h, in_w] = x.dims();
    let [out_c, w_in, k, k2] = weight.dims();
    let Some(g) = ConvGeometry::new(in_c, in_h, in_w, out_c, k, stride, pad) else {
        return Err(x);
    };
    if w_in != in_c || k != k2 || bias.dims() != [out_c] {
        return Err(x);
    }
    on_flex(
        x,
        weight,
        bias,
        [batch, out_c, g.out_h, g.out_w],
        |values, w, b| {
            // The buffers may be longer than the tensors (pooled storage): their heads serve.
            let input = values.get(0..batch.checked_mul(in_c * in_h * in_w)?)?;
            let (w, b) = (w.get(..out_c * in_c * k * k)?, b.get(..out_c)?);
            if in_c <= FEW_CHANNELS && k > 1 && reduced.is_none() {
                let input = input.to_f32();
                return few_channels_into(&input, batch, &g, w, b, activation).map(MapData::F32);
            }
            conv_map_into(input, batch, &g, (w, b, activation), reduced, bf16_out)
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::activation::composed;
    use burn::tensor::TensorData;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;

    /// Largest element-wise difference of two tensors of one shape, relative to
    /// `max(|reference|, 1)`.
    fn worst_relative_diff(ours: Tensor<4>, reference: Tensor<4>) -> f32 {
        assert_eq!(ours.dims(), reference.dims());
        lifebuoy_test_support::max_rel_diff(
            &ours.into_data().try_into_vec::<f32>().unwrap(),
            &reference.into_data().try_into_vec::<f32>().unwrap(),
        )
    }

    /// The kernels' entry points refuse slices and geometries that disagree, before any work:
    /// the pointers their tiles form come only from checked lengths.
    #[test]
    fn kernel_entry_points_refuse_inconsistent_geometries_and_short_slices() {
        let g = ConvGeometry::new(3, 8, 8, 4, 3, [1, 1], 1).unwrap_or_else(|| unreachable!());
        assert_eq!((g.out_h, g.out_w), (8, 8));
        let input = vec![0.5f32; 3 * 64];
        let weight = vec![0.1f32; 4 * 3 * 9];
        let bias = vec![0.0f32; 4];
        let conv = |input: &[f32], batch, g: &ConvGeometry, weight: &[f32], bias: &[f32]| {
            conv_into(input, batch, g, weight, bias, Activation::Leaky, None)
        };
        let out = conv(&input, 1, &g, &weight, &bias).unwrap_or_else(|| unreachable!());
        assert_eq!(out.len(), 4 * 64);
        // A geometry whose output size does not follow from the rest (a hand-built one).
        for bad in [
            ConvGeometry { out_h: 9, ..g },
            ConvGeometry { out_w: 100, ..g },
            ConvGeometry { k: 0, ..g },
            ConvGeometry {
                stride: [0, 1],
                ..g
            },
            ConvGeometry {
                in_c: usize::MAX,
                ..g
            },
        ] {
            assert!(conv(&input, 1, &bad, &weight, &bias).is_none(), "{bad:?}");
        }
        // Short and long slices, and a batch the input does not hold.
        assert!(conv(&input[1..], 1, &g, &weight, &bias).is_none());
        assert!(conv(&input, 2, &g, &weight, &bias).is_none());
        assert!(conv(&input, usize::MAX, &g, &weight, &bias).is_none());
        assert!(conv(&input, 1, &g, &weight[1..], &bias).is_none());
        assert!(conv(&input, 1, &g, &[weight.as_slice(), &[0.0]].concat(), &bias).is_none());
        assert!(conv(&input, 1, &g, &weight, &bias[1..]).is_none());
        assert!(conv(&[], 1, &g, &[], &[]).is_none());
        // Reduced weights of another shape are ignored (the f32 weights serve).
        #[cfg(target_arch = "x86_64")]
        {
            let other = ReducedWeights::new(&[0.25; 6], 2, 3, 1).unwrap_or_else(|| unreachable!());
            let with = conv_into(
                &input,
                1,
                &g,
                &weight,
                &bias,
                Activation::Leaky,
                Some(&other),
            );
            assert_eq!(with.as_deref(), Some(out.as_slice()));
        }

        // Depthwise: one plane's geometry, `planes` planes of `channels`.
        let d = ConvGeometry::new(1, 8, 8, 1, 3, [2, 2], 1).unwrap_or_else(|| unreachable!());
        let planes = vec![0.5f32; 2 * 3 * 64];
        let (dw, db) = (vec![0.1f32; 3 * 9], vec![0.0f32; 3]);
        let depthwise = |input: &[f32], planes, g: &ConvGeometry, w: &[f32], b: &[f32]| {
            depthwise_into(input, planes, g, w, b, Activation::Linear)
        };
        let out = depthwise(&planes, 6, &d, &dw, &db).unwrap_or_else(|| unreachable!());
        assert_eq!(out.len(), 6 * d.out_h * d.out_w);
        assert!(depthwise(&planes, 6, &ConvGeometry { out_h: 8, ..d }, &dw, &db).is_none());
        assert!(depthwise(&planes, 6, &ConvGeometry { in_c: 3, ..d }, &dw, &db).is_none());
        assert!(depthwise(&planes, 6, &ConvGeometry { out_c: 3, ..d }, &dw, &db).is_none());
        assert!(depthwise(&planes[1..], 6, &d, &dw, &db).is_none());
        assert!(depthwise(&planes, 7, &d, &dw, &db).is_none());
        assert!(depthwise(&planes, 5, &d, &dw, &db).is_none());
        assert!(depthwise(&planes, 6, &d, &dw[1..], &db).is_none());
        assert!(depthwise(&planes, 6, &d, &dw, &[]).is_none());
        assert!(depthwise(&planes, usize::MAX, &d, &dw, &db).is_none());
    }

    /// The tensor-level blocks hand back their input (for Burn's convolution) when the shapes
    /// disagree, and never read past a tensor.
    #[test]
    fn conv_blocks_fall_back_on_mismatched_shapes() {
        let device = crate::cpu_device();
        let t4 = |shape: [usize; 4]| Tensor::<4>::ones(shape, &device);
        let bias = |n: usize| Tensor::<1>::zeros([n], &device);
        let act = Activation::Linear;
        let x = t4([1, 3, 8, 8]);
        assert!(
            conv_block(
                x.clone(),
                &t4([4, 3, 3, 3]),
                &bias(4),
                [1, 1],
                1,
                act,
                None,
                false
            )
            .is_ok()
        );
        for (w, b, s, pad) in [
            (t4([4, 2, 3, 3]), bias(4), [1, 1], 1),
            (t4([4, 3, 3, 2]), bias(4), [1, 1], 1),
            (t4([4, 3, 3, 3]), bias(3), [1, 1], 1),
            (t4([4, 3, 3, 3]), bias(4), [0, 1], 1),
            (t4([4, 3, 11, 11]), bias(4), [1, 1], 1),
        ] {
            let back = conv_block(x.clone(), &w, &b, s, pad, act, None, false);
            assert_eq!(back.err().map(|t| t.dims()), Some([1, 3, 8, 8]));
        }
        assert!(depthwise_block(x.clone(), &t4([3, 1, 3, 3]), &bias(3), [1, 1], 1, act).is_ok());
        for (w, b) in [
            (t4([4, 1, 3, 3]), bias(4)),
            (t4([3, 2, 3, 3]), bias(3)),
            (t4([3, 1, 3, 3]), bias(2)),
            (t4([3, 1, 11, 11]), bias(3)),
        ] {
            let back = depthwise_block(x.clone(), &w, &b, [1, 1], 1, act);
            assert_eq!(back.err().map(|t| t.dims()), Some([1, 3, 8, 8]));
        }
    }

    /// The image-columns path serves exactly the convolutions it is for, and agrees with the
    /// tiled path to f32 rounding (the GEMM may sum in another order: 1e-5 relative, as
    /// against Burn's convolution).
    #[test]
    fn image_columns_equal_the_tiles() {
        let v = |seed, n: usize| -> Vec<f32> {
            crate::darknet::random::uniform_f32(seed, n)
                .iter()
                .map(|x| x - 0.5)
                .collect()
        };
        // (batch, in_c, out_c, k, stride, pad, h, w, applies)
        for (b, cin, cout, k, s, pad, h, w, applies) in [
            (1, 256, 40, 3, 1, 1, 6, 6, true),
            (1, 40, 64, 3, 2, 1, 13, 11, true),
            (1, 7, 9, 5, 3, 2, 7, 5, true),
            (1, 64, 35, 3, 1, 1, 6, 6, false), // 35 channels < 36 positions
            (2, 256, 40, 3, 1, 1, 6, 6, false), // a batch
            (1, 256, 40, 1, 1, 0, 6, 6, false), // 1x1: the input is the column matrix
        ] {
            let g = ConvGeometry::new(cin, h, w, cout, k, [s, s], pad)
                .unwrap_or_else(|| unreachable!());
            let (input, weight, bias) = (v(1, b * cin * h * w), v(2, cout * g.depth()), v(3, cout));
            let sizes =
                checked_sizes(input.len(), b, &g, &weight, &bias).unwrap_or_else(|| unreachable!());
            let operands = (weight.as_slice(), bias.as_slice(), Activation::Leaky);
            let case = format!("{b} x {cin}->{cout} k{k} s{s} {h}x{w}");
            let Some(columns) = via_image_columns(&input, b, &g, operands) else {
                assert!(!applies, "{case}: not taken");
                continue;
            };
            assert!(applies, "{case}: taken");
            let tiles = conv_tiles(&input, b, &g, operands, sizes);
            let worst = lifebuoy_test_support::max_rel_diff(&columns, &tiles);
            assert!(worst < 1e-5, "{case}: {worst}");
        }
    }

    #[test]
    fn partition_covers_the_positions_in_equal_tiles_and_balances_small_layers() {
        for n in [1, 7, 16, 100, 400, 1600, 6400, 25600, 25601] {
            for out_c in [1, 8, 24, 48, 96, 255, 1024] {
                for (batch, threads) in [(1, 1), (1, 2), (1, 4), (2, 2), (1, 16)] {
                    for max_t in [64, 1024, 4096] {
                        let p = partition(n, out_c, batch, threads, max_t);
                        let case = format!(
                            "n {n} c {out_c} b {batch} threads {threads} max {max_t}: {p:?}"
                        );
                        // Every position in exactly one tile, in order, none empty, none
                        // above t, nor t above max_t (save where the rounding to 16 needs
                        // it); all but the last whole blocks of 16, all within 16 positions of
                        // each other, and t the longest rounded up to a block.
                        assert!(p.t() <= max_t.max(16).next_multiple_of(16), "{case}");
                        let mut next = 0;
                        let (mut shortest, mut longest) = (usize::MAX, 0);
                        for i in 0..p.tiles {
                            let (p0, len) = p.tile(i);
                            assert!(p0 == next && len >= 1 && len <= p.t(), "{case}: tile {i}");
                            assert!(i + 1 == p.tiles || len % 16 == 0, "{case}: tile {i}");
                            next = p0 + len;
                            (shortest, longest) = (shortest.min(len), longest.max(len));
                        }
                        assert_eq!(next, n, "{case}");
                        assert!(longest <= p.t() && p.t() < longest + 16, "{case}");
                        assert!(longest - shortest <= 16, "{case}");
                        assert!(
                            p.splits >= 1 && p.splits <= out_c.div_ceil(16).max(1),
                            "{case}"
                        );
                    }
                }
            }
        }
        // The cases that motivated it, on two threads.
        let p = partition(1600, 16, 1, 2, 1024);
        assert_eq!((p.t(), p.tiles, p.splits), (800, 2, 1));
        // Also where one tile would hold the map (L2 of 1 MiB: 2048 positions), and with
        // channels too few to split; not below 128 positions a tile.
        let p = partition(1600, 16, 1, 2, 2048);
        assert_eq!((p.t(), p.tiles, p.splits), (800, 2, 1));
        assert_eq!(partition(1600, 8, 1, 4, 2048).tiles, 4);
        assert_eq!(partition(200, 16, 1, 2, 2048).tiles, 1);
        assert_eq!(partition(100, 48, 1, 2, 1024).splits, 2);
        // Plenty of tiles: no channel blocks, and a tile count the threads share evenly.
        assert_eq!(partition(25600, 24, 1, 2, 1024).splits, 1);
        assert_eq!(partition(25600, 24, 1, 2, 1024).tiles % 2, 0);
        let p = partition(6400, 32, 1, 2, 1024);
        assert_eq!((p.t(), p.tiles, p.splits, p.n), (800, 8, 1, 6400));
        // Two jobs per thread where the channels allow it.
        let p = partition(400, 136, 1, 2, 1024);
        assert!(p.splits >= 4, "{p:?}");
        // A 26 x 26 map in tiles of at most 112 (a 3x3 conv from 128 channels): eight tiles
        // of 80 or 96 positions, no runt at the end.
        let p = partition(676, 256, 1, 2, 112);
        assert_eq!((p.t(), p.tiles), (96, 8), "{p:?}");
        assert_eq!((p.tile(0), p.tile(7)), ((0, 80), (592, 84)), "{p:?}");
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn bf16_tiles_split_the_map_before_the_channels() {
        let conv = |c: usize, hw: usize, k: usize| {
            ConvGeometry::new(c, hw, hw, c, k, [1, 1], k / 2).unwrap_or_else(|| unreachable!())
        };
        // 13 x 13: one tile, whose channels partition() splits for the threads.
        assert_eq!(bf16_tile_positions(&conv(512, 13, 3), 2), 169);
        let p = partition(169, 512, 1, 2, 169);
        assert_eq!((p.tiles, p.splits), (1, 4), "{p:?}");
        // 52 x 52 1x1 to 128 channels: two tiles per thread and no channel blocks.
        let t = bf16_tile_positions(&conv(128, 52, 1), 2);
        assert_eq!(t, 688);
        let p = partition(2704, 128, 1, 2, t);
        assert_eq!((p.tiles, p.splits), (4, 1), "{p:?}");
        // Never above the f32 tiles (208 x 208: the L2-sized ones).
        let g = conv(64, 208, 1);
        assert_eq!(bf16_tile_positions(&g, 2), tile_positions(&g));
        assert_eq!(bf16_tile_positions(&g, 1), tile_positions(&g));
    }

    #[test]
    fn few_channel_blocks_equal_the_plane_kernel_bit_for_bit() {
        // Five output channels: 0-3 go through the four-channel register blocks where the CPU
        // has AVX-512, channel 4 through the plane kernel. Rotating the channels puts each one
        // through the other path; its outputs must not change in a single bit.
        for (cin, k, s, pad, h, w, act) in [
            (3, 3, 2, 1, 19, 150, Activation::Leaky),
            (3, 3, 1, 1, 9, 37, Activation::Linear),
            (1, 5, 1, 2, 7, 70, Activation::Leaky),
        ] {
            let g =
                ConvGeometry::new(cin, h, w, 5, k, [s, s], pad).unwrap_or_else(|| unreachable!());
            let v = |seed, n: usize| -> Vec<f32> {
                crate::darknet::random::uniform_f32(seed, n)
                    .iter()
                    .map(|x| x - 0.5)
                    .collect()
            };
            let (x, weight, bias) = (v(1, cin * h * w), v(2, 5 * cin * k * k), v(3, 5));
            let depth = cin * k * k;
            let n = g.out_h * g.out_w;
            let run = |rotation: usize| {
                let channel = |o: usize| (o + rotation) % 5;
                let w: Vec<f32> = (0..5)
                    .flat_map(|o| weight[channel(o) * depth..(channel(o) + 1) * depth].to_vec())
                    .collect();
                let b: Vec<f32> = (0..5).map(|o| bias[channel(o)]).collect();
                let out =
                    few_channels_into(&x, 1, &g, &w, &b, act).unwrap_or_else(|| unreachable!());
                // Back in the original channel order.
                let mut original = vec![0.0f32; 5 * n];
                for o in 0..5 {
                    original[channel(o) * n..(channel(o) + 1) * n]
                        .copy_from_slice(&out[o * n..(o + 1) * n]);
                }
                original
            };
            let plain = run(0);
            for rotation in 1..5 {
                let rotated = run(rotation);
                let differ = plain
                    .iter()
                    .zip(&rotated)
                    .position(|(a, b)| a.to_bits() != b.to_bits());
                assert_eq!(differ, None, "{cin} channels k{k} s{s} rotation {rotation}");
            }
        }
    }

    #[test]
    fn phase_splits_follow_their_definition() {
        // Every stride-2 tail length of the AVX-512 split (0-31 columns past whole chunks of
        // 32), odd and even pads, and the portable split for strides 1-3, into buffers
        // holding a sentinel that the padding positions must keep.
        for stride in 1..=3 {
            for pad in 0..=3usize {
                for n in (0..=70usize).chain([159, 160, 161]) {
                    let line: Vec<f32> = (0..n).map(|i| i as f32 + 1.0).collect();
                    let phase_len = (n + 2 * pad).div_ceil(stride).max(1);
                    let sentinel = -7.0;
                    let expected: Vec<f32> = (0..stride * phase_len)
                        .map(|at| {
                            let (r, q) = (at / phase_len, at % phase_len);
                            (q * stride + r)
                                .checked_sub(pad)
                                .filter(|&i| i < n)
                                .map_or(sentinel, |i| line[i])
                        })
                        .collect();
                    let mut phases = vec![sentinel; stride * phase_len];
                    split_phases(&line, pad, stride, phase_len, &mut phases);
                    assert_eq!(phases, expected, "stride {stride} pad {pad} n {n}");
                    // The portable split as well (the dispatch above takes the AVX-512 one
                    // for stride 2 where the CPU has it).
                    let mut portable = vec![sentinel; stride * phase_len];
                    split_phases_portable(&line, pad, stride, phase_len, &mut portable);
                    assert_eq!(
                        portable, expected,
                        "portable, stride {stride} pad {pad} n {n}"
                    );
                }
            }
        }
    }

    #[test]
    fn depthwise_portable_rows_equal_the_simd_rows() {
        // Every block shape of both widths: rows of 1-10 and more vectors of 8 and 16
        // columns, partial vectors, and row counts that leave rows over after the stacked
        // blocks of 8, 4 and 2 rows.
        let mut shapes = vec![
            (3, [1, 1], 1, 6, 150),
            (5, [2, 1], 2, 9, 33),
            (3, [1, 3], 0, 4, 7),
            // Row strides above the kernel (block rows that share no input row).
            (1, [2, 2], 0, 17, 70),
            (1, [3, 1], 0, 25, 9),
            (5, [1, 1], 2, 13, 100),
            // Sizes only known at run time (the generic path).
            (7, [1, 1], 3, 12, 45),
            (3, [3, 1], 1, 20, 21),
        ];
        for w in [
            1, 5, 8, 9, 16, 17, 24, 31, 33, 40, 47, 48, 63, 64, 65, 72, 80, 87, 160, 161,
        ] {
            shapes.push((3, [1, 1], 1, 11, w));
            shapes.push((3, [2, 2], 1, 2 * 11 + 1, 2 * w));
        }
        // Every other shape with leaky applied in the stores (the random inputs and weights
        // are signed, so both of its sides are taken).
        for (case, (k, s, pad, h, w)) in shapes.into_iter().enumerate() {
            let leaky = case % 2 == 1;
            let g = ConvGeometry::new(1, h, w, 1, k, s, pad).unwrap_or_else(|| unreachable!());
            let src: Vec<f32> = crate::darknet::random::uniform_f32(3, h * w)
                .iter()
                .map(|v| v - 0.5)
                .collect();
            let weight = crate::darknet::random::uniform_f32(4, k * k);
            let mut scratch = DepthwiseScratch::default();
            let rows = prepare_depthwise_plane(&src, &g, (&weight, -0.25, leaky), &mut scratch);
            let n = g.out_h * g.out_w;
            // Both start as NaN (initialised), so a missed element fails the comparison.
            let values = |v: Vec<MaybeUninit<f32>>| -> Vec<f32> {
                // SAFETY: every element was initialised (to NaN, then by the kernel).
                v.into_iter().map(|x| unsafe { x.assume_init() }).collect()
            };
            let mut portable = vec![MaybeUninit::new(f32::NAN); n];
            depthwise_rows(&rows, &mut portable);
            let portable = values(portable);
            // What the SIMD kernels compute, one output at a time: bias, then the taps
            // column by column (kx, then ky), fused; then darknet's leaky (x times 1 or 0.1).
            #[cfg(target_arch = "x86_64")]
            let fused: Vec<u32> = (0..n)
                .map(|i| {
                    let (oy, ox) = (i / g.out_w, i % g.out_w);
                    let at = |offset: usize| rows.plane[oy * rows.row_step + offset + ox];
                    let sum = (0..k * k)
                        .map(|t| rows.taps[(t % k) * k + t / k])
                        .fold(rows.bias, |a, (offset, w)| w.mul_add(at(offset), a));
                    let slope = if leaky && sum <= 0.0 { 0.1 } else { 1.0 };
                    (sum * slope).to_bits()
                })
                .collect();
            #[cfg(target_arch = "x86_64")]
            if leaky {
                assert!(
                    fused.iter().any(|&v| f32::from_bits(v) < 0.0),
                    "k{k} s{s:?}"
                );
            }
            let mut simd = vec![MaybeUninit::new(f32::NAN); n];
            depthwise_plane(
                &src,
                &g,
                (&weight, -0.25, leaky),
                &mut simd,
                &mut DepthwiseScratch::default(),
            );
            let out = values(simd);
            let worst = lifebuoy_test_support::max_rel_diff(&out, &portable);
            assert!(worst <= 1e-6, "k{k} s{s:?}: {worst}");
            // The AVX2 kernel on its own (the dispatch above prefers AVX-512 where present):
            // the same sums in the same order as the AVX-512 one, FMA against the portable
            // code's separate multiply and add.
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                let mut avx2 = vec![MaybeUninit::new(f32::NAN); n];
                // SAFETY: AVX2 and FMA were detected; `rows` comes from prepare_depthwise_plane.
                unsafe { depthwise_rows_avx2(&rows, &mut avx2) };
                let avx2 = values(avx2);
                let worst = lifebuoy_test_support::max_rel_diff(&avx2, &portable);
                assert!(worst <= 1e-6, "avx2 k{k} s{s:?}: {worst}");
                assert!(
                    avx2.iter().map(|v| v.to_bits()).eq(fused.iter().copied()),
                    "k{k} s{s:?} {h}x{w}: AVX2 differs from the fused sums in (kx, ky) order"
                );
                if std::arch::is_x86_feature_detected!("avx512f") {
                    assert!(
                        out.iter().map(|v| v.to_bits()).eq(fused.iter().copied()),
                        "k{k} s{s:?} {h}x{w}: AVX-512 differs from the fused sums"
                    );
                    assert_eq!(
                        avx2.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        out.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        "k{k} s{s:?}: AVX2 and AVX-512 differ"
                    );
                }
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn pointwise_kernel_equals_fused_sums() {
        if !(std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma"))
        {
            return;
        }
        pointwise_equals_fused_sums(
            pointwise_avx2,
            &[1, 3, 16, 24, 64],
            &[1, 7, 8, 9, 23, 24, 25, 47, 100, 800],
        );
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn wide_pointwise_kernel_equals_fused_sums() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            return;
        }
        // Depths past one and two runs of WIDE_CHANNELS; widths around whole vectors, whole
        // 64-column blocks and spans.
        pointwise_equals_fused_sums(
            pointwise_avx512,
            &[
                1,
                3,
                17,
                64,
                WIDE_CHANNELS,
                WIDE_CHANNELS + 1,
                2 * WIDE_CHANNELS + 7,
            ],
            &[
                1,
                15,
                16,
                17,
                63,
                64,
                65,
                100,
                129,
                WIDE_SPAN + 44,
                2 * WIDE_SPAN + 1,
            ],
        );
    }

    /// Checks `kernel` bit for bit against one f32 accumulator per output taken in channel
    /// order, then the bias and the activation ([`activate_slice_biased`]), on every depth and
    /// width given, for whole and partial row ranges, and that nothing outside the tile is
    /// written.
    #[cfg(target_arch = "x86_64")]
    fn pointwise_equals_fused_sums(kernel: PointwiseKernel, depths: &[usize], widths: &[usize]) {
        let v = |seed, n: usize| -> Vec<f32> {
            crate::darknet::random::uniform_f32(seed, n)
                .iter()
                .map(|x| x - 0.5)
                .collect()
        };
        let out_c = 13;
        for &depth in depths {
            for &t in widths {
                for (p0, rows, activation) in [
                    (0, 0..13, Activation::Leaky),
                    (3, 2..7, Activation::Linear),
                    (5, 1..6, Activation::Logistic),
                    (1, 4..11, Activation::Mish),
                ] {
                    let n = p0 + t + 5;
                    let (x, w, bias) = (v(1, depth * n), v(2, out_c * depth), v(3, out_c));
                    let mut out = vec![f32::NAN; out_c * n];
                    // SAFETY: the caller checked the kernel's CPU features; x from p0 holds
                    // depth rows of n (the last one to p0 + t); out has out_c rows of n from
                    // column p0.
                    unsafe {
                        kernel(
                            &x[p0..p0 + (depth - 1) * n + t],
                            n,
                            (depth, t),
                            &w,
                            &bias,
                            activation,
                            out.as_mut_ptr().add(p0),
                            n,
                            rows.clone(),
                        );
                    }
                    for o in 0..out_c {
                        for q in 0..n {
                            let got = out[o * n + q];
                            if !(rows.contains(&o) && (p0..p0 + t).contains(&q)) {
                                assert!(got.is_nan(), "d{depth} t{t}: ({o}, {q}) written");
                                continue;
                            }
                            let sum = (0..depth)
                                .fold(0.0f32, |a, c| w[o * depth + c].mul_add(x[c * n + q], a));
                            let mut want = [sum];
                            activate_slice_biased(&mut want, bias[o], activation);
                            assert_eq!(
                                got.to_bits(),
                                want[0].to_bits(),
                                "d{depth} t{t} {activation:?}: ({o}, {q}) {got} vs {}",
                                want[0]
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn depthwise_equals_burn_grouped_conv() {
        let device = crate::cpu_device();
        for (b, c, k, s, pad, h, w, act) in [
            (1, 8, 3, [1, 1], 1, 17, 23, Activation::Leaky),
            (2, 5, 3, [2, 2], 1, 16, 15, Activation::Linear),
            (1, 6, 5, [1, 1], 2, 9, 8, Activation::Mish),
            (1, 4, 3, [2, 2], 1, 7, 7, Activation::Relu),
            (1, 3, 3, [3, 3], 0, 10, 11, Activation::Leaky),
            // Rows wider than a few register blocks, and unequal strides.
            (1, 3, 3, [1, 1], 1, 5, 150, Activation::Leaky),
            (1, 3, 3, [2, 1], 1, 9, 70, Activation::Linear),
            (1, 3, 5, [1, 2], 2, 11, 37, Activation::Leaky),
            // Rows narrower than the stride (a fuzzer find: the phase length underflowed).
            (1, 4, 3, [3, 3], 1, 4, 1, Activation::Leaky),
            (1, 2, 5, [4, 4], 2, 3, 2, Activation::Linear),
            // Channels enough for the blocked kernel (whole blocks of 16 and a partial one).
            (2, 24, 3, [1, 1], 1, 10, 10, Activation::Leaky),
            (1, 16, 3, [2, 2], 1, 21, 19, Activation::Relu),
            (1, 45, 5, [1, 1], 2, 7, 20, Activation::Mish),
        ] {
            let v = |seed, n: usize| {
                crate::darknet::random::uniform_f32(seed, n)
                    .iter()
                    .map(|x| x - 0.5)
                    .collect::<Vec<f32>>()
            };
            let x =
                Tensor::<4>::from_data(TensorData::new(v(5, b * c * h * w), [b, c, h, w]), &device);
            let weight =
                Tensor::<4>::from_data(TensorData::new(v(6, c * k * k), [c, 1, k, k]), &device);
            let bias = Tensor::<1>::from_data(TensorData::new(v(7, c), [c]), &device);
            let reference = composed(
                conv2d(
                    x.clone(),
                    weight.clone(),
                    Some(bias.clone()),
                    ConvOptions::new(s, [pad, pad], [1, 1], c),
                ),
                act,
            );
            let Ok(ours) = depthwise_block(x, &weight, &bias, s, pad, act) else {
                panic!("flex")
            };
            let worst = worst_relative_diff(ours, reference);
            assert!(worst < 1e-5, "c{c} k{k} s{s:?}: {worst}");
        }
    }

    #[test]
    fn fused_conv_equals_burn_conv_plus_activation() {
        let device = crate::cpu_device();
        let rnd = |seed, shape: [usize; 4]| {
            let v: Vec<f32> = crate::darknet::random::uniform_f32(seed, shape.iter().product())
                .iter()
                .map(|x| x - 0.5)
                .collect();
            Tensor::<4>::from_data(TensorData::new(v, shape), &device)
        };
        for (b, cin, cout, k, s, pad, h, w, act) in [
            (1, 3, 8, 3, 1, 1, 17, 23, Activation::Mish),
            (2, 4, 6, 3, 2, 1, 16, 15, Activation::Leaky),
            (1, 16, 24, 1, 1, 0, 9, 11, Activation::Linear),
            (2, 8, 5, 1, 2, 0, 8, 8, Activation::Logistic),
            (1, 5, 7, 5, 1, 2, 6, 7, Activation::Relu),
            (1, 64, 130, 3, 1, 1, 5, 4, Activation::Swish),
            (1, 2, 3, 3, 1, 0, 3, 3, Activation::Tanh),
            (1, 32, 16, 3, 1, 1, 70, 90, Activation::Leaky),
            // Rows narrower than the stride (a fuzzer find: the phase length underflowed).
            (1, 3, 4, 3, 3, 1, 5, 1, Activation::Leaky),
            (1, 2, 3, 5, 4, 2, 3, 2, Activation::Linear),
            // Few channels over several row blocks, strides 1 and 2, batch 2.
            (2, 3, 32, 3, 1, 1, 41, 37, Activation::Mish),
            (1, 3, 16, 3, 2, 1, 50, 33, Activation::Leaky),
            (1, 1, 9, 3, 2, 0, 20, 20, Activation::Linear),
            // Rows of more than one register block of 4 vectors (75 and 150 columns).
            (1, 3, 12, 3, 2, 1, 10, 150, Activation::Leaky),
            (1, 3, 5, 3, 1, 1, 3, 150, Activation::Relu),
            // More output channels than positions: the image's columns at once.
            (1, 256, 40, 3, 1, 1, 6, 6, Activation::Leaky),
            // A pointwise conv over tiles of 2048 positions.
            (1, 6, 8, 1, 1, 0, 64, 64, Activation::Leaky),
            (1, 40, 64, 3, 2, 1, 13, 11, Activation::Mish),
        ] {
            let x = rnd(1, [b, cin, h, w]);
            let weight = rnd(2, [cout, cin, k, k]);
            let bias = Tensor::<1>::from_data(
                TensorData::new(
                    (0..cout).map(|i| i as f32 * 0.1).collect::<Vec<f32>>(),
                    [cout],
                ),
                &device,
            );
            let reference = composed(
                conv2d(
                    x.clone(),
                    weight.clone(),
                    Some(bias.clone()),
                    ConvOptions::new([s, s], [pad, pad], [1, 1], 1),
                ),
                act,
            );
            let Ok(ours) = conv_block(x.clone(), &weight, &bias, [s, s], pad, act, None, false)
            else {
                panic!("flex")
            };
            let worst = worst_relative_diff(ours, reference);
            assert!(worst < 1e-5, "{cin}->{cout} k{k} s{s}: {worst}");
            #[cfg(target_arch = "x86_64")]
            if crate::nn::cpu_bf16::available() {
                // bf16: equal to the f32 convolution of the bf16-rounded input and weights
                // (up to f32 summation order).
                let round = |t: Tensor<4>| {
                    let dims = t.dims();
                    let v: Vec<f32> = t.into_data().try_to_vec::<f32>().unwrap_or_default();
                    let r: Vec<f32> = v
                        .iter()
                        .map(|x| {
                            f32::from_bits(
                                (x.to_bits() + 0x7fff + ((x.to_bits() >> 16) & 1)) & 0xffff_0000,
                            )
                        })
                        .collect();
                    (v, Tensor::<4>::from_data(TensorData::new(r, dims), &device))
                };
                let (w_values, w_rounded) = round(weight.clone());
                let (_, x_rounded) = round(x);
                let reference = composed(
                    conv2d(
                        x_rounded.clone(),
                        w_rounded,
                        Some(bias.clone()),
                        ConvOptions::new([s, s], [pad, pad], [1, 1], 1),
                    ),
                    act,
                );
                let packed =
                    ReducedWeights::new(&w_values, cout, cin, k).unwrap_or_else(|| unreachable!());
                let run = |x: Tensor<4>, bf16_out: bool| {
                    let y =
                        conv_block(x, &weight, &bias, [s, s], pad, act, Some(&packed), bf16_out);
                    y.unwrap_or_else(|_| panic!("flex"))
                };
                let ours = run(x_rounded.clone(), false);
                // From a bf16 map of the (rounded) input, into a bf16 map: the f32 output's
                // values rounded, bit for bit, on every path (Winograd's too); an odd output
                // count stays f32.
                let map_in = crate::nn::cpu_maps::to_bf16(x_rounded.clone());
                if let Some(map_in) = map_in {
                    let from_map = run(map_in.clone(), false);
                    assert_eq!(from_map.dtype(), DType::F32);
                    let exact =
                        |t: Tensor<4>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
                    let f32_values = exact(ours.clone());
                    assert_eq!(exact(from_map), f32_values, "{cin}->{cout} k{k} s{s}");
                    let map_out = run(map_in, true);
                    let n = f32_values.len();
                    assert_eq!(crate::nn::cpu_maps::is_bf16(&map_out), n % 2 == 0);
                    let rounded: Vec<f32> = f32_values
                        .iter()
                        .map(|&v| {
                            crate::nn::cpu_maps::bf16_value(crate::nn::cpu_maps::bf16_bits(v))
                        })
                        .collect();
                    let widened = exact(crate::nn::cpu_maps::to_f32(map_out));
                    let want = if n % 2 == 0 { rounded } else { f32_values };
                    assert_eq!(widened, want, "bf16 map {cin}->{cout} k{k} s{s}");
                }
                // Winograd's bf16 path rounds the transformed input and kernels instead of
                // the input and weights themselves, so it is not this reference's; its error
                // against the convolution's definition is held to the direct bf16 path's in
                // `cpu_winograd`'s tests.
                let g = ConvGeometry::new(cin, h, w, cout, k, [s, s], pad)
                    .unwrap_or_else(|| unreachable!());
                if !crate::nn::cpu_winograd::applies_bf16(&g) {
                    let worst = worst_relative_diff(ours, reference);
                    assert!(worst < 1e-5, "bf16 {cin}->{cout} k{k} s{s}: {worst}");
                }
            }
        }
    }
}

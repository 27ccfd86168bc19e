//! Reduced-precision convolution GEMM: bf16 weights and inputs, f32 accumulation, on Intel
//! AMX or on AVX-512 BF16.
//!
//! The opt-in [`crate::Precision::Bf16`] mode. Each conv block keeps a copy of its weights
//! rounded to bf16 ([`PackedBf16`], padded to the 32 x 32 blocks of the kernels). During a
//! forward pass a convolution's input is rounded to bf16 once, into pairs of channels with the
//! convolution's padding and stride phases laid out ([`PackedImage`]), so that the im2col
//! columns of every span of output positions (64 to 256, [`span_for`]) are copies of contiguous
//! runs of pairs in the pair-interleaved ("VNNI") layout that both instruction sets read (no
//! f32 im2col matrix; a 1x1 convolution with stride 1 rounds its input span by span instead, as
//! it has no im2col expansion to save). Each 32 output channels x 32 positions block is then accumulated in
//! f32, by `tdpbf16ps` in four AMX tile registers or by `vdpbf16ps` in sixteen AVX-512
//! registers (eight channels x two vectors at a time). bf16 keeps f32's
//! exponent but only 8 bits of mantissa, so each product carries a relative error up to about
//! 2^-8; the sums stay f32. The accuracy on real models is measured in the README (and asserted
//! by `tests/darknet_reference.rs`).
//!
//! The stride-1 3x3 convolutions of large maps run instead by Winograd's F(2x2, 3x3) with
//! bf16 products on AVX-512 BF16 ([`product_block_bf16`], called from `cpu_winograd`).
//!
//! The input may also be a bf16 map (`cpu_maps`: what the network keeps between bf16 layers),
//! whose values are paired as they are, without rounding, and the output one ([`OutRows`]):
//! each span's sums are then activated in a stage and rounded into it.
//!
//! [`kernel`] picks, once per process, AMX where the CPU has it (AMX-TILE, AMX-BF16: Sapphire
//! Rapids and later) and the kernel consents (Linux `arch_prctl(ARCH_REQ_XCOMP_PERM)`), else
//! AVX-512 BF16 (Cooper Lake, Zen 4 and later), else none. Tile instructions are written as
//! inline assembly, as Rust's AMX intrinsics are not stable.

use crate::darknet::Activation;
use crate::nn::cpu::activate_slice;
use crate::nn::cpu_conv::ConvGeometry;
use crate::nn::cpu_maps::{OutRows, Values};
use std::arch::asm;
use std::arch::x86_64::*;
use std::mem::MaybeUninit;
use std::sync::OnceLock;

/// The instructions a bf16 GEMM runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// Intel AMX tiles (`tdpbf16ps`).
    Amx,
    /// AVX-512 BF16 dot products (`vdpbf16ps`).
    Avx512,
}

impl Kernel {
    /// Every kernel, fastest first.
    const ALL: [Kernel; 2] = [Kernel::Amx, Kernel::Avx512];

    /// Whether this CPU (and, for AMX, the OS) lets the process run this kernel (checked once
    /// for AMX, where the permission is requested on the first call).
    pub fn is_supported(self) -> bool {
        match self {
            Kernel::Amx => amx_available(),
            Kernel::Avx512 => {
                is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512bf16")
            }
        }
    }
}

/// The fastest bf16 kernel this CPU runs: AMX, else AVX-512 BF16, else none.
pub fn kernel() -> Option<Kernel> {
    Kernel::ALL.into_iter().find(|k| k.is_supported())
}

/// Whether bf16 convolutions can run here ([`kernel`] found one).
pub fn available() -> bool {
    kernel().is_some()
}

/// Whether this CPU and OS let the process use AMX bf16 (checked once, permission requested on
/// the first call).
fn amx_available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        // CPUID.(7,0).EDX bit 22 is AMX-BF16, bit 24 AMX-TILE (leaf 7 if the CPU has it).
        let cpu = __cpuid_count(0, 0).eax >= 7 && {
            let edx = __cpuid_count(7, 0).edx;
            edx & (1 << 22) != 0 && edx & (1 << 24) != 0
        };
        cpu && request_tile_data_permission()
    })
}

/// Linux: `arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`, which AMX tile data needs
/// before first use (the kernel then saves the tiles on context switches).
fn request_tile_data_permission() -> bool {
    if !cfg!(target_os = "linux") {
        return false;
    }
    const SYS_ARCH_PRCTL: i64 = 158;
    const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
    const XFEATURE_XTILEDATA: i64 = 18;
    let ret: i64;
    // SAFETY: a plain syscall; it only changes this process's permitted xsave features.
    unsafe {
        asm!(
            "syscall",
            inlateout("rax") SYS_ARCH_PRCTL => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack)
        );
    }
    ret == 0
}

/// Output channels and k (reduction) per block: two 16-row tiles, one 32-element bf16 row.
const BLOCK: usize = 32;
/// Positions packed per pass over the weights at most: eight blocks of 32 (see [`span_for`]).
const MAX_SPAN: usize = 8 * BLOCK;

/// Positions packed per pass over the weights (a span) for a reduction of `pair_rows` rows of
/// pairs: the widest of 256, 128 and 64 whose packed columns (`4 * pair_rows` bytes per
/// position) fit in half of L2, else 64. A span's columns are read once per block of 32 output
/// channels, so they must stay in L2; but each span also reads a run of every input row and
/// writes one of every output row (a plane apart), and the longer those runs, the better the
/// prefetchers follow them. On the Zen 4 VM (2 threads, per-layer medians of yolov4 at 416,
/// alternating with 64-position spans), 256 positions took 0.80-0.89 of the time for the 1x1
/// convolutions of 64-128 channels at 104 x 104 and 208 x 208, 0.91-0.93 for those of 256 at
/// 52 x 52, about 1.0 for 1024 to 1152 channel rows; but 1.03-1.11 for 2304 and 4608 (their
/// columns, 1.2 and 2.4 MB, spill from the 1 MB L2).
fn span_for(pair_rows: usize) -> usize {
    let budget = crate::nn::cpu_conv::l2_bytes() / 2;
    [MAX_SPAN, 4 * BLOCK]
        .into_iter()
        .find(|&span| span * 4 * pair_rows <= budget)
        .unwrap_or(2 * BLOCK)
}

/// f32 to bf16, rounding to nearest even (darknet weights and activations are finite).
#[inline(always)]
pub(crate) fn bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    (bits.wrapping_add(0x7fff + ((bits >> 16) & 1)) >> 16) as u16
}

/// A conv block's `[out_c, in_c, k, k]` weights rounded to bf16, each row in the reduction
/// order of [`PackedImage`]: kernel tap by kernel tap, the input channels of a tap in pairs
/// `(c, c + 1)` (an odd channel count padded with a zero channel); the reduction padded to a
/// multiple of 32 and the rows to a multiple of 32 plus 32, with zeros.
#[derive(Debug, Clone)]
pub struct PackedBf16 {
    rows: usize,
    in_c: usize,
    k: usize,
    k_pad: usize,
    data: Vec<u16>,
    /// The Winograd-transformed weights in bf16 pairs, made on first use from the f32 weights
    /// these were packed from (see `cpu_winograd::conv_into_bf16`).
    winograd: OnceLock<Option<Vec<u32>>>,
}

impl PackedBf16 {
    /// Packs `weight` (`rows x in_c x k x k`, row-major). `None` when the sizes disagree or one
    /// is zero.
    pub fn new(weight: &[f32], rows: usize, in_c: usize, k: usize) -> Option<Self> {
        let taps = k.checked_mul(k)?;
        if weight.len() != rows.checked_mul(in_c)?.checked_mul(taps)? || in_c == 0 || k == 0 {
            return None;
        }
        let channels = 2 * in_c.div_ceil(2);
        let k_pad = taps.checked_mul(channels)?.div_ceil(BLOCK) * BLOCK;
        // One block of slack: a 32-row block may start at any row of a job's range.
        let rows_pad = rows.div_ceil(BLOCK) * BLOCK + BLOCK;
        let mut data = vec![0u16; rows_pad.checked_mul(k_pad)?];
        for (dst, src) in data
            .chunks_exact_mut(k_pad)
            .zip(weight.chunks_exact(in_c * taps))
        {
            for (c, taps_of_c) in src.chunks_exact(taps).enumerate() {
                for (tap, w) in taps_of_c.iter().enumerate() {
                    dst[tap * channels + c] = bf16(*w);
                }
            }
        }
        Some(Self {
            rows,
            in_c,
            k,
            k_pad,
            data,
            winograd: OnceLock::new(),
        })
    }

    /// The Winograd weights of these weights, made by `make` on the first call (by one thread;
    /// others wait for it). The caller passes the f32 weights these were packed from: a block
    /// that changes its weights packs them again (`ConvBlock::set_precision`), which starts
    /// afresh.
    pub(crate) fn winograd(&self, make: impl FnOnce() -> Option<Vec<u32>>) -> Option<&[u32]> {
        self.winograd.get_or_init(make).as_deref()
    }

    /// Whether these are weights of the convolution `g` (its output and input channels and
    /// kernel size).
    pub fn fits(&self, g: &ConvGeometry) -> bool {
        (self.rows, self.in_c, self.k) == (g.out_c, g.in_c, g.k)
    }

    /// Pairs of reduction rows that hold weights: `k * k` taps of `in_c / 2` (rounded up) pairs.
    fn pair_rows(&self) -> usize {
        self.k * self.k * self.in_c.div_ceil(2)
    }
}

/// The tile configuration: palette 1, tiles 0-7 all 16 rows of 64 bytes.
#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    reserved: [u8; 14],
    bytes_per_row: [u16; 16],
    rows: [u8; 16],
}

const TILE_CONFIG: TileConfig = {
    let mut c = TileConfig {
        palette: 1,
        start_row: 0,
        reserved: [0; 14],
        bytes_per_row: [0; 16],
        rows: [0; 16],
    };
    let mut t = 0;
    while t < 8 {
        c.bytes_per_row[t] = 64;
        c.rows[t] = 16;
        t += 1;
    }
    c
};

/// One image's input to a convolution, rounded to bf16 once for the whole layer and laid out
/// so that every row of its im2col matrix is made of runs of contiguous bf16 pairs: pairs of
/// channels `(2 cp, 2 cp + 1)` (the even channel in the low half of each 32-bit pair, zero for
/// the missing channel of an odd count), each channel pair's plane zero-padded by the
/// convolution's padding on every side, and each padded row split into its `stride_x` phases
/// (`phase[q] = row[q * stride_x + r]`, zeros past the row). Reduction row `(tap (ky, kx), cp)`
/// of output position `(oy, ox)` is then the pair at [`PackedImage::tap_offsets`]`[tap * pairs +
/// cp] + oy * stride_y * row_len + ox`: a tap shifts a whole output row by a constant, so the
/// im2col columns of a span of positions are copies of runs ([`pack_span`]).
///
/// The pairs are kept in an `f32` buffer from [`crate::nn::buffers`] (one pair per float, as
/// bits), so that each layer reuses the memory an earlier one freed.
pub struct PackedImage {
    data: Vec<f32>,
    g: ConvGeometry,
    /// Pairs per padded row: `stride_x * phase_len`.
    row_len: usize,
    /// Offset of each reduction row's pair at output position (0, 0), in the order of
    /// [`PackedBf16`]'s rows.
    tap_offsets: Vec<usize>,
    /// The largest of `tap_offsets`.
    max_tap_offset: usize,
}

impl PackedImage {
    /// Packs `image` (`in_c x in_h x in_w` floats) for the convolution `g`. `None` where the
    /// length disagrees with `g`, `g` is not consistent, or the CPU lacks AVX-512F (which every
    /// bf16 kernel's CPU has).
    #[cfg(test)]
    pub fn new(image: &[f32], g: &ConvGeometry) -> Option<Self> {
        Self::from_values(Values::F32(image), g)
    }

    /// [`Self::new`] for an image of f32 values or of bf16 ones (whose pairs are their bits,
    /// interleaved, with no rounding).
    pub(crate) fn from_values(image: Values, g: &ConvGeometry) -> Option<Self> {
        use rayon::prelude::*;
        if !is_x86_feature_detected!("avx512f")
            || !g.is_consistent()
            || image.len() != g.in_c.checked_mul(g.in_h)?.checked_mul(g.in_w)?
        {
            return None;
        }
        let sx = g.stride[1];
        let (padded_h, padded_w) = (g.in_h + 2 * g.pad, g.in_w + 2 * g.pad);
        let phase_len = padded_w.div_ceil(sx);
        let row_len = sx.checked_mul(phase_len)?;
        let plane = padded_h.checked_mul(row_len)?;
        let pairs = g.in_c.div_ceil(2);
        let len = pairs.checked_mul(plane)?;
        let mut data = crate::nn::buffers::buffer(len);
        data.reserve(len);
        let in_plane = g.in_h * g.in_w;
        {
            let per_pair = 2 * in_plane + plane;
            data.spare_capacity_mut()[..len]
                .par_chunks_mut(plane.max(1))
                .enumerate()
                .with_min_len(((1 << 16) / per_pair.max(1)).max(1))
                .for_each_init(Vec::new, |row, (cp, dst)| {
                    let channel = |c: usize| image.get(c * in_plane..(c + 1) * in_plane);
                    let even = channel(2 * cp).unwrap_or(Values::F32(&[]));
                    let odd = channel(2 * cp + 1);
                    // SAFETY: AVX-512F was checked above.
                    unsafe { pack_plane(even, odd, g, (phase_len, row_len), dst, row) };
                });
        }
        // SAFETY: the planes above wrote all `len` values.
        unsafe { data.set_len(len) };
        let tap_offsets = (0..g.k * g.k)
            .flat_map(|tap| {
                let (ky, kx) = (tap / g.k, tap % g.k);
                let at = ky * row_len + (kx % sx) * phase_len + kx / sx;
                (0..pairs).map(move |cp| cp * plane + at)
            })
            .collect::<Vec<usize>>();
        let max_tap_offset = tap_offsets.iter().copied().max().unwrap_or(0);
        Some(Self {
            data,
            g: *g,
            row_len,
            tap_offsets,
            max_tap_offset,
        })
    }

    /// The pairs, as bits.
    fn pairs(&self) -> &[u32] {
        // SAFETY: f32 and u32 have one size and alignment, and every bit pattern is a u32.
        unsafe { std::slice::from_raw_parts(self.data.as_ptr().cast::<u32>(), self.data.len()) }
    }

    /// Returns the buffer to [`crate::nn::buffers`].
    pub fn give_back(self) {
        crate::nn::buffers::give_back(self.data);
    }
}

/// Writes one channel pair's padded, phase-split plane of a [`PackedImage`] (`dst`, `padded_h
/// x row_len` pairs) from the channels' planes `even` and `odd` (`in_h x in_w`; `odd` `None`
/// past an odd channel count); `row` is scratch.
///
/// # Safety
/// The CPU must support AVX-512F.
#[target_feature(enable = "avx512f")]
unsafe fn pack_plane(
    even: Values,
    odd: Option<Values>,
    g: &ConvGeometry,
    (phase_len, row_len): (usize, usize),
    dst: &mut [MaybeUninit<f32>],
    row: &mut Vec<u32>,
) {
    let (w, pad, sx) = (g.in_w, g.pad, g.stride[1]);
    // The padded row (its padding stays zero, each row writes its interior), and 32 pairs of
    // zeros for the stride-2 split's last two vectors.
    row.clear();
    row.resize(row_len + 32, 0);
    for (y, dst) in dst.chunks_exact_mut(row_len).enumerate() {
        let source = y
            .checked_sub(pad)
            .filter(|&iy| iy < g.in_h)
            .map(|iy| iy * w..(iy + 1) * w);
        let Some(source) = source else {
            dst.fill(MaybeUninit::new(0.0));
            continue;
        };
        // (`PackedImage::from_values` checked the planes' lengths against `g`.)
        let e = even.get(source.clone()).unwrap_or(Values::F32(&[]));
        let o = odd.and_then(|odd| odd.get(source));
        if sx == 1 {
            // SAFETY: `dst` is `row_len` = padded_w pairs; AVX-512F (the caller).
            let dst =
                unsafe { std::slice::from_raw_parts_mut(dst.as_mut_ptr().cast::<u32>(), row_len) };
            dst[..pad].fill(0);
            dst[pad + w..].fill(0);
            // SAFETY: as above.
            unsafe { pairs_into(e, o, &mut dst[pad..pad + w]) };
            continue;
        }
        // SAFETY: AVX-512F (the caller); the row holds padded_w >= pad + w pairs.
        unsafe { pairs_into(e, o, &mut row[pad..pad + w]) };
        // SAFETY: as above; `dst` is `row_len` pairs.
        let dst =
            unsafe { std::slice::from_raw_parts_mut(dst.as_mut_ptr().cast::<u32>(), row_len) };
        let (phase0, phase1) = dst.split_at_mut(phase_len);
        if sx == 2 {
            let (even_lanes, odd_lanes) = (
                _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30),
                _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31),
            );
            for q in (0..phase_len).step_by(16) {
                let mask: __mmask16 = (1u32 << (phase_len - q).min(16)).wrapping_sub(1) as u16;
                // SAFETY: the row holds row_len + 32 >= 2 * q + 32 pairs; the masked stores
                // write lanes q.. < phase_len of each phase.
                unsafe {
                    let a = _mm512_loadu_si512(row.as_ptr().add(2 * q).cast());
                    let b = _mm512_loadu_si512(row.as_ptr().add(2 * q + 16).cast());
                    let (p0, p1) = (
                        _mm512_permutex2var_epi32(a, even_lanes, b),
                        _mm512_permutex2var_epi32(a, odd_lanes, b),
                    );
                    _mm512_mask_storeu_epi32(phase0.as_mut_ptr().add(q).cast(), mask, p0);
                    _mm512_mask_storeu_epi32(phase1.as_mut_ptr().add(q).cast(), mask, p1);
                }
            }
        } else {
            for (i, d) in dst.iter_mut().enumerate() {
                let (phase, q) = (i / phase_len, i % phase_len);
                *d = row[q * sx + phase];
            }
        }
    }
}

/// `dst[j] = bf16(even[j]) | bf16(odd[j]) << 16` (`odd` zero when `None`), 16 pairs per step,
/// each rounded as [`bf16`] does (to nearest even, on the bits).
///
/// # Safety
/// The CPU must support AVX-512F. (Slicing checks the lengths: `dst` as long as `even`, `odd`
/// too.)
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn round_pairs(even: &[f32], odd: Option<&[f32]>, dst: &mut [u32]) {
    let n = even.len();
    let (dst, odd) = (&mut dst[..n], odd.map(|o| &o[..n]));
    let half = _mm512_set1_epi32(0x7fff);
    let one = _mm512_set1_epi32(1);
    let high = _mm512_set1_epi32(0xffff_0000_u32 as i32);
    // bits + 0x7fff + ((bits >> 16) & 1): the bf16 of a lane is the top half of the sum.
    let round = |v: __m512i| {
        _mm512_add_epi32(
            v,
            _mm512_add_epi32(half, _mm512_and_si512(_mm512_srli_epi32(v, 16), one)),
        )
    };
    for j in (0..n).step_by(16) {
        let mask: __mmask16 = (1u32 << (n - j).min(16)).wrapping_sub(1) as u16;
        // SAFETY: the masked loads and store touch lanes j..min(j + 16, n) of slices of n.
        unsafe {
            let e = _mm512_maskz_loadu_epi32(mask, even.as_ptr().add(j).cast());
            let o = match odd {
                Some(odd) => _mm512_maskz_loadu_epi32(mask, odd.as_ptr().add(j).cast()),
                None => _mm512_setzero_si512(),
            };
            let pairs = _mm512_or_si512(
                _mm512_srli_epi32(round(e), 16),
                _mm512_and_si512(round(o), high),
            );
            _mm512_mask_storeu_epi32(dst.as_mut_ptr().add(j).cast(), mask, pairs);
        }
    }
}

/// `dst[j]` = the bf16 pair of `even[j]` and `odd[j]` (zero for `None`): rounded from f32
/// values ([`round_pairs`]), or bf16 bits interleaved as they are. (Slicing checks the lengths:
/// `dst` as long as `even`, `odd` too.)
///
/// # Safety
/// The CPU must support AVX-512F.
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn pairs_into(even: Values, odd: Option<Values>, dst: &mut [u32]) {
    match (even, odd) {
        // SAFETY: AVX-512F (the caller).
        (Values::F32(e), None) => unsafe { round_pairs(e, None, dst) },
        // SAFETY: as above.
        (Values::F32(e), Some(Values::F32(o))) => unsafe { round_pairs(e, Some(o), dst) },
        // SAFETY: as above.
        (Values::Bf16(e), None) => unsafe { interleave_pairs(e, None, dst) },
        // SAFETY: as above.
        (Values::Bf16(e), Some(Values::Bf16(o))) => unsafe { interleave_pairs(e, Some(o), dst) },
        // One image holds one kind of value; a mixed pair is rounded element by element.
        (e, o) => {
            let n = e.len();
            let bits = |v: Values, j: usize| match v {
                Values::F32(v) => bf16(v[j]),
                Values::Bf16(v) => v[j],
            };
            for (j, d) in dst[..n].iter_mut().enumerate() {
                *d = u32::from(bits(e, j)) | o.map_or(0, |o| u32::from(bits(o, j)) << 16);
            }
        }
    }
}

/// `dst[j] = even[j] | odd[j] << 16` (`odd` zero when `None`), 16 pairs per step.
///
/// # Safety
/// The CPU must support AVX-512F. (Slicing checks the lengths: `dst` as long as `even`, `odd`
/// too.)
#[target_feature(enable = "avx512f")]
unsafe fn interleave_pairs(even: &[u16], odd: Option<&[u16]>, dst: &mut [u32]) {
    let n = even.len();
    let (dst, odd) = (&mut dst[..n], odd.map(|o| &o[..n]));
    let whole = n / 16 * 16;
    for j in (0..whole).step_by(16) {
        // SAFETY: j + 16 <= n elements of each slice.
        unsafe {
            let e = _mm512_cvtepu16_epi32(_mm256_loadu_si256(even.as_ptr().add(j).cast()));
            let o = match odd {
                Some(odd) => _mm512_slli_epi32::<16>(_mm512_cvtepu16_epi32(_mm256_loadu_si256(
                    odd.as_ptr().add(j).cast(),
                ))),
                None => _mm512_setzero_si512(),
            };
            _mm512_storeu_si512(dst.as_mut_ptr().add(j).cast(), _mm512_or_si512(e, o));
        }
    }
    for j in whole..n {
        dst[j] = u32::from(even[j]) | odd.map_or(0, |o| u32::from(o[j]) << 16);
    }
}

/// `dst[j] = bf16(src[j])`, 32 values per step (the rounding of [`bf16`]): the even and the
/// odd values of two rounded vectors gathered by two permutes, paired in 32-bit lanes and
/// stored whole (AVX-512F has no 16-bit permute, and its narrowing store, `vpmovdw` to
/// memory, took most of the rounding's samples in a profile on the Zen 4 VM).
///
/// # Safety
/// The CPU must support AVX-512F; `dst` points to `src.len()` writable u16.
#[target_feature(enable = "avx512f")]
unsafe fn round_store(src: &[f32], dst: *mut u16) {
    let n = src.len();
    let half = _mm512_set1_epi32(0x7fff);
    let one = _mm512_set1_epi32(1);
    let high = _mm512_set1_epi32(0xffff_0000_u32 as i32);
    // The bf16 of each lane in its top half.
    let round = |v: __m512i| {
        _mm512_add_epi32(
            v,
            _mm512_add_epi32(half, _mm512_and_si512(_mm512_srli_epi32::<16>(v), one)),
        )
    };
    let (even_lanes, odd_lanes) = (
        _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30),
        _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31),
    );
    let whole = n / 32 * 32;
    for j in (0..whole).step_by(32) {
        // SAFETY: elements j..j + 32 of `src` and of the n writable u16 at `dst`.
        unsafe {
            let a = round(_mm512_loadu_si512(src.as_ptr().add(j).cast()));
            let b = round(_mm512_loadu_si512(src.as_ptr().add(j + 16).cast()));
            let (even, odd) = (
                _mm512_permutex2var_epi32(a, even_lanes, b),
                _mm512_permutex2var_epi32(a, odd_lanes, b),
            );
            let pairs = _mm512_or_si512(_mm512_srli_epi32::<16>(even), _mm512_and_si512(odd, high));
            _mm512_storeu_si512(dst.add(j).cast(), pairs);
        }
    }
    for (j, &x) in src.iter().enumerate().skip(whole) {
        // SAFETY: j < n.
        unsafe { dst.add(j).write(bf16(x)) };
    }
}

/// Writes `values` at `out`: copied, or rounded to bf16 (a bf16 map's bits).
///
/// # Safety
/// The CPU must support AVX-512F; `values.len()` elements from `out` are writable and this
/// thread's alone.
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn write_out(out: OutRows, values: &[f32]) {
    // SAFETY: (the caller guarantees) writable and this thread's; AVX-512F.
    unsafe {
        match out {
            OutRows::F32(p) => std::ptr::copy_nonoverlapping(values.as_ptr(), p, values.len()),
            OutRows::Bf16(p) => round_store(values, p),
        }
    }
}

/// Copies the im2col columns of output positions `p..p + span` of `image` into `packed`:
/// reduction pair row `r`, column `j` at `packed[r * width + j]`, for `r` below the image's
/// pair rows; the rows from there to the end of `packed` are zeroed (AMX's reduction, padded
/// to 32). The columns past `span` are left as they are (the kernels do not store their sums).
///
/// # Safety
/// The CPU must support AVX-512F; `span <= width <= MAX_SPAN`. (Slicing checks the rest.)
#[target_feature(enable = "avx512f")]
unsafe fn pack_span(
    image: &PackedImage,
    p: usize,
    (span, width): (usize, usize),
    packed: &mut [u32],
) {
    let g = &image.g;
    assert!(span <= width && width <= MAX_SPAN);
    // Runs of positions within one output row: (first column j, length, offset of the run).
    let mut runs = [(0usize, 0usize, 0usize); MAX_SPAN];
    let (mut count, mut j) = (0, 0);
    while j < span {
        let (oy, ox) = ((p + j) / g.out_w, (p + j) % g.out_w);
        let len = (g.out_w - ox).min(span - j);
        runs[count] = (j, len, oy * g.stride[0] * image.row_len + ox);
        count += 1;
        j += len;
    }
    let pairs = image.pairs();
    // Every run of every reduction row lies inside the image (checked once, not per copy; the
    // runs' offsets grow with j).
    let end = runs[..count].last().map_or(0, |&(_, len, at)| at + len);
    assert!(image.max_tap_offset + end <= pairs.len());
    let (filled, zeros) = packed.split_at_mut(image.tap_offsets.len() * width);
    zeros.fill(0);
    for (dst, &tap) in filled.chunks_exact_mut(width).zip(&image.tap_offsets) {
        for &(j, len, at) in &runs[..count] {
            // SAFETY: pairs tap + at.. + len are in the image (the assertion above); the
            // destination's j + len <= span <= width.
            unsafe {
                let (src, dst) = (pairs.as_ptr().add(tap + at), dst.as_mut_ptr().add(j));
                let mut i = 0;
                while i + 16 <= len {
                    _mm512_storeu_si512(dst.add(i).cast(), _mm512_loadu_si512(src.add(i).cast()));
                    i += 16;
                }
                if i < len {
                    let mask: __mmask16 = (1u32 << (len - i)).wrapping_sub(1) as u16;
                    let v = _mm512_maskz_loadu_epi32(mask, src.add(i).cast());
                    _mm512_mask_storeu_epi32(dst.add(i).cast(), mask, v);
                }
            }
        }
    }
}

/// Per-thread buffers of [`gemm_bf16`]: the current span of im2col columns, in bf16 pairs,
/// and (for a bf16 output) the span's f32 sums before they are rounded.
pub type Bf16Scratch = (Vec<u32>, Vec<f32>);

/// The im2col matrix of a [`gemm_bf16`].
#[derive(Clone, Copy)]
pub enum Columns<'a> {
    /// Rows of f32 columns `stride` floats apart, rounded span by span as they are used: the
    /// input of a 1x1 convolution with stride 1 and no padding, whose columns are the image.
    Matrix {
        /// The rows (f32 values or bf16 bits).
        cols: Values<'a>,
        /// Floats from one row to the next.
        stride: usize,
    },
    /// The columns of a packed image's convolution, copied span by span ([`pack_span`]).
    Image(&'a PackedImage),
}

/// `out[o * out_stride + j] = activation(bias[o] + sum_k weight[o, k] * columns[k][p0 + j])`
/// for `o` in `rows`, `j` in `0..t`: a convolution with bf16 products and f32 sums, on
/// [`kernel`]'s instructions, the activation applied to each span of columns ([`span_for`]) as
/// soon as its rows are done, while they are in cache. (A separate pass over the tile, as before, read a
/// 208 x 208 1x1 layer's output back from L3: its Mish took 0.6 ms of its 2.4 there. In the
/// registers of each 8 x 32 block, the Mish layer took 1.06x the time of the separate pass.)
/// Nothing is done where there is no bf16 kernel or the weights are not those of the image's
/// convolution, or not a 1x1 convolution's for a matrix. For a bf16 `out` the span's sums go
/// to the scratch first and are rounded once activated (a bf16 map for the next layer).
///
/// # Safety
/// `rows.end <= weight.rows <= bias.len()`; `out` points to memory this call may write at `o *
/// out_stride + j` for those `o` and `j` (elements of its kind); `p0 + t` is at most the
/// number of columns: a [`Columns::Image`]'s `out_h * out_w`, or those of each of a
/// [`Columns::Matrix`]'s `in_c` rows (slicing checks that the rows are there).
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_bf16(
    weight: &PackedBf16,
    rows: std::ops::Range<usize>,
    columns: Columns,
    (p0, t): (usize, usize),
    (bias, activation): (&[f32], Activation),
    out: OutRows,
    out_stride: usize,
    packed: &mut Bf16Scratch,
) {
    let Some(kernel) = kernel() else {
        return;
    };
    let fits = match columns {
        Columns::Image(image) => weight.fits(&image.g),
        Columns::Matrix { .. } => weight.k == 1,
    };
    if !fits {
        return;
    }
    let width = span_for(reduction_pair_rows(kernel, weight));
    // SAFETY: (the caller guarantees) the operands; `kernel` is supported here.
    unsafe {
        gemm_bf16_on(
            (kernel, width),
            weight,
            rows,
            (columns, p0, t),
            (bias, activation),
            (out, out_stride),
            packed,
        )
    }
}

/// Pair rows of k that `kernel` reduces over with `weight`: AMX reads whole 32-deep tiles;
/// AVX-512 only the pairs that hold weights (a 1x1 convolution from 8 channels: 4 pair rows,
/// not 16).
fn reduction_pair_rows(kernel: Kernel, weight: &PackedBf16) -> usize {
    match kernel {
        Kernel::Amx => weight.k_pad / 2,
        Kernel::Avx512 => weight.pair_rows(),
    }
}

/// [`gemm_bf16`] on the given kernel, in spans of `width` positions (a multiple of 32, at most
/// [`MAX_SPAN`]).
///
/// # Safety
/// `kernel.is_supported()`; the operands as [`gemm_bf16`]'s.
unsafe fn gemm_bf16_on(
    (kernel, width): (Kernel, usize),
    weight: &PackedBf16,
    rows: std::ops::Range<usize>,
    (columns, p0, t): (Columns, usize, usize),
    (bias, activation): (&[f32], Activation),
    (out, out_stride): (OutRows, usize),
    (packed, stage): &mut Bf16Scratch,
) {
    let k_pad = weight.k_pad;
    // Pair rows of k, each `width` columns of (k, k + 1) bf16 pairs.
    let pair_rows = reduction_pair_rows(kernel, weight);
    assert!(width.is_multiple_of(BLOCK) && (BLOCK..=MAX_SPAN).contains(&width));
    // Grown, never cleared: the packing writes every value the block kernels use.
    if packed.len() < pair_rows * width {
        packed.resize(pair_rows * width, 0);
    }
    let packed = &mut packed[..pair_rows * width];
    // A bf16 output: the blocks' f32 sums of a span go to the stage (rows.len() rows of width),
    // are activated there (as the f32 output's rows are, in place) and rounded into `out`,
    // whose lines are fetched for writing when the span starts. (Rounding each register
    // block's sums as it is done, or each block of 32 rows', instead, or skipping the
    // prefetch, each made a 208 x 208 1x1 layer with Mish slower on the Zen 4 VM.)
    let staged = matches!(out, OutRows::Bf16(_));
    if staged && stage.len() < rows.len() * width {
        stage.resize(rows.len() * width, 0.0);
    }
    // Row o, column j of span j0's f32 sums: in the f32 output, or in the stage.
    let stage = stage.as_mut_ptr();
    let sum_at = |o: usize, j0: usize, j: usize| -> *mut f32 {
        match out {
            OutRows::F32(p) => p.wrapping_add(o * out_stride + j0 + j),
            OutRows::Bf16(_) => stage.wrapping_add((o - rows.start) * width + j),
        }
    };
    let sums_stride = if staged { width } else { out_stride };
    // Rows `finished` of span j0 (`span` columns) of the sums: activated, and from the stage
    // rounded into `out`.
    let finish = |finished: std::ops::Range<usize>, j0: usize, span: usize| {
        for o in finished {
            // SAFETY: row o's span columns from j0 of the sums, written by the blocks (the
            // caller's output, or the stage).
            let row = unsafe { std::slice::from_raw_parts_mut(sum_at(o, j0, 0), span) };
            activate_slice(row, activation);
            if staged {
                // SAFETY: (the caller guarantees) row o's span columns from j0 of `out` are
                // this call's to write; AVX-512F (every bf16 kernel's CPU).
                unsafe { write_out(out.add(o * out_stride + j0), row) };
            }
        }
    };
    let mut c_block = [[0f32; BLOCK]; BLOCK];
    if kernel == Kernel::Amx {
        // SAFETY: AMX is usable (the caller checked `is_supported`); the config is a valid
        // palette 1.
        unsafe { asm!("ldtilecfg [{}]", in(reg) &TILE_CONFIG, options(nostack)) };
    }
    for j0 in (0..t).step_by(width) {
        let span = (t - j0).min(width);
        // SAFETY: both kernels' CPUs have AVX-512F; span <= width <= MAX_SPAN; packed holds
        // pair_rows rows of width pairs.
        unsafe {
            match columns {
                Columns::Matrix { cols, stride } => {
                    pack_matrix_span(cols, (stride, weight.in_c), p0 + j0, (span, width), packed)
                }
                Columns::Image(image) => pack_span(image, p0 + j0, (span, width), packed),
            }
        };
        let columns = packed.as_ptr().cast::<u16>();
        if let OutRows::Bf16(p) = out {
            for o in rows.clone() {
                let row = p.wrapping_add(o * out_stride + j0).cast::<i8>();
                for byte in (0..2 * span).step_by(64).chain([2 * span - 1]) {
                    // SAFETY: a prefetch has no effect on memory (these addresses are the
                    // span's output); SSE (every x86-64 CPU).
                    unsafe { _mm_prefetch::<_MM_HINT_ET0>(row.wrapping_add(byte)) };
                }
            }
        }
        for o0 in (rows.start..rows.end).step_by(BLOCK) {
            let rows_here = (rows.end - o0).min(BLOCK);
            for half in 0..width / BLOCK {
                if half * BLOCK >= span {
                    break;
                }
                let cols_here = (span - half * BLOCK).min(BLOCK);
                // SAFETY: A reads rows o0..o0 + 32 < rows_pad and k < 2 * pair_rows <= k_pad of
                // the packed weights; B reads pair_rows rows of 4 * width bytes of `packed`,
                // columns half * 32.. + 32; the kernel is supported (and AMX configured above).
                let (a, b) = unsafe {
                    (
                        weight.data.as_ptr().add(o0 * k_pad),
                        columns.add(half * BLOCK * 2),
                    )
                };
                match kernel {
                    Kernel::Amx => {
                        // SAFETY: as above; C goes to the 32 x 32 local block.
                        unsafe { block_32x32_amx((a, k_pad), (b, pair_rows, width), &mut c_block) };
                        for (r, c_row) in c_block.iter().take(rows_here).enumerate() {
                            // SAFETY: row o0 + r of the sums is writable for the cols_here
                            // columns (the caller's output, or the stage's block of rows).
                            let dst = unsafe {
                                std::slice::from_raw_parts_mut(
                                    sum_at(o0 + r, j0, half * BLOCK).cast::<MaybeUninit<f32>>(),
                                    cols_here,
                                )
                            };
                            for (d, c) in dst.iter_mut().zip(c_row) {
                                d.write(c + bias[o0 + r]);
                            }
                        }
                    }
                    // SAFETY: as above; `bias` holds rows.end >= o0 + rows_here values; the
                    // sums' rows_here rows of cols_here floats from row o0, column half * 32
                    // of the span are this call's (the caller's output, or the stage).
                    Kernel::Avx512 => unsafe {
                        block_avx512(
                            (a, k_pad),
                            (b, pair_rows, width),
                            (rows_here, cols_here),
                            &bias[o0..o0 + rows_here],
                            (sum_at(o0, j0, half * BLOCK), sums_stride),
                        )
                    },
                }
            }
        }
        if staged || activation != Activation::Linear {
            finish(rows.clone(), j0, span);
        }
    }
    if kernel == Kernel::Amx {
        // SAFETY: releases the tile state configured above.
        unsafe { asm!("tilerelease", options(nostack)) };
    }
}

/// Rounds columns `j0..j0 + span` of `cols` to bf16 pairs: pair `packed[(k / 2) * width + j]`
/// holds `cols[k][j0 + j]` (in its low half for even `k`), zeros past `depth` and `span`, a row
/// of pairs at a time ([`round_pairs`]).
///
/// # Safety
/// The CPU must support AVX-512F; `packed` holds `width` pairs for each pair of k rows it packs
/// (a multiple of `width`, at least `depth.div_ceil(2)` rows of them), `span <= width`
/// (slicing checks `cols`); `stride` floats from one row of `cols` to the next.
#[target_feature(enable = "avx512f")]
unsafe fn pack_matrix_span(
    cols: Values,
    (stride, depth): (usize, usize),
    j0: usize,
    (span, width): (usize, usize),
    packed: &mut [u32],
) {
    for (pair, dst) in packed.chunks_exact_mut(width).enumerate() {
        let k = 2 * pair;
        let row = |k: usize| {
            let row = (k < depth).then(|| cols.get(k * stride + j0..k * stride + j0 + span));
            row.map(|r| r.unwrap_or_else(|| panic!("matrix row {k} is short")))
        };
        let Some(even) = row(k) else {
            dst.fill(0);
            continue;
        };
        // SAFETY: AVX-512F (the caller); `dst` holds width >= span pairs.
        unsafe { pairs_into(even, row(k + 1), &mut dst[..span]) };
        dst[span..].fill(0);
        // The rows' next span, fetched while this one's products run: the rows of a span are
        // short runs far apart (128 to 1024 bytes, a map's plane apart), which the hardware
        // prefetchers followed too late for a bf16 map (a 208 x 208 1x1 layer from one took
        // 0.71 of its time with this on the Zen 4 VM, one from f32 writing a bf16 map 0.86,
        // in spans of 64).
        let next = |k: usize| (k < depth).then(|| k * stride + j0 + width);
        for at in [next(k), next(k + 1)].into_iter().flatten() {
            let (row, bytes) = match cols {
                Values::F32(c) => (c.as_ptr().wrapping_add(at).cast::<i8>(), 4 * width),
                Values::Bf16(c) => (c.as_ptr().wrapping_add(at).cast::<i8>(), 2 * width),
            };
            for byte in (0..bytes).step_by(64).chain([bytes - 1]) {
                // (A prefetch has no effect on memory, at any address.)
                _mm_prefetch::<_MM_HINT_T0>(row.wrapping_add(byte));
            }
        }
    }
}

/// `c = a · b` for one 32 x 32 block: `a` is 32 rows of `2 * pair_rows` bf16 (at a stride of
/// `k_pad`), `b` `pair_rows` rows of 32 bf16 pairs at a stride of `2 * width` u16; `pair_rows`
/// a multiple of 16 (AMX's tiles).
///
/// # Safety
/// AMX must be configured with [`TILE_CONFIG`]; `a` and `b` must be readable as described.
#[inline]
unsafe fn block_32x32_amx(
    (a, k_pad): (*const u16, usize),
    (b, pair_rows, width): (*const u16, usize, usize),
    c: &mut [[f32; BLOCK]; BLOCK],
) {
    let a_stride = k_pad * 2; // bytes per weight row
    let b_stride = 4 * width; // bytes per row of pairs
    // SAFETY: (the caller guarantees) every tile load stays inside `a` / `b`; stores go to `c` (32 rows of
    // 128 bytes).
    unsafe {
        asm!(
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            options(nostack)
        );
        for kb in 0..pair_rows / 16 {
            // k elements kb * 32 .. + 32: A columns (bytes kb * 64), B pair rows kb * 16.
            let a0 = a.add(kb * BLOCK);
            let a1 = a0.add(16 * k_pad);
            let b0 = b.add(kb * 16 * 2 * width);
            let b1 = b0.add(32); // 16 pairs further
            asm!(
                "tileloadd tmm4, [{a0} + {sa}]",
                "tileloadd tmm5, [{a1} + {sa}]",
                "tileloadd tmm6, [{b0} + {sb}]",
                "tileloadd tmm7, [{b1} + {sb}]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tdpbf16ps tmm1, tmm4, tmm7",
                "tdpbf16ps tmm2, tmm5, tmm6",
                "tdpbf16ps tmm3, tmm5, tmm7",
                a0 = in(reg) a0,
                a1 = in(reg) a1,
                b0 = in(reg) b0,
                b1 = in(reg) b1,
                sa = in(reg) a_stride,
                sb = in(reg) b_stride,
                options(nostack)
            );
        }
        let c0 = c.as_mut_ptr().cast::<f32>();
        asm!(
            "tilestored [{c00} + {sc}], tmm0",
            "tilestored [{c01} + {sc}], tmm1",
            "tilestored [{c10} + {sc}], tmm2",
            "tilestored [{c11} + {sc}], tmm3",
            c00 = in(reg) c0,
            c01 = in(reg) c0.add(16),
            c10 = in(reg) c0.add(16 * BLOCK),
            c11 = in(reg) c0.add(16 * BLOCK + 16),
            sc = in(reg) BLOCK * 4,
            options(nostack)
        );
    }
}

/// [`block_32x32_amx`]'s product on AVX-512 BF16 (any `pair_rows`), with the bias added and
/// stored straight to `out`: 8 rows x 2 vectors of 16 columns at a time, 16 rows x 1 vector
/// where at most 16 columns are wanted (the end of a tile), 4 rows x 2 vectors where at most 4
/// rows are (a projection to a few channels).
///
/// # Safety
/// As [`block_rows_avx512`]'s.
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn block_avx512(
    a: (*const u16, usize),
    b: (*const u16, usize, usize),
    (rows_here, cols_here): (usize, usize),
    bias: &[f32],
    out: (*mut f32, usize),
) {
    // SAFETY: (the caller guarantees) the operands.
    unsafe {
        if rows_here <= 4 {
            block_rows_avx512::<4, 2>(a, b, (rows_here, cols_here), bias, out);
        } else if cols_here > 16 {
            block_rows_avx512::<8, 2>(a, b, (rows_here, cols_here), bias, out);
        } else {
            block_rows_avx512::<16, 1>(a, b, (rows_here, cols_here), bias, out);
        }
    }
}

/// [`block_avx512`] in register blocks of `R` rows x `V` vectors (`R * V` accumulators): each
/// takes `vdpbf16ps` of each weight pair, broadcast, with the `V` vectors of column pairs of
/// that pair row (the sums of each pair row in k order); then `bias[r] + sum` goes to `out[r *
/// out_stride + j]` for `r < rows_here`, `j < cols_here`.
///
/// # Safety
/// The CPU must support AVX-512F and AVX-512 BF16; rows of `a` hold `2 * pair_rows` readable
/// bf16 at a stride of `k_pad` (rows up to `rows_here` rounded up to `R`), each of the
/// `pair_rows` rows of `b` (at a stride of `2 * width` u16) `16 * V` readable pairs;
/// `rows_here <= 32`, `cols_here <= 16 * V`, `bias.len() >= rows_here`, and `out` writable at
/// those rows and columns.
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn block_rows_avx512<const R: usize, const V: usize>(
    (a, k_pad): (*const u16, usize),
    (b, pair_rows, width): (*const u16, usize, usize),
    (rows_here, cols_here): (usize, usize),
    bias: &[f32],
    (out, out_stride): (*mut f32, usize),
) {
    let bh = |v: __m512i| -> __m512bh {
        // SAFETY: both are 64 bytes of plain lanes.
        unsafe { std::mem::transmute::<__m512i, __m512bh>(v) }
    };
    let masks: [__mmask16; V] = std::array::from_fn(|v| {
        let lanes = cols_here.saturating_sub(16 * v).min(16);
        (1u32 << lanes).wrapping_sub(1) as u16
    });
    for r0 in (0..rows_here).step_by(R) {
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        // SAFETY: (the caller guarantees) pair row p of `b` holds 16 * V readable pairs, and
        // rows r0.. + R of `a` hold 2 * pair_rows readable bf16.
        unsafe {
            let a = a.add(r0 * k_pad);
            for p in 0..pair_rows {
                let b_row = b.add(p * 2 * width);
                let cols: [__m512bh; V] =
                    std::array::from_fn(|v| bh(_mm512_loadu_si512(b_row.add(32 * v).cast())));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let w = a.add(r * k_pad + 2 * p).cast::<i32>().read_unaligned();
                    let w = bh(_mm512_set1_epi32(w));
                    for (acc, cols) in acc.iter_mut().zip(cols) {
                        *acc = _mm512_dpbf16_ps(*acc, cols, w);
                    }
                }
            }
        }
        for (r, acc) in acc.iter().enumerate().take(rows_here - r0) {
            let bias = _mm512_set1_ps(bias[r0 + r]);
            for (v, (sum, mask)) in acc.iter().zip(masks).enumerate() {
                if mask == 0 {
                    break;
                }
                // SAFETY: (the caller guarantees) row r0 + r of `out` holds cols_here writable
                // floats, more than 16 * v of them here; the mask keeps the store to them.
                unsafe {
                    let dst = out.add((r0 + r) * out_stride + 16 * v);
                    _mm512_mask_storeu_ps(dst, mask, _mm512_add_ps(*sum, bias));
                }
            }
        }
    }
}

/// `m[r][0..16 G] = Σ_p u[r][p] · v[p][0..16 G]` for `r < 6`, in bf16 pairs: `u` 6 rows of
/// `depth` pairs (one weight pair per two channels), `v` `depth` rows of pairs at a stride of
/// `v_rs`, `m` 6 rows of f32 at a stride of `m_rs`; each sum over the pairs in order.
///
/// # Safety
/// The CPU supports AVX-512F and AVX-512 BF16; `u` holds `6 depth` pairs, `v` `(depth - 1) v_rs
/// + 16 G`, `m` `5 m_rs + 16 G` writable floats.
#[target_feature(enable = "avx512f,avx512bf16")]
pub(crate) unsafe fn product_block_bf16<const G: usize>(
    depth: usize,
    u: *const u32,
    v: *const u32,
    v_rs: usize,
    m: *mut f32,
    m_rs: usize,
) {
    let bh = |v: __m512i| -> __m512bh {
        // SAFETY: both are 64 bytes of plain lanes.
        unsafe { std::mem::transmute::<__m512i, __m512bh>(v) }
    };
    let mut acc = [[_mm512_setzero_ps(); G]; 6];
    for p in 0..depth {
        // SAFETY: pair row p < depth of each operand, in bounds by the function's contract.
        unsafe {
            let row = v.add(p * v_rs);
            let x: [__m512bh; G] =
                std::array::from_fn(|j| bh(_mm512_loadu_si512(row.add(16 * j).cast())));
            for (r, acc) in acc.iter_mut().enumerate() {
                let w = bh(_mm512_set1_epi32(u.add(r * depth + p).read() as i32));
                for (a, x) in acc.iter_mut().zip(x) {
                    *a = _mm512_dpbf16_ps(*a, x, w);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// bf16 rounded back to f32.
    fn round(x: f32) -> f32 {
        f32::from_bits(u32::from(bf16(x)) << 16)
    }

    /// Each kernel this CPU runs (from the packed image, and from the f32 matrix for 1x1
    /// convolutions with stride 1 and no padding) against a direct convolution of the same bf16-rounded operands (sums in f64), on geometries that
    /// are not multiples of the blocks (rows, channel pairs, odd channel counts, spans across
    /// output rows, strides 1-3, padding, a 1-wide map), a range of rows and of positions, and
    /// against each other.
    #[test]
    fn bf16_gemm_equals_the_bf16_convolution() {
        let kernels: Vec<Kernel> = Kernel::ALL
            .into_iter()
            .filter(|k| k.is_supported())
            .collect();
        assert_eq!(kernel(), kernels.first().copied());
        for (in_c, h, w, out_c, k, stride, pad, (p0, t)) in [
            (7, 1, 3, 5, 1, 1, 0, (0, 3)),
            (75, 10, 13, 40, 1, 1, 0, (5, 100)),
            (64, 8, 8, 64, 1, 1, 0, (0, 64)),
            (1, 1, 20, 33, 1, 1, 0, (2, 17)),
            (96, 11, 13, 9, 1, 1, 0, (0, 129)),
            (136, 5, 9, 4, 1, 1, 0, (3, 40)),
            (5, 9, 11, 12, 3, 1, 1, (0, 99)),
            (32, 13, 13, 40, 3, 1, 1, (20, 130)),
            (9, 17, 16, 17, 3, 2, 1, (1, 70)),
            (3, 12, 11, 6, 5, 3, 2, (0, 16)),
            (4, 7, 1, 3, 3, 1, 1, (0, 7)),
            (16, 9, 9, 8, 1, 2, 0, (0, 25)),
        ] {
            let g = ConvGeometry::new(in_c, h, w, out_c, k, [stride, stride], pad)
                .unwrap_or_else(|| unreachable!());
            let n = g.out_h * g.out_w;
            assert!(p0 + t <= n);
            let x = crate::darknet::random::uniform_f32(1, in_c * h * w);
            let wt = crate::darknet::random::uniform_f32(2, out_c * in_c * k * k);
            let bias: Vec<f32> = (0..out_c).map(|o| o as f32 * 0.01).collect();
            let weight = PackedBf16::new(&wt, out_c, in_c, k).unwrap_or_else(|| unreachable!());
            let image = PackedImage::new(&x, &g).unwrap_or_else(|| unreachable!());
            assert!(weight.fits(&image.g));
            let exact = |o: usize, p: usize| -> f64 {
                let (oy, ox) = (p / g.out_w, p % g.out_w);
                let mut sum = f64::from(bias[o]);
                for c in 0..in_c {
                    for ky in 0..k {
                        for kx in 0..k {
                            let iy = (oy * stride + ky).checked_sub(pad).filter(|&y| y < h);
                            let ix = (ox * stride + kx).checked_sub(pad).filter(|&x| x < w);
                            if let (Some(iy), Some(ix)) = (iy, ix) {
                                sum += f64::from(round(wt[((o * in_c + c) * k + ky) * k + kx]))
                                    * f64::from(round(x[(c * h + iy) * w + ix]));
                            }
                        }
                    }
                }
                sum
            };
            let mut results = Vec::new();
            let widths = [2 * BLOCK, 4 * BLOCK, MAX_SPAN];
            for (kernel, width) in kernels.iter().flat_map(|&k| widths.map(|w| (k, w))) {
                let matrix = (k == 1 && stride == 1 && pad == 0).then_some(Columns::Matrix {
                    cols: Values::F32(&x),
                    stride: h * w,
                });
                for columns in [Some(Columns::Image(&image)), matrix].into_iter().flatten() {
                    let mut out = vec![f32::NAN; out_c * t];
                    // Stale values in the scratch must not leak into the products.
                    let mut scratch = (vec![0x3f80_3f80; 7], vec![1.0; 3]);
                    // Rows 1.. of `columns`' products into `target` (out_c rows of t).
                    let mut gemm = |columns, activation, target| {
                        // SAFETY: the kernel is supported; sizes as documented.
                        unsafe {
                            gemm_bf16_on(
                                (kernel, width),
                                &weight,
                                1..out_c,
                                (columns, p0, t),
                                (&bias, activation),
                                (target, t),
                                &mut scratch,
                            )
                        }
                    };
                    gemm(columns, Activation::Linear, OutRows::F32(out.as_mut_ptr()));
                    // The same columns from a bf16 map of the rounded image, and the sums
                    // written as a bf16 map (after a leaky activation): bit for bit the f32
                    // run's, rounded.
                    let bits: Vec<u16> = x.iter().map(|&v| bf16(v)).collect();
                    let image_bits = PackedImage::from_values(Values::Bf16(&bits), &g)
                        .unwrap_or_else(|| unreachable!());
                    let from_bits = match columns {
                        Columns::Matrix { stride, .. } => Columns::Matrix {
                            cols: Values::Bf16(&bits),
                            stride,
                        },
                        Columns::Image(_) => Columns::Image(&image_bits),
                    };
                    let mut leaky = vec![f32::NAN; out_c * t];
                    let mut leaky_bf16 = vec![0xffffu16; out_c * t];
                    gemm(columns, Activation::Leaky, OutRows::F32(leaky.as_mut_ptr()));
                    let bf16_out = OutRows::Bf16(leaky_bf16.as_mut_ptr());
                    gemm(from_bits, Activation::Leaky, bf16_out);
                    image_bits.give_back();
                    for (i, (f, b)) in leaky.iter().zip(&leaky_bf16).enumerate().skip(t) {
                        assert_eq!(bf16(*f), *b, "bf16 map of {g:?} at {i}");
                    }
                    assert!(
                        leaky_bf16[..t].iter().all(|&b| b == 0xffff),
                        "row 0 written"
                    );
                    let from = match columns {
                        Columns::Matrix { .. } => "matrix",
                        Columns::Image(_) => "image",
                    };
                    let case = format!("{kernel:?} in spans of {width} from the {from} {g:?}");
                    for o in 0..out_c {
                        for j in 0..t {
                            let got = out[o * t + j];
                            if o == 0 {
                                assert!(got.is_nan(), "row 0 is outside the range: {case}");
                                continue;
                            }
                            let exact = exact(o, p0 + j);
                            assert!(
                                (f64::from(got) - exact).abs() < 1e-4 * exact.abs().max(1.0),
                                "{case}: out[{o}][{j}] = {got}, expected {exact}"
                            );
                        }
                    }
                    results.push(out);
                }
            }
            image.give_back();
            for pair in results.windows(2) {
                let worst = pair[0]
                    .iter()
                    .zip(&pair[1])
                    .skip(t)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0f32, f32::max);
                assert!(worst < 1e-4, "kernels disagree on {g:?}: {worst}");
            }
        }
    }

    /// The Winograd product blocks of 16, 32 and 64 columns give the same sums, bit for bit
    /// (the same pairs in the same order), each within f32 summation error of the exact sum of
    /// the bf16 products (which f32 holds exactly).
    #[test]
    fn winograd_product_blocks_sum_the_bf16_products() {
        if kernel() != Some(Kernel::Avx512) && !Kernel::Avx512.is_supported() {
            return;
        }
        let depth = 37;
        let (v_rs, m_rs) = (64 + 16, 64 + 3);
        let bits = |seed: u64, n: usize| -> Vec<u32> {
            crate::darknet::random::uniform_f32(seed, 2 * n)
                .chunks_exact(2)
                .map(|p| u32::from(bf16(p[0] - 0.5)) | u32::from(bf16(p[1] - 0.5)) << 16)
                .collect()
        };
        let (u, v) = (bits(1, 6 * depth), bits(2, depth * v_rs));
        let half = |p: u32, hi: bool| {
            f64::from(f32::from_bits(if hi { p & 0xffff_0000 } else { p << 16 }))
        };
        let run = |block: unsafe fn(usize, *const u32, *const u32, usize, *mut f32, usize),
                   width: usize| {
            let mut m = vec![f32::NAN; 6 * m_rs];
            for l in (0..64).step_by(width) {
                // SAFETY: AVX-512 BF16 checked; u holds 6 depth pairs, v depth rows of v_rs >=
                // l + width, m 6 rows of m_rs >= l + width.
                unsafe {
                    block(
                        depth,
                        u.as_ptr(),
                        v.as_ptr().add(l),
                        v_rs,
                        m.as_mut_ptr().add(l),
                        m_rs,
                    )
                };
            }
            // As bits: the NaNs past 64 columns must stay (nothing written there), equal.
            m.iter().map(|x| x.to_bits()).collect::<Vec<u32>>()
        };
        let m4 = run(product_block_bf16::<4>, 64);
        assert_eq!(m4, run(product_block_bf16::<2>, 32));
        assert_eq!(m4, run(product_block_bf16::<1>, 16));
        assert!(
            m4.chunks_exact(m_rs)
                .all(|row| row[64..].iter().all(|&b| f32::from_bits(b).is_nan()))
        );
        let m4: Vec<f32> = m4.into_iter().map(f32::from_bits).collect();
        for r in 0..6 {
            for j in 0..64 {
                let (mut exact, mut mag) = (0f64, 0f64);
                for p in 0..depth {
                    for hi in [false, true] {
                        let t = half(u[r * depth + p], hi) * half(v[p * v_rs + j], hi);
                        exact += t;
                        mag += t.abs();
                    }
                }
                let got = f64::from(m4[r * m_rs + j]);
                assert!(
                    (got - exact).abs() <= 2.0 * depth as f64 * f64::from(f32::EPSILON) * mag,
                    "m[{r}][{j}] = {got}, exact {exact}"
                );
            }
        }
    }

    /// Every pair of a packed image (its planes, padding, phases and slack) is the scalar
    /// [`bf16`] rounding of the input value it stands for, or zero; also in a buffer that held
    /// other values before (from a pool).
    #[test]
    fn image_packing_matches_the_scalar_rounding() {
        if !is_x86_feature_detected!("avx512f") {
            return;
        }
        let pool = std::sync::Arc::new(crate::nn::buffers::BufferPool::new());
        for (in_c, h, w, k, stride, pad) in [
            (5, 6, 37, 3, 1, 1),
            (3, 7, 40, 3, 2, 1),
            (4, 5, 9, 5, 3, 2),
            (2, 4, 20, 1, 1, 0),
            (1, 3, 1, 3, 2, 1),
        ] {
            let g = ConvGeometry::new(in_c, h, w, 8, k, [stride, stride], pad)
                .unwrap_or_else(|| unreachable!());
            let mut x = crate::darknet::random::uniform_f32(3, in_c * h * w);
            // Ties, signs, zeros and extremes among the random values.
            let special = [1.0 + 1.0 / 256.0, -2.5, 0.0, -0.0, f32::MAX, 1e-40, -1e-40];
            for (v, s) in x.iter_mut().step_by(5).zip(special) {
                *v = s;
            }
            let image = pool.install(|| {
                // A stale buffer for the image to reuse.
                crate::nn::buffers::give_back(vec![f32::from_bits(0xdead_beef); 1 << 17]);
                PackedImage::new(&x, &g).unwrap_or_else(|| unreachable!())
            });
            let (padded_h, padded_w) = (h + 2 * pad, w + 2 * pad);
            let phase_len = padded_w.div_ceil(stride);
            let pairs = image.pairs();
            let planes = in_c.div_ceil(2) * padded_h * stride * phase_len;
            assert_eq!(pairs.len(), planes);
            for (i, &pair) in pairs.iter().enumerate() {
                let value = |c: usize| -> u32 {
                    let (cp, rest) = (
                        i / (planes / in_c.div_ceil(2)),
                        i % (planes / in_c.div_ceil(2)),
                    );
                    let (y, in_row) = (rest / (stride * phase_len), rest % (stride * phase_len));
                    let (phase, q) = (in_row / phase_len, in_row % phase_len);
                    let (iy, ix) = (y.checked_sub(pad), (q * stride + phase).checked_sub(pad));
                    match (i < planes, 2 * cp + c < in_c, iy, ix) {
                        (true, true, Some(iy), Some(ix)) if iy < h && ix < w => {
                            u32::from(bf16(x[((2 * cp + c) * h + iy) * w + ix]))
                        }
                        _ => 0,
                    }
                };
                assert_eq!(pair, value(0) | value(1) << 16, "pair {i} of {g:?}");
            }
            // Every reduction row's tap offset points at its tap's value of position (0, 0).
            for (r, &at) in image.tap_offsets.iter().enumerate() {
                let (tap, cp) = (r / in_c.div_ceil(2), r % in_c.div_ceil(2));
                let (ky, kx) = (tap / k, tap % k);
                let (iy, ix) = (ky.checked_sub(pad), kx.checked_sub(pad));
                let expected = match (iy, ix) {
                    (Some(iy), Some(ix)) if iy < h && ix < w => {
                        u32::from(bf16(x[((2 * cp) * h + iy) * w + ix]))
                    }
                    _ => 0,
                };
                assert_eq!(pairs[at] & 0xffff, expected, "tap {tap} pair {cp} of {g:?}");
            }
            image.give_back();
        }
    }

    /// The matrix packing rounds every lane as the scalar [`bf16`] does, pairs and zeros where
    /// documented (odd depths, spans that are not a multiple of 16, stale scratch).
    #[test]
    fn packing_matches_the_scalar_rounding() {
        if !is_x86_feature_detected!("avx512f") {
            return;
        }
        let (depth, stride) = (5, 300);
        let mut cols = crate::darknet::random::uniform_f32(3, depth * stride);
        // Ties, signs, zeros and extremes among the random values.
        cols[..6].copy_from_slice(&[1.0 + 1.0 / 256.0, -2.5, 0.0, -0.0, f32::MAX, 1e-40]);
        let cases = [(64, 0, 64), (64, 3, 17), (64, 64, 26), (64, 10, 1)];
        let wide = [
            (MAX_SPAN, 0, MAX_SPAN),
            (MAX_SPAN, 3, 200),
            (4 * BLOCK, 40, 97),
        ];
        for (width, j0, span) in cases.into_iter().chain(wide) {
            let k_pad = 32;
            let mut packed = vec![0xabcd_abcd_u32; k_pad / 2 * width];
            // SAFETY: AVX-512F checked; packed holds k_pad / 2 rows of width, span <= width.
            unsafe {
                let cols = Values::F32(&cols);
                pack_matrix_span(cols, (stride, depth), j0, (span, width), &mut packed)
            };
            for k in 0..k_pad {
                for j in 0..width {
                    let expected = if k < depth && j < span {
                        bf16(cols[k * stride + j0 + j])
                    } else {
                        0
                    };
                    assert_eq!(
                        (packed[(k / 2) * width + j] >> (16 * (k % 2))) as u16,
                        expected,
                        "k {k} j {j} (j0 {j0}, span {span} of {width})"
                    );
                }
            }
        }
    }

    #[test]
    fn bf16_rounds_to_nearest_even() {
        assert_eq!(bf16(1.0), 0x3f80);
        // 1 + 2^-8 is halfway between two bf16 values: ties go to the even one (1.0).
        assert_eq!(bf16(1.0 + 1.0 / 256.0), 0x3f80);
        assert_eq!(bf16(1.0 + 3.0 / 256.0), 0x3f82);
        assert_eq!(bf16(-2.5), 0xc020);
    }
}

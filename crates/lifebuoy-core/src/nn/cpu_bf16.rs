//! Reduced-precision convolution GEMM: bf16 weights and inputs, f32 accumulation, on Intel
//! AMX or on AVX-512 BF16.
//!
//! The opt-in [`crate::Precision::Bf16`] mode. Each conv block keeps a copy of its weights
//! rounded to bf16 ([`PackedBf16`], padded to the 32 x 32 blocks of the kernels); during a
//! forward pass every span of 64 im2col columns is rounded to bf16 in the pair-interleaved
//! ("VNNI") layout that both instruction sets read, and each 32 output channels x 32 positions
//! block is accumulated in f32, by `tdpbf16ps` in four AMX tile registers or by `vdpbf16ps` in
//! sixteen AVX-512 registers (eight channels x two vectors at a time). bf16 keeps f32's
//! exponent but only 8 bits of mantissa, so each product carries a relative error up to about
//! 2^-8; the sums stay f32. The accuracy on real models is measured in the README (and asserted
//! by `tests/darknet_reference.rs`).
//!
//! [`kernel`] picks, once per process, AMX where the CPU has it (AMX-TILE, AMX-BF16: Sapphire
//! Rapids and later) and the kernel consents (Linux `arch_prctl(ARCH_REQ_XCOMP_PERM)`), else
//! AVX-512 BF16 (Cooper Lake, Zen 4 and later), else none. Tile instructions are written as
//! inline assembly, as Rust's AMX intrinsics are not stable.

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
/// Positions packed per pass over the weights: two blocks of 32.
const SPAN: usize = 2 * BLOCK;

/// f32 to bf16, rounding to nearest even (darknet weights and activations are finite).
#[inline(always)]
fn bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    (bits.wrapping_add(0x7fff + ((bits >> 16) & 1)) >> 16) as u16
}

/// A conv block's `[out_c, depth]` weights rounded to bf16, the reduction padded to a multiple
/// of 32 and the rows to a multiple of 32 plus 32, with zeros.
#[derive(Debug, Clone)]
pub struct PackedBf16 {
    rows: usize,
    depth: usize,
    k_pad: usize,
    data: Vec<u16>,
}

impl PackedBf16 {
    /// Packs `weight` (`rows x depth`, row-major). `None` when the sizes disagree.
    pub fn new(weight: &[f32], rows: usize, depth: usize) -> Option<Self> {
        if weight.len() != rows.checked_mul(depth)? || depth == 0 {
            return None;
        }
        let k_pad = depth.div_ceil(BLOCK) * BLOCK;
        // One block of slack: a 32-row block may start at any row of a job's range.
        let rows_pad = rows.div_ceil(BLOCK) * BLOCK + BLOCK;
        let mut data = vec![0u16; rows_pad * k_pad];
        for (dst, src) in data.chunks_exact_mut(k_pad).zip(weight.chunks_exact(depth)) {
            for (d, s) in dst.iter_mut().zip(src) {
                *d = bf16(*s);
            }
        }
        Some(Self {
            rows,
            depth,
            k_pad,
            data,
        })
    }

    /// Output channels.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Reduction length (`in_c * k * k`).
    pub fn depth(&self) -> usize {
        self.depth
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

/// Per-thread buffer of [`gemm_bf16`]: the current span of columns in VNNI layout.
pub type Bf16Scratch = Vec<u16>;

/// `out[o * out_stride + j] = bias[o] + sum_k weight[o, k] * cols[k * cols_stride + j]` for
/// `o` in `rows`, `j` in `0..t`, with bf16 products and f32 sums, on [`kernel`]'s instructions.
///
/// # Safety
/// [`available`] must have returned true. `cols` holds `weight.depth()` rows of at least `t`
/// floats at stride `cols_stride`; `rows.end <= weight.rows() <= bias.len()`; `out` points to
/// memory this call may write at `o * out_stride + j` for those `o` and `j`.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_bf16(
    weight: &PackedBf16,
    rows: std::ops::Range<usize>,
    cols: &[f32],
    cols_stride: usize,
    t: usize,
    bias: &[f32],
    out: *mut f32,
    out_stride: usize,
    packed: &mut Bf16Scratch,
) {
    let Some(kernel) = kernel() else {
        return;
    };
    // SAFETY: (the caller guarantees) the operands; `kernel` is supported here.
    unsafe {
        gemm_bf16_on(
            kernel,
            weight,
            rows,
            (cols, cols_stride, t),
            bias,
            (out, out_stride),
            packed,
        )
    }
}

/// [`gemm_bf16`] on the given kernel.
///
/// # Safety
/// `kernel.is_supported()`; the operands as [`gemm_bf16`]'s.
unsafe fn gemm_bf16_on(
    kernel: Kernel,
    weight: &PackedBf16,
    rows: std::ops::Range<usize>,
    (cols, cols_stride, t): (&[f32], usize, usize),
    bias: &[f32],
    (out, out_stride): (*mut f32, usize),
    packed: &mut Bf16Scratch,
) {
    let (depth, k_pad) = (weight.depth, weight.k_pad);
    // Pairs of k rows, each SPAN columns of (k, k + 1) bf16 pairs: 4 * SPAN bytes per row.
    // AMX reads whole 32-deep tiles; AVX-512 only the pairs that hold k < depth (a 1x1
    // convolution from 8 channels: 4 pair rows, not 16).
    let pair_rows = match kernel {
        Kernel::Amx => k_pad / 2,
        Kernel::Avx512 => depth.div_ceil(2),
    };
    // Grown, never cleared: `pack_span` writes every value the block kernels read.
    if packed.len() < pair_rows * 2 * SPAN {
        packed.resize(pair_rows * 2 * SPAN, 0);
    }
    let packed = &mut packed[..pair_rows * 2 * SPAN];
    let mut c_block = [[0f32; BLOCK]; BLOCK];
    if kernel == Kernel::Amx {
        // SAFETY: AMX is usable (the caller checked `is_supported`); the config is a valid
        // palette 1.
        unsafe { asm!("ldtilecfg [{}]", in(reg) &TILE_CONFIG, options(nostack)) };
    }
    for j0 in (0..t).step_by(SPAN) {
        let span = (t - j0).min(SPAN);
        // SAFETY: both kernels' CPUs have AVX-512F.
        unsafe { pack_span(cols, cols_stride, depth, j0, span, packed) };
        for o0 in (rows.start..rows.end).step_by(BLOCK) {
            for half in 0..SPAN / BLOCK {
                if half * BLOCK >= span {
                    break;
                }
                let rows_here = (rows.end - o0).min(BLOCK);
                let cols_here = (span - half * BLOCK).min(BLOCK);
                // SAFETY: A reads rows o0..o0 + 32 < rows_pad and k < 2 * pair_rows <= k_pad of
                // the packed weights; B reads pair_rows rows of 4 * SPAN bytes of `packed`,
                // columns half * 32.. + 32; the kernel is supported (and AMX configured above).
                let (a, b) = unsafe {
                    (
                        weight.data.as_ptr().add(o0 * k_pad),
                        packed.as_ptr().add(half * BLOCK * 2),
                    )
                };
                // Rows o0.. and columns j0 + half * 32.. of `out`.
                // SAFETY: (the caller guarantees) in bounds for the rows and columns written.
                let out = unsafe { out.add(o0 * out_stride + j0 + half * BLOCK) };
                match kernel {
                    Kernel::Amx => {
                        // SAFETY: as above; C goes to the 32 x 32 local block.
                        unsafe { block_32x32_amx(a, k_pad, b, pair_rows, &mut c_block) };
                        for (r, c_row) in c_block.iter().take(rows_here).enumerate() {
                            // SAFETY: (the caller guarantees) row o0 + r of `out` is writable
                            // for the cols_here columns.
                            let dst = unsafe {
                                std::slice::from_raw_parts_mut(
                                    out.add(r * out_stride).cast::<MaybeUninit<f32>>(),
                                    cols_here,
                                )
                            };
                            for (d, c) in dst.iter_mut().zip(c_row) {
                                d.write(c + bias[o0 + r]);
                            }
                        }
                    }
                    // SAFETY: as above; `bias` holds rows.end >= o0 + rows_here values; the
                    // caller owns rows_here rows of cols_here floats from `out`.
                    Kernel::Avx512 => unsafe {
                        block_avx512(
                            (a, k_pad),
                            (b, pair_rows),
                            (rows_here, cols_here),
                            &bias[o0..o0 + rows_here],
                            (out, out_stride),
                        )
                    },
                }
            }
        }
    }
    if kernel == Kernel::Amx {
        // SAFETY: releases the tile state configured above.
        unsafe { asm!("tilerelease", options(nostack)) };
    }
}

/// Rounds columns `j0..j0 + span` of `cols` to bf16 pairs: `packed[(k / 2) * 2 * SPAN + 2 * j
/// + k % 2] = cols[k][j0 + j]`, zeros past `depth` and `span`; 16 pairs per step, each rounded
/// as [`bf16`] does (to nearest even, on the bits).
///
/// # Safety
/// The CPU must support AVX-512F; `packed` holds `SPAN` pairs for each pair of k rows it packs
/// (a multiple of `2 * SPAN` u16, at least `depth.div_ceil(2)` pairs of rows), `span <= SPAN`
/// (slicing checks `cols`).
#[target_feature(enable = "avx512f")]
unsafe fn pack_span(
    cols: &[f32],
    stride: usize,
    depth: usize,
    j0: usize,
    span: usize,
    packed: &mut [u16],
) {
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
    let written = span.div_ceil(16) * 16;
    for (pair, dst) in packed.chunks_exact_mut(2 * SPAN).enumerate() {
        let k = 2 * pair;
        let row = |k: usize| (k < depth).then(|| &cols[k * stride + j0..k * stride + j0 + span]);
        let Some(even) = row(k) else {
            dst.fill(0);
            continue;
        };
        let odd = row(k + 1);
        for j in (0..span).step_by(16) {
            let lanes = (span - j).min(16);
            let mask: __mmask16 = (1u32 << lanes).wrapping_sub(1) as u16;
            // SAFETY: the masked loads read lanes j..j + lanes of rows of `span` floats
            // (masked-off lanes are not accessed); the store writes 16 pairs at 2 * j <= 2 *
            // (SPAN - 16) of the 2 * SPAN u16 of `dst`.
            unsafe {
                let e = _mm512_maskz_loadu_epi32(mask, even.as_ptr().add(j).cast());
                let o = match odd {
                    Some(odd) => _mm512_maskz_loadu_epi32(mask, odd.as_ptr().add(j).cast()),
                    None => _mm512_setzero_si512(),
                };
                // Zeroed lanes round to 0 in both halves.
                let pairs = _mm512_or_si512(
                    _mm512_srli_epi32(round(e), 16),
                    _mm512_and_si512(round(o), high),
                );
                _mm512_storeu_si512(dst.as_mut_ptr().add(2 * j).cast(), pairs);
            }
        }
        dst[2 * written..].fill(0);
    }
}

/// `c = a · b` for one 32 x 32 block: `a` is 32 rows of `2 * pair_rows` bf16 (at a stride of
/// `k_pad`), `b` `pair_rows` rows of 32 bf16 pairs at a stride of `2 * SPAN` u16; `pair_rows`
/// a multiple of 16 (AMX's tiles).
///
/// # Safety
/// AMX must be configured with [`TILE_CONFIG`]; `a` and `b` must be readable as described.
#[inline]
unsafe fn block_32x32_amx(
    a: *const u16,
    k_pad: usize,
    b: *const u16,
    pair_rows: usize,
    c: &mut [[f32; BLOCK]; BLOCK],
) {
    let a_stride = k_pad * 2; // bytes per weight row
    let b_stride = 4 * SPAN; // bytes per row of pairs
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
            let b0 = b.add(kb * 16 * 2 * SPAN);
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
    b: (*const u16, usize),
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
/// `pair_rows` rows of `b` (at a stride of `2 * SPAN` u16) `16 * V` readable pairs;
/// `rows_here <= 32`, `cols_here <= 16 * V`, `bias.len() >= rows_here`, and `out` writable at
/// those rows and columns.
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn block_rows_avx512<const R: usize, const V: usize>(
    (a, k_pad): (*const u16, usize),
    (b, pair_rows): (*const u16, usize),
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
                let b_row = b.add(p * 2 * SPAN);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Each kernel this CPU runs against a scalar product of the same bf16-rounded operands
    /// (sums in f64), on sizes that are not multiples of the blocks (rows, depth, columns and
    /// the 16-lane steps of the packing), and against each other.
    #[test]
    fn bf16_gemm_equals_the_bf16_product() {
        let kernels: Vec<Kernel> = Kernel::ALL
            .into_iter()
            .filter(|k| k.is_supported())
            .collect();
        assert_eq!(kernel(), kernels.first().copied());
        let round = |x: f32| f32::from_bits(u32::from(bf16(x)) << 16);
        for (rows, depth, t, stride) in [
            (5, 7, 3, 3),
            (40, 75, 100, 130),
            (64, 64, 64, 64),
            (33, 1, 17, 20),
            (9, 96, 129, 129),
            (4, 136, 40, 45),
        ] {
            let w = crate::darknet::random::uniform_f32(1, rows * depth);
            let cols = crate::darknet::random::uniform_f32(2, depth * stride);
            let bias: Vec<f32> = (0..rows).map(|o| o as f32 * 0.01).collect();
            let packed = PackedBf16::new(&w, rows, depth).unwrap_or_else(|| unreachable!());
            let mut results = Vec::new();
            for &kernel in &kernels {
                let mut out = vec![f32::NAN; rows * t];
                // Stale values in the scratch must not leak into the products.
                let mut scratch = vec![0x3f80; 7];
                // SAFETY: the kernel is supported; sizes as documented.
                unsafe {
                    gemm_bf16_on(
                        kernel,
                        &packed,
                        1..rows,
                        (&cols, stride, t),
                        &bias,
                        (out.as_mut_ptr(), t),
                        &mut scratch,
                    );
                }
                for o in 0..rows {
                    for j in 0..t {
                        let got = out[o * t + j];
                        if o == 0 {
                            assert!(
                                got.is_nan(),
                                "row 0 is outside the range and stays untouched"
                            );
                            continue;
                        }
                        let exact: f64 = (0..depth)
                            .map(|k| {
                                f64::from(round(w[o * depth + k]))
                                    * f64::from(round(cols[k * stride + j]))
                            })
                            .sum::<f64>()
                            + f64::from(bias[o]);
                        assert!(
                            (f64::from(got) - exact).abs() < 1e-4 * exact.abs().max(1.0),
                            "{kernel:?} {rows}x{depth}x{t}: out[{o}][{j}] = {got}, expected {exact}"
                        );
                    }
                }
                results.push(out);
            }
            for pair in results.windows(2) {
                let worst = pair[0]
                    .iter()
                    .zip(&pair[1])
                    .skip(t)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0f32, f32::max);
                assert!(
                    worst < 1e-4,
                    "AMX against AVX-512 {rows}x{depth}x{t}: {worst}"
                );
            }
        }
    }

    /// The vector packing rounds every lane as the scalar [`bf16`] does, pairs and zeros where
    /// documented (odd depths, spans that are not a multiple of 16, stale scratch).
    #[test]
    fn packing_matches_the_scalar_rounding() {
        if !is_x86_feature_detected!("avx512f") {
            return;
        }
        let (depth, stride) = (5, 90);
        let mut cols = crate::darknet::random::uniform_f32(3, depth * stride);
        // Ties, signs, zeros and extremes among the random values.
        cols[..6].copy_from_slice(&[1.0 + 1.0 / 256.0, -2.5, 0.0, -0.0, f32::MAX, 1e-40]);
        for (j0, span) in [(0, 64), (3, 17), (64, 26), (10, 1)] {
            let k_pad = 32;
            let mut packed = vec![0xabcd_u16; k_pad * SPAN];
            // SAFETY: AVX-512F checked; packed holds k_pad * SPAN, span <= SPAN.
            unsafe { pack_span(&cols, stride, depth, j0, span, &mut packed) };
            for k in 0..k_pad {
                for j in 0..SPAN {
                    let expected = if k < depth && j < span {
                        bf16(cols[k * stride + j0 + j])
                    } else {
                        0
                    };
                    assert_eq!(
                        packed[(k / 2) * 2 * SPAN + 2 * j + k % 2],
                        expected,
                        "k {k} j {j} (j0 {j0}, span {span})"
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

//! Reduced-precision convolution GEMM on Intel AMX: bf16 weights and inputs, f32 accumulation.
//!
//! The opt-in [`crate::Precision::Bf16`] mode. Each conv block keeps a copy of its weights
//! rounded to bf16 ([`PackedBf16`], padded to the 32 x 32 blocks of the kernel); during a
//! forward pass every tile of im2col columns is rounded to bf16 in AMX's pair-interleaved
//! ("VNNI") layout, and `tdpbf16ps` accumulates 32 output channels x 32 positions at a time in
//! four f32 tile registers. bf16 keeps f32's exponent but only 8 bits of mantissa, so each
//! product carries a relative error up to about 2^-8; the sums stay f32. The accuracy on real
//! models is measured in the README (and asserted by `tests/darknet_reference.rs`).
//!
//! AMX needs the CPU (AMX-TILE, AMX-BF16: Sapphire Rapids and later) and the kernel's consent
//! (Linux `arch_prctl(ARCH_REQ_XCOMP_PERM)`); [`available`] checks both once. Tile
//! instructions are written as inline assembly, as Rust's AMX intrinsics are not stable.

use std::arch::asm;
use std::mem::MaybeUninit;
use std::sync::OnceLock;

/// Whether this CPU and OS let the process use AMX bf16 (checked once, permission requested on
/// the first call).
pub fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        // CPUID.(7,0).EDX bit 22 is AMX-BF16, bit 24 AMX-TILE (leaf 7 if the CPU has it).
        use std::arch::x86_64::__cpuid_count;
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
/// `o` in `rows`, `j` in `0..t`, with bf16 products and f32 sums.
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
    let (depth, k_pad) = (weight.depth, weight.k_pad);
    // Pairs of k rows, each SPAN columns of (k, k + 1) bf16 pairs: 4 * SPAN bytes per row.
    packed.clear();
    packed.resize(k_pad * SPAN, 0);
    let mut c_block = [[0f32; BLOCK]; BLOCK];
    // SAFETY: `available()` (caller) means AMX is usable; the config is a valid palette 1.
    unsafe { asm!("ldtilecfg [{}]", in(reg) &TILE_CONFIG, options(nostack)) };
    for j0 in (0..t).step_by(SPAN) {
        let span = (t - j0).min(SPAN);
        // SAFETY: AVX-512F is part of every AMX CPU.
        unsafe { pack_span(cols, cols_stride, depth, j0, span, packed) };
        for o0 in (rows.start..rows.end).step_by(BLOCK) {
            for half in 0..SPAN / BLOCK {
                if half * BLOCK >= span {
                    break;
                }
                // SAFETY: A reads rows o0..o0 + 32 < rows_pad and k < k_pad of the packed
                // weights; B reads k_pad / 2 rows of 4 * SPAN bytes of `packed`, columns
                // half * 32.. + 32; C goes to the 32 x 32 local block.
                unsafe {
                    let a = weight.data.as_ptr().add(o0 * k_pad);
                    let b = packed.as_ptr().add(half * BLOCK * 2);
                    block_32x32(a, k_pad, b, k_pad / 2, &mut c_block);
                }
                let cols_here = (span - half * BLOCK).min(BLOCK);
                for (r, c_row) in c_block.iter().enumerate() {
                    let o = o0 + r;
                    if o >= rows.end {
                        break;
                    }
                    // SAFETY: (the caller guarantees) out[o * out_stride + j] is writable for j < t.
                    let dst = unsafe {
                        std::slice::from_raw_parts_mut(
                            out.add(o * out_stride + j0 + half * BLOCK)
                                .cast::<MaybeUninit<f32>>(),
                            cols_here,
                        )
                    };
                    for (d, c) in dst.iter_mut().zip(c_row) {
                        d.write(c + bias[o]);
                    }
                }
            }
        }
    }
    // SAFETY: releases the tile state configured above.
    unsafe { asm!("tilerelease", options(nostack)) };
}

/// Rounds columns `j0..j0 + span` of `cols` to bf16 pairs: `packed[(k / 2) * 2 * SPAN + 2 * j
/// + k % 2] = cols[k][j0 + j]`, zeros past `depth` and `span`.
#[target_feature(enable = "avx512f")]
unsafe fn pack_span(
    cols: &[f32],
    stride: usize,
    depth: usize,
    j0: usize,
    span: usize,
    packed: &mut [u16],
) {
    for (pair, dst) in packed.chunks_exact_mut(2 * SPAN).enumerate() {
        let k = 2 * pair;
        let row = |k: usize| (k < depth).then(|| &cols[k * stride + j0..k * stride + j0 + span]);
        match (row(k), row(k + 1)) {
            (Some(even), Some(odd)) => {
                for ((d, e), o) in dst.chunks_exact_mut(2).zip(even).zip(odd) {
                    d[0] = bf16(*e);
                    d[1] = bf16(*o);
                }
                dst[2 * span..].fill(0);
            }
            (Some(even), None) => {
                for (d, e) in dst.chunks_exact_mut(2).zip(even) {
                    d[0] = bf16(*e);
                    d[1] = 0;
                }
                dst[2 * span..].fill(0);
            }
            _ => dst.fill(0),
        }
    }
}

/// `c = a · b` for one 32 x 32 block: `a` is 32 rows of `k_pad` bf16 (stride `k_pad`), `b`
/// `k_pad / 2` rows of 32 bf16 pairs at a stride of `2 * SPAN` u16.
///
/// # Safety
/// AMX must be configured with [`TILE_CONFIG`]; `a` and `b` must be readable as described.
#[inline]
unsafe fn block_32x32(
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel against a scalar product of the same bf16-rounded operands (sums in f64), on
    /// sizes that are not multiples of the blocks.
    #[test]
    fn amx_gemm_equals_the_bf16_product() {
        if !available() {
            // Nothing to run on this CPU; `Precision::Bf16` falls back to f32 (tested in
            // graph.rs).
            return;
        }
        let round = |x: f32| f32::from_bits(u32::from(bf16(x)) << 16);
        for (rows, depth, t, stride) in [(5, 7, 3, 3), (40, 75, 100, 130), (64, 64, 64, 64)] {
            let w = crate::darknet::random::uniform_f32(1, rows * depth);
            let cols = crate::darknet::random::uniform_f32(2, depth * stride);
            let bias: Vec<f32> = (0..rows).map(|o| o as f32 * 0.01).collect();
            let packed = PackedBf16::new(&w, rows, depth).unwrap_or_else(|| unreachable!());
            let mut out = vec![f32::NAN; rows * t];
            let mut scratch = Vec::new();
            // SAFETY: available() checked; sizes as documented.
            unsafe {
                gemm_bf16(
                    &packed,
                    1..rows,
                    &cols,
                    stride,
                    t,
                    &bias,
                    out.as_mut_ptr(),
                    t,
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
                        "{rows}x{depth}x{t}: out[{o}][{j}] = {got}, expected {exact}"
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

//! Fused element-wise kernels for CPU tensors.
//!
//! On the flex backend a uniquely owned, contiguous tensor converts to and from `TensorData`
//! without copying, so an activation can run as one in-place pass over the floats instead of
//! the five or six tensor operations (each a full read and write of the feature map) that
//! composing `exp`, `mul` and `div` takes. The kernels are compiled for AVX-512 and AVX2 and
//! picked at run time, with a portable fallback; `exp` is a polynomial (Cephes `expf`, relative
//! error below 2e-7) that vectorises.

use std::mem::MaybeUninit;

use burn::tensor::{DType, Tensor, TensorData};

use crate::darknet::Activation;
use rayon::prelude::*;

/// Elements per parallel task.
const CHUNK: usize = 1 << 14;

/// Whether `x` lives on the flex CPU backend (where the zero-copy path applies).
pub fn is_flex<const D: usize>(x: &Tensor<D>) -> bool {
    #[cfg(feature = "flex")]
    {
        x.device() == burn::tensor::Device::flex()
    }
    #[cfg(not(feature = "flex"))]
    {
        let _ = x;
        false
    }
}

/// Applies `kernel` to the tensor's floats in place, in parallel chunks. Returns `None` (and
/// gives the tensor back) when the tensor is not an `f32` tensor on flex.
pub fn map_in_place<const D: usize>(
    x: Tensor<D>,
    kernel: fn(&mut [f32]),
) -> Result<Tensor<D>, Tensor<D>> {
    if !is_flex(&x) || x.dtype() != DType::F32 {
        return Err(x);
    }
    let device = x.device();
    let mut data: TensorData = x.into_data();
    match data.as_mut_slice::<f32>() {
        Ok(values) => values.par_chunks_mut(CHUNK).for_each(kernel),
        Err(_) => unreachable!("checked f32 above"),
    }
    Ok(Tensor::from_data(data, &device))
}

/// darknet max-pooling (`forward_maxpool_layer`) on a flex tensor, separably: a max over the
/// window's rows (whole input rows at a time, which vectorises), then over its columns (max is
/// separable, so this equals the 2-D window max). Window `size`, strides `[y, x]`, total
/// padding `padding` per axis with `padding / 2` before; padded cells never win, and neither
/// does NaN (darknet keeps `-FLT_MAX` for a window of NaNs, as this does). A bf16 map (see
/// `cpu_maps`) is pooled into a bf16 map: rounding is monotone, so the max of its values is one
/// of them, and the pool of the widened plane rounded back is exactly it (a window of NaNs
/// gives bf16's nearest to `-FLT_MAX`, minus infinity). Returns the tensor back when it is not
/// an `f32` flex tensor or a bf16 map.
///
/// `[b, c, h, w]` → `[b, c, (h + padding - size) / stride_y + 1, (w + padding - size) / stride_x + 1]`.
pub fn max_pool<const D: usize>(
    x: Tensor<D>,
    size: usize,
    stride: [usize; 2],
    padding: usize,
) -> Result<Tensor<D>, Tensor<D>> {
    let bf16 = crate::nn::cpu_maps::is_bf16(&x);
    if D != 4
        || !is_flex(&x)
        || !(x.dtype() == DType::F32 || bf16)
        || size == 0
        || stride.contains(&0)
    {
        return Err(x);
    }
    let dims = x.dims();
    let (planes, h, w) = (dims[0] * dims[1], dims[2], dims[3]);
    if h == 0 || w == 0 {
        return Err(x);
    }
    let (Some(oh), Some(ow)) = (
        (h + padding).checked_sub(size),
        (w + padding).checked_sub(size),
    ) else {
        return Err(x);
    };
    let (oh, ow) = (oh / stride[0] + 1, ow / stride[1] + 1);
    let pool = Pool {
        size,
        stride,
        padding,
        input: [h, w],
        output: [oh, ow],
    };
    let Some(total) = planes.checked_mul(oh).and_then(|n| n.checked_mul(ow)) else {
        return Err(x);
    };
    if bf16 {
        return max_pool_bf16(x, &pool, planes, total);
    }
    let device = x.device();
    let data = x.into_data();
    let Ok(input) = data.as_slice::<f32>() else {
        unreachable!("checked f32 above")
    };
    let mut out = crate::nn::buffers::buffer(total);
    out.spare_capacity_mut()[..total]
        .par_chunks_mut(oh * ow)
        .zip(input.par_chunks(h * w))
        .for_each_init(Vec::new, |acc: &mut Vec<f32>, (out_plane, in_plane)| {
            pool.plane(in_plane, out_plane, acc)
        });
    // SAFETY: `Pool::plane` wrote every element of each of the planes' outputs.
    unsafe { out.set_len(total) };
    if let Ok(v) = data.into_bytes().try_into_vec::<f32>() {
        crate::nn::buffers::give_back(v);
    }
    let mut shape = dims;
    shape[2] = oh;
    shape[3] = ow;
    Ok(Tensor::from_data(TensorData::new(out, shape), &device))
}

/// [`max_pool`] of a bf16 map of `planes` planes (`total` output values): each plane widened
/// into a scratch, pooled as f32, and rounded back (exactly the pooled bf16 values). `Err(x)`
/// where the output count is odd (a bf16 map holds an even one).
fn max_pool_bf16<const D: usize>(
    x: Tensor<D>,
    pool: &Pool,
    planes: usize,
    total: usize,
) -> Result<Tensor<D>, Tensor<D>> {
    use crate::nn::cpu_maps::{Values, bf16_buffer, bf16_slots, round_into, values, widen};
    let ([h, w], [oh, ow]) = (pool.input, pool.output);
    if !total.is_multiple_of(2) {
        return Err(x);
    }
    let Some(p) = crate::nn::cpu_maps::map_primitive(x.clone()) else {
        return Err(x);
    };
    let Some(Values::Bf16(input)) = values(&p).and_then(|v| v.get(0..planes * h * w)) else {
        return Err(x);
    };
    let mut out = bf16_buffer(total);
    // The common 2 x 2, stride 2 window on an even width, straight on the bits (the widening
    // pool took 3.4 times OpenVINO's time for yolov4-tiny's on the Zen 4 VM).
    // SAFETY: u16 and u32 are plain integers: every bit pattern valid for both.
    let (head, pairs, _) = unsafe { input.align_to::<u32>() };
    if pool.size == 2
        && pool.stride == [2, 2]
        && pool.padding / 2 == 0
        && w.is_multiple_of(2)
        && 2 * ow <= w
        && head.is_empty()
    {
        bf16_slots(&mut out, total)
            .par_chunks_mut(oh * ow)
            .zip(pairs.par_chunks(h * w / 2))
            .for_each(|(dst, src)| pool_pairs_bf16(src, w / 2, dst, ow));
    } else {
        bf16_slots(&mut out, total)
            .par_chunks_mut(oh * ow)
            .zip(input.par_chunks(h * w))
            .for_each_init(
                || (Vec::new(), Vec::new(), Vec::new()),
                |(plane, pooled, acc): &mut (Vec<f32>, Vec<f32>, Vec<f32>), (dst, src)| {
                    plane.clear();
                    plane.reserve(src.len());
                    widen(src, &mut plane.spare_capacity_mut()[..src.len()]);
                    // SAFETY: `widen` wrote all src.len() values.
                    unsafe { plane.set_len(src.len()) };
                    pooled.clear();
                    pooled.reserve(dst.len());
                    pool.plane(plane, &mut pooled.spare_capacity_mut()[..dst.len()], acc);
                    // SAFETY: `Pool::plane` wrote every value of the plane's output.
                    unsafe { pooled.set_len(dst.len()) };
                    round_into(pooled, dst);
                },
            );
    }
    // SAFETY: every plane's output was written above: total values, total / 2 floats.
    unsafe { out.set_len(total / 2) };
    let mut shape = x.dims();
    shape[2] = oh;
    shape[3] = ow;
    drop(p);
    crate::nn::buffers::recycle(x);
    // (`max_pool` checked D == 4: `shape` is the map's.)
    let y = crate::nn::cpu_maps::tensor(
        crate::nn::cpu_maps::MapData::Bf16(out),
        [shape[0], shape[1], shape[2], shape[3]],
    );
    Ok(y.reshape(shape))
}

crate::nn::cpu_maps::avx512_or_portable! {
    /// A 2 x 2, stride 2 max pool, no offset, of one bf16 plane of rows of `half_w` pairs of
    /// columns (`src`, each pair a u32 with the even column in the low half) into rows of `ow <=
    /// half_w` values: each output the largest of its window's values from `f32::MIN` (NaN never
    /// wins; a last input row past the plane's end leaves the window one row), in the order
    /// [`Pool::plane`] takes them (each column's rows, then the two columns), rounded back: the
    /// same bits as the widening path's.
    fn pool_pairs_bf16(src: &[u32], half_w: usize, dst: &mut [MaybeUninit<u16>], ow: usize) {
        use crate::nn::cpu_maps::bf16_bits;
        let (lo, hi) = (
            |p: u32| f32::from_bits(p << 16),
            |p: u32| f32::from_bits(p & !0xffff),
        );
        let h = src.len() / half_w;
        for (i, out) in dst.chunks_exact_mut(ow).enumerate() {
            // Rows 2i and 2i + 1 (when the plane has it; oh <= ceil(h / 2) here).
            let row = |r: usize| (r < h).then(|| &src[r * half_w..][..ow]);
            let top = row(2 * i).unwrap_or_else(|| unreachable!("oh <= ceil(h / 2)"));
            match row(2 * i + 1) {
                Some(bottom) => {
                    for ((d, &a), &b) in out.iter_mut().zip(top).zip(bottom) {
                        let left = f32::MIN.max(lo(a)).max(lo(b));
                        let right = f32::MIN.max(hi(a)).max(hi(b));
                        d.write(bf16_bits(left.max(right)));
                    }
                }
                None => {
                    for (d, &a) in out.iter_mut().zip(top) {
                        d.write(bf16_bits(f32::MIN.max(lo(a)).max(f32::MIN.max(hi(a)))));
                    }
                }
            }
        }
    }
}

/// The geometry of one [`max_pool`] (`size`, `stride` `[y, x]`, total `padding` per axis,
/// `padding / 2` of it before), and its planes.
struct Pool {
    size: usize,
    stride: [usize; 2],
    padding: usize,
    input: [usize; 2],
    output: [usize; 2],
}

impl Pool {
    /// One plane, with the widest SIMD this CPU has (the loops below vectorise).
    fn plane(&self, src: &[f32], dst: &mut [MaybeUninit<f32>], acc: &mut Vec<f32>) {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f")]
            fn wide(p: &Pool, src: &[f32], dst: &mut [MaybeUninit<f32>], acc: &mut Vec<f32>) {
                p.plane_body(src, dst, acc)
            }
            #[target_feature(enable = "avx2")]
            fn narrow(p: &Pool, src: &[f32], dst: &mut [MaybeUninit<f32>], acc: &mut Vec<f32>) {
                p.plane_body(src, dst, acc)
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F (checked just above).
                return unsafe { wide(self, src, dst, acc) };
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                return unsafe { narrow(self, src, dst, acc) };
            }
        }
        self.plane_body(src, dst, acc)
    }

    /// [`Pool::plane`]: for each output row, `acc` = the max over the window's input rows of
    /// each column (whole rows at a time), then output column `j` the max of `acc` over its
    /// window's columns clipped to the row, in increasing column order from `f32::MIN` (with
    /// stride 1, one pass over the row per window offset).
    #[inline(always)]
    fn plane_body(&self, src: &[f32], dst: &mut [MaybeUninit<f32>], acc: &mut Vec<f32>) {
        if self.stride == [1, 1] && self.input[1] < FLAT_POOL_MAX_WIDTH {
            return self.flat_plane(src, dst, acc);
        }
        let ([h, w], [_, ow]) = (self.input, self.output);
        let (size, offset) = (self.size, self.padding / 2);
        // The window of output index `i` along an axis of length `n`: input `lo..hi`.
        let window = |i: usize, s: usize, n: usize| {
            let start = i * s;
            (
                start.saturating_sub(offset).min(n),
                (start + size).saturating_sub(offset).min(n),
            )
        };
        // The common 2 x 2, stride 2 window on an even width: the two rows' pairs straight
        // into the output, in the order below (each column's rows, then the pair), without the
        // pass through `acc` (which took 2.6 times OpenVINO's time for yolov4-tiny's pools on
        // the Zen 4 VM).
        if size == 2 && self.stride == [2, 2] && offset == 0 && 2 * ow <= w {
            for (i, out_row) in dst.chunks_exact_mut(ow).enumerate() {
                // Rows 2i and 2i + 1 (when the plane has it; oh <= ceil(h / 2) here).
                let row = |r: usize| (r < h).then(|| src[r * w..][..2 * ow].chunks_exact(2));
                let top = row(2 * i).unwrap_or_else(|| unreachable!("oh <= ceil(h / 2)"));
                match row(2 * i + 1) {
                    Some(bottom) => {
                        for ((d, t), b) in out_row.iter_mut().zip(top).zip(bottom) {
                            let left = f32::MIN.max(t[0]).max(b[0]);
                            let right = f32::MIN.max(t[1]).max(b[1]);
                            d.write(left.max(right));
                        }
                    }
                    None => {
                        for (d, t) in out_row.iter_mut().zip(top) {
                            d.write(f32::MIN.max(t[0]).max(f32::MIN.max(t[1])));
                        }
                    }
                }
            }
            return;
        }
        acc.resize(w, 0.0);
        for (i, out_row) in dst.chunks_exact_mut(ow).enumerate() {
            let (lo, hi) = window(i, self.stride[0], h);
            acc.fill(f32::MIN);
            for row in src.chunks_exact(w).take(hi).skip(lo) {
                for (a, v) in acc.iter_mut().zip(row.iter()) {
                    *a = a.max(*v);
                }
            }
            if self.stride[1] != 1 {
                for (j, d) in out_row.iter_mut().enumerate() {
                    let (lo, hi) = window(j, self.stride[1], w);
                    let best = acc[lo..hi].iter().copied().fold(f32::MIN, f32::max);
                    *d = MaybeUninit::new(best);
                }
                continue;
            }
            out_row.fill(MaybeUninit::new(f32::MIN));
            // SAFETY: initialised just above.
            let out_row = unsafe { out_row.assume_init_mut() };
            self.shifted_max(out_row, acc, (w, 1, ow));
        }
    }

    /// `out[i][..m] = max(out[i], input[i + shift - offset])` over the window's offsets
    /// `shift < size`, for the `k` rows of `m` floats of `out` and the `n` rows of `input`, where
    /// row `i + shift - offset` is inside `input` (only the shifts for which some are: a window
    /// far larger than the map costs nothing): one stride-1 pooling pass along the rows, each
    /// shift one flat run over all the rows it applies to (rows of one float: along a row).
    #[inline(always)]
    fn shifted_max(&self, out: &mut [f32], input: &[f32], (n, m, k): (usize, usize, usize)) {
        let offset = self.padding / 2;
        for shift in offset.saturating_sub(k)..self.size.min(offset + n) {
            let first = offset.saturating_sub(shift).min(k);
            let end = (offset + n - shift).min(k);
            if first < end {
                let from = (first + shift - offset) * m;
                for (o, v) in out[first * m..end * m].iter_mut().zip(&input[from..]) {
                    *o = o.max(*v);
                }
            }
        }
    }
}

/// Widest map [`Pool::flat_plane`] takes: below a few vectors a row, the row-by-row passes run
/// mostly in their scalar remainders (an SPP pool's 13 x 13 map: 13-wide rows).
const FLAT_POOL_MAX_WIDTH: usize = 32;

impl Pool {
    /// [`Pool::plane_body`] for stride 1 on a narrow map, as passes over whole planes: the max
    /// over the window's rows, for each row offset one flat run over all the output rows it
    /// applies to (`oh x w` floats, not `w` at a time); the same along the columns on the
    /// transposed result; transposed back into `dst`. The same maxima of the same values as
    /// the row passes, in another order (max is exact), so the same floats, bit for bit.
    #[inline(always)]
    fn flat_plane(&self, src: &[f32], dst: &mut [MaybeUninit<f32>], acc: &mut Vec<f32>) {
        let ([h, w], [oh, ow]) = (self.input, self.output);
        acc.clear();
        acc.resize(oh * w + w * oh + ow * oh, f32::MIN);
        let (rows_max, rest) = acc.split_at_mut(oh * w);
        let (transposed, columns_max) = rest.split_at_mut(w * oh);
        self.shifted_max(rows_max, src, (h, w, oh));
        for (i, row) in rows_max.chunks_exact(w).enumerate() {
            for (j, v) in row.iter().enumerate() {
                transposed[j * oh + i] = *v;
            }
        }
        self.shifted_max(columns_max, transposed, (w, oh, ow));
        for (j, column) in columns_max.chunks_exact(oh).enumerate() {
            for (i, v) in column.iter().enumerate() {
                dst[i * ow + j] = MaybeUninit::new(*v);
            }
        }
    }
}

/// `a * b + c`, fused (one rounding) when `FMA`: the kernels' SIMD builds have FMA units,
/// where the fused form is one instruction instead of two dependent ones; the portable build
/// fuses only where the target always has FMA (`mul_add` is a slow library call otherwise).
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Whether the portable build of the kernels fuses multiply-adds (aarch64 always has FMA).
const PORTABLE_FMA: bool = cfg!(any(target_arch = "aarch64", target_feature = "fma"));

/// `e^x` for `x` in [-87.3, 88.7] (callers clamp), Cephes-style: `2^n * p(r)`, the polynomial
/// in fused multiply-adds when `F` (see [`madd`]).
#[inline(always)]
fn exp_poly<const F: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Round to nearest with the 1.5 * 2^23 trick: `shifted`'s low mantissa bits hold n. Unlike
    // `f32::round` and the saturating `as i32`, this vectorises.
    const SHIFTER: f32 = 12_582_912.0;
    let shifted = madd::<F>(x, LOG2E, SHIFTER);
    let n = shifted - SHIFTER;
    let n_int = shifted.to_bits().wrapping_sub(SHIFTER.to_bits());
    let r = madd::<F>(-n, LN2_LO, madd::<F>(-n, LN2_HI, x));
    let p = 1.987_569_1e-4_f32;
    let p = madd::<F>(p, r, 1.398_199_9e-3);
    let p = madd::<F>(p, r, 8.333_452e-3);
    let p = madd::<F>(p, r, 4.166_579_6e-2);
    let p = madd::<F>(p, r, 0.166_666_66);
    let p = madd::<F>(p, r, 0.5);
    let y = madd::<F>(p * r, r, r) + 1.0;
    f32::from_bits(n_int.wrapping_add(127) << 23) * y
}

/// `x + bias` when `B` (a kernel's input with the conv's bias added in the same pass), else `x`.
#[inline(always)]
fn input<const B: bool>(x: f32, bias: f32) -> f32 {
    if B { x + bias } else { x }
}

#[inline(always)]
fn mish_body<const B: bool, const F: bool>(values: &mut [f32], bias: f32) {
    for v in values {
        // x * tanh(softplus(x)) = x * n / (n + 2), n = e^x (e^x + 2); above 20 it is x in f32,
        // below -87 it is below 1e-35 in magnitude.
        let x = input::<B>(*v, bias).max(-87.0);
        let e = exp_poly::<F>(x.min(20.0));
        let n = e * (e + 2.0);
        *v = x * (n / (n + 2.0));
    }
}

#[inline(always)]
fn logistic_body<const B: bool, const F: bool>(values: &mut [f32], bias: f32) {
    for v in values {
        let e = exp_poly::<F>((-input::<B>(*v, bias)).clamp(-87.0, 87.0));
        *v = 1.0 / (1.0 + e);
    }
}

#[inline(always)]
fn swish_body<const B: bool, const F: bool>(values: &mut [f32], bias: f32) {
    for v in values {
        let x = input::<B>(*v, bias).max(-87.0);
        let e = exp_poly::<F>((-x).max(-87.0));
        *v = x / (1.0 + e);
    }
}

macro_rules! dispatch {
    ($name:ident, $biased:ident, $body:ident) => {
        /// The kernel on a slice, with the widest SIMD this CPU has.
        pub fn $name(values: &mut [f32]) {
            dispatch!(@run values, 0.0, false, $body)
        }

        /// The kernel on `values + bias` (a conv's bias added in the same pass), with the
        /// widest SIMD this CPU has.
        pub fn $biased(values: &mut [f32], bias: f32) {
            dispatch!(@run values, bias, true, $body)
        }
    };
    (@run $values:ident, $bias:expr, $b:literal, $body:ident) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f")]
            fn wide(values: &mut [f32], bias: f32) {
                $body::<$b, true>(values, bias)
            }
            #[target_feature(enable = "avx2,fma")]
            fn narrow(values: &mut [f32], bias: f32) {
                $body::<$b, true>(values, bias)
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F (checked just above).
                return unsafe { wide($values, $bias) };
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                return unsafe { narrow($values, $bias) };
            }
        }
        $body::<$b, PORTABLE_FMA>($values, $bias)
    }};
}

#[inline(always)]
fn leaky_body<const B: bool, const F: bool>(values: &mut [f32], bias: f32) {
    // darknet: (x > 0) ? x : .1f * x, as x times 1 or 0.1 (the same values, bit for bit:
    // x * 1 is x). Written as the conditional, the compiler stores only the negative lanes,
    // with masked stores that AMD's Zen cores microcode (measured: 22% of a yolo-fastest-1.1
    // forward pass on an EPYC, in those stores).
    for v in values {
        let x = input::<B>(*v, bias);
        *v = x * if x > 0.0 { 1.0 } else { 0.1 };
    }
}

#[inline(always)]
fn tanh_body<const B: bool, const F: bool>(values: &mut [f32], bias: f32) {
    for v in values {
        // darknet: 2 / (1 + e^(-2x)) - 1
        let e = exp_poly::<F>((-2.0 * input::<B>(*v, bias)).clamp(-87.0, 87.0));
        *v = 2.0 / (1.0 + e) - 1.0;
    }
}

dispatch!(mish_slice, mish_slice_biased, mish_body);
dispatch!(leaky_slice, leaky_slice_biased, leaky_body);
dispatch!(tanh_slice, tanh_slice_biased, tanh_body);
dispatch!(logistic_slice, logistic_slice_biased, logistic_body);
dispatch!(swish_slice, swish_slice_biased, swish_body);

/// `values = activation(values + bias)` in place: the end of a conv tile whose GEMM wrote the
/// bare sums (darknet's order: the sum, then the bias, then the activation).
pub fn activate_slice_biased(values: &mut [f32], bias: f32, activation: Activation) {
    match activation {
        Activation::Linear => values.iter_mut().for_each(|v| *v += bias),
        Activation::Leaky => leaky_slice_biased(values, bias),
        Activation::Logistic => logistic_slice_biased(values, bias),
        Activation::Mish => mish_slice_biased(values, bias),
        Activation::Swish => swish_slice_biased(values, bias),
        Activation::Tanh => tanh_slice_biased(values, bias),
        _ => {
            values.iter_mut().for_each(|v| *v += bias);
            activate_slice(values, activation);
        }
    }
}

/// Applies `activation` to `values` in place (every darknet activation this crate supports).
pub fn activate_slice(values: &mut [f32], activation: Activation) {
    match activation {
        Activation::Linear => {}
        Activation::Leaky => leaky_slice(values),
        Activation::Logistic => logistic_slice(values),
        Activation::Mish => mish_slice(values),
        Activation::Swish => swish_slice(values),
        Activation::Tanh => tanh_slice(values),
        Activation::Relu => values.iter_mut().for_each(|v| *v = v.max(0.0)),
        Activation::Relu6 => values.iter_mut().for_each(|v| *v = v.clamp(0.0, 6.0)),
        Activation::Elu => values
            .iter_mut()
            .for_each(|v| *v = if *v > 0.0 { *v } else { v.exp() - 1.0 }),
        Activation::Selu => values.iter_mut().for_each(|v| {
            *v = if *v >= 0.0 {
                1.0507 * *v
            } else {
                1.0507 * 1.6732 * (v.exp() - 1.0)
            }
        }),
        Activation::HardMish => values.iter_mut().for_each(|v| {
            let x = *v;
            *v = if x > 0.0 {
                x
            } else if x > -2.0 {
                x * x / 2.0 + x
            } else {
                0.0
            };
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separable_max_pool_equals_burns() {
        use burn::tensor::module::max_pool2d;
        use burn::tensor::ops::MaxPoolOptions;
        let device = crate::cpu_device();
        for (h, w, size, stride, padding) in [
            (13, 13, 13, 1, 12),
            (13, 13, 5, 1, 4),
            (7, 9, 2, 2, 1),
            (10, 10, 2, 1, 1),
            (6, 5, 3, 2, 2),
            (4, 4, 1, 1, 0),
            (8, 10, 2, 2, 1),
            (9, 11, 2, 2, 1),
            (8, 8, 2, 2, 0),
            (9, 12, 2, 2, 1),
            (7, 14, 2, 2, 0),
            (8, 8, 2, 2, 2),
            (5, 7, 3, 3, 0),
            (6, 6, 4, 2, 3),
            (3, 20, 7, 1, 6),
            (1, 17, 1, 1, 0),
            (19, 19, 9, 1, 8),
            (7, 31, 4, 1, 3),
            (9, 5, 6, 1, 1),
            (5, 30, 9, 1, 8),
            (3, 33, 5, 1, 4),
        ] {
            let values: Vec<f32> = crate::darknet::random::uniform_f32(9, 2 * 3 * h * w)
                .iter()
                .map(|v| v - 0.5)
                .collect();
            let x = Tensor::<4>::from_data(TensorData::new(values, [2, 3, h, w]), &device);
            let before = padding / 2;
            let reference = max_pool2d(
                x.clone(),
                MaxPoolOptions::new([size, size])
                    .with_stride([stride, stride])
                    .with_padding_pairs([(before, padding - before); 2]),
            );
            let Ok(ours) = max_pool(x, size, [stride, stride], padding) else {
                panic!("flex tensor")
            };
            assert_eq!(
                ours.dims(),
                reference.dims(),
                "{h}x{w} size {size} stride {stride} pad {padding}"
            );
            assert_eq!(
                ours.into_data().try_into_vec::<f32>().unwrap(),
                reference.into_data().try_into_vec::<f32>().unwrap()
            );
        }
    }

    /// A bf16 map pools into a bf16 map: exactly the bf16 values of the f32 pool of its
    /// widened values (rounding is monotone, and each max is one of the map's values).
    #[test]
    fn bf16_maps_pool_to_their_values_max() {
        use crate::nn::cpu_maps::{is_bf16, to_bf16, to_f32};
        let device = crate::cpu_device();
        let cases = [
            (13, 13, 5, 1, 4),
            (8, 10, 2, 2, 0),
            (9, 11, 2, 2, 1),
            (9, 12, 2, 2, 1),
            (7, 14, 2, 2, 0),
            (6, 9, 2, 2, 0),
        ];
        for (h, w, size, stride, padding) in cases {
            let mut values: Vec<f32> = crate::darknet::random::uniform_f32(3, 2 * 4 * h * w)
                .iter()
                .map(|v| (v - 0.5) * 7.0)
                .collect();
            // A NaN (which never wins), infinities, zeros of both signs.
            let specials = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 0.0, -0.0];
            for (i, v) in specials.into_iter().enumerate() {
                values[5 * i + 1] = v;
            }
            let x = Tensor::<4>::from_data(TensorData::new(values, [2, 4, h, w]), &device);
            let Some(map) = to_bf16(x) else {
                panic!("an even f32 map")
            };
            let Ok(want) = max_pool(to_f32(map.clone()), size, [stride, stride], padding) else {
                panic!("f32 map")
            };
            let Ok(got) = max_pool(map, size, [stride, stride], padding) else {
                panic!("bf16 map")
            };
            assert!(is_bf16(&got));
            assert_eq!(got.dims(), want.dims());
            let got = to_f32(got)
                .into_data()
                .try_into_vec::<f32>()
                .unwrap_or_default();
            assert_eq!(
                got,
                want.into_data().try_into_vec::<f32>().unwrap_or_default()
            );
        }
    }

    #[test]
    fn max_pool_windows_far_larger_than_the_map_are_cheap() {
        // A window and padding of 2^40 around a 3 x 4 map: every output is the max of the
        // whole map, computed without a pass per window offset or a buffer of the window.
        let device = crate::cpu_device();
        let values: Vec<f32> = (0..12).map(|v| v as f32 - 3.0).collect();
        let x = Tensor::<4>::from_data(TensorData::new(values, [1, 1, 3, 4]), &device);
        let Ok(y) = max_pool(x, 1 << 40, [1, 1], 1 << 40) else {
            panic!("flex tensor")
        };
        assert_eq!(y.dims(), [1, 1, 4, 5]);
        let y = y.into_data().try_into_vec::<f32>().unwrap_or_default();
        assert!(y.iter().all(|&v| v == 8.0), "{y:?}");
    }

    #[test]
    fn polynomial_exp_is_accurate() {
        // Both forms: separate multiplies and adds, and fused multiply-adds.
        for exp in [exp_poly::<false> as fn(f32) -> f32, exp_poly::<true>] {
            let mut worst = 0f64;
            for i in -8700..=8800 {
                let x = i as f32 * 0.01;
                let rel = (f64::from(exp(x)) - f64::from(x).exp()).abs() / f64::from(x).exp();
                worst = worst.max(rel);
            }
            assert!(worst < 2e-7, "{worst}");
        }
    }

    /// The biased kernels equal adding the bias first and then the plain kernel, bit for bit,
    /// for every activation.
    #[test]
    fn biased_kernels_equal_bias_then_activation() {
        use crate::darknet::Activation::*;
        let xs: Vec<f32> = (-2000..=2000).map(|i| i as f32 * 0.013).collect();
        for activation in [
            Linear, Leaky, Logistic, Mish, Swish, Tanh, Relu, Relu6, Elu, Selu, HardMish,
        ] {
            for bias in [0.0f32, 0.37, -1.5, 12.0] {
                let mut fused = xs.clone();
                activate_slice_biased(&mut fused, bias, activation);
                let mut want: Vec<f32> = xs.iter().map(|x| x + bias).collect();
                activate_slice(&mut want, activation);
                for ((x, f), w) in xs.iter().zip(&fused).zip(&want) {
                    assert_eq!(f.to_bits(), w.to_bits(), "{activation:?}({x} + {bias})");
                }
            }
        }
    }

    #[test]
    fn kernels_match_reference_formulas() {
        let xs: Vec<f32> = (-3000..=3000)
            .map(|i| i as f32 * 0.05)
            .chain([f32::MAX, f32::MIN, 1e-30, -1e-30])
            .collect();
        let mut m = xs.clone();
        mish_slice(&mut m);
        let mut l = xs.clone();
        logistic_slice(&mut l);
        let mut s = xs.clone();
        swish_slice(&mut s);
        for (i, &x) in xs.iter().enumerate() {
            let x64 = f64::from(x);
            let sp = if x64 > 20.0 { x64 } else { x64.exp().ln_1p() };
            let mish = x64 * sp.tanh();
            let logistic = 1.0 / (1.0 + (-x64).exp());
            for (got, want) in [(m[i], mish), (l[i], logistic), (s[i], x64 * logistic)] {
                assert!(got.is_finite(), "x = {x}: {got}");
                let err = (f64::from(got) - want).abs();
                assert!(
                    err <= 1e-6 * want.abs().max(1.0),
                    "x = {x}: {got} vs {want}"
                );
            }
        }
    }
}

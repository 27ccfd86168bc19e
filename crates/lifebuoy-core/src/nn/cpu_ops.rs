//! Darknet's parameter-free layers (`[route]`, `[shortcut]`, `[upsample]`) as single parallel
//! passes over flex buffers, writing into buffers of the network's pool
//! ([`crate::nn::buffers`]) or in place.
//!
//! Burn's generic `cat`, `add` and `expand` produce the same values, but each allocates a fresh
//! output and some take several passes; at 608 these layers move hundreds of megabytes a frame.
//! Every function returns its inputs back (`Err`) when they are not f32 flex tensors of the
//! shapes it handles, so the caller falls back to the generic tensor operations.

use std::mem::MaybeUninit;
use std::ops::Range;

use burn::tensor::{DType, Tensor, TensorData};
use burn_flex::{Flex, FlexTensor};
use rayon::prelude::*;

use crate::darknet::Activation;
use crate::nn::buffers::{buffer, owned_floats};
use crate::nn::cpu::{activate_slice, is_flex};
use crate::nn::cpu_conv::flex_primitive;
use crate::nn::cpu_maps::{
    MapData, Values, bf16_bits, bf16_bits_mut, bf16_buffer, bf16_slots, bf16_value, map_primitive,
    tensor, values,
};

/// Floats per parallel task.
const CHUNK: usize = 1 << 16;

/// The f32 slices of `prims`, or `None` when one is not f32 contiguous storage.
fn slices(prims: &[FlexTensor]) -> Option<Vec<&[f32]>> {
    prims.iter().map(|p| p.as_slice::<f32>()).collect()
}

/// Darknet's `[route]`: channels `range_i` of every `[batch, c_i, h, w]` input, concatenated
/// along channels into one buffer, copied in parallel (f32 maps, or bf16 maps into a bf16
/// map). `Err(inputs)` when an input is not such a flex map, the kinds are mixed, or the batch
/// or plane sizes differ.
///
/// Inputs `[batch, c_i, h, w]` → `[batch, sum(len(range_i)), h, w]`.
#[allow(clippy::type_complexity)]
pub fn concat_channels(
    inputs: Vec<(Tensor<4>, Range<usize>)>,
) -> Result<Tensor<4>, Vec<(Tensor<4>, Range<usize>)>> {
    let Some((first, _)) = inputs.first() else {
        return Err(inputs);
    };
    let [batch, _, h, w] = first.dims();
    let consistent = inputs.iter().all(|(t, r)| {
        let [b, c, th, tw] = t.dims();
        b == batch && th == h && tw == w && r.start <= r.end && r.end <= c && is_flex(t)
    });
    if !consistent {
        return Err(inputs);
    }
    let Some(prims) = inputs
        .iter()
        .map(|(t, _)| map_primitive(t.clone()))
        .collect::<Option<Vec<_>>>()
    else {
        return Err(inputs);
    };
    let Some(sources) = prims.iter().map(values).collect::<Option<Vec<_>>>() else {
        return Err(inputs);
    };
    let plane = h * w;
    let channels: usize = inputs.iter().map(|(_, r)| r.len()).sum();
    let total = batch * channels * plane;
    let shape = [batch, channels, h, w];
    // The source of output piece (image b, input i): its channels `range` of image b.
    let ranges: Vec<(usize, Range<usize>)> = inputs
        .iter()
        .map(|(t, r)| (t.dims()[1], r.clone()))
        .collect();
    let piece = |b: usize, i: usize| {
        let (c, range) = &ranges[i];
        let start = (b * c + range.start) * plane;
        start..start + range.len() * plane
    };
    let f32s: Option<Vec<&[f32]>> = sources
        .iter()
        .map(|v| match v {
            Values::F32(v) => Some(*v),
            Values::Bf16(_) => None,
        })
        .collect();
    if let Some(f32s) = f32s {
        let mut out = buffer(total);
        copy_pieces(&f32s, batch, piece, &mut out.spare_capacity_mut()[..total]);
        // SAFETY: the pieces cover out[..total] exactly (the ranges' lengths sum to
        // `channels`), and every piece was written.
        unsafe { out.set_len(total) };
        return Ok(tensor(MapData::F32(out), shape));
    }
    let bf16s: Option<Vec<&[u16]>> = sources
        .iter()
        .map(|v| match v {
            Values::Bf16(v) => Some(*v),
            Values::F32(_) => None,
        })
        .collect();
    let Some(bf16s) = bf16s.filter(|_| total.is_multiple_of(2)) else {
        drop(sources);
        drop(prims);
        return Err(inputs);
    };
    let mut out = bf16_buffer(total);
    copy_pieces(&bf16s, batch, piece, bf16_slots(&mut out, total));
    // SAFETY: as above, `total` bf16 values: `total / 2` floats.
    unsafe { out.set_len(total / 2) };
    Ok(tensor(MapData::Bf16(out), shape))
}

/// Copies, for each image `b < batch` and each source `i` in order, `sources[i][piece(b, i)]`
/// into the next values of `dst` (which they fill), in pieces of at most [`CHUNK`] values, in
/// parallel for large maps.
fn copy_pieces<T: Copy + Send + Sync>(
    sources: &[&[T]],
    batch: usize,
    piece: impl Fn(usize, usize) -> Range<usize>,
    dst: &mut [MaybeUninit<T>],
) {
    let total = dst.len();
    let mut rest = dst;
    let mut pieces = Vec::new();
    for b in 0..batch {
        for (i, src) in sources.iter().enumerate() {
            let mut src = &src[piece(b, i)];
            while !src.is_empty() {
                let n = src.len().min(CHUNK);
                let (dst, tail) = std::mem::take(&mut rest).split_at_mut(n);
                let (head, more) = src.split_at(n);
                pieces.push((dst, head));
                (rest, src) = (tail, more);
            }
        }
    }
    if total <= 2 * CHUNK {
        // Small maps: waking another thread costs more than the copy.
        pieces.into_iter().for_each(|(dst, src)| {
            dst.write_copy_of_slice(src);
        });
    } else {
        pieces.into_par_iter().for_each(|(dst, src)| {
            dst.write_copy_of_slice(src);
        });
    }
}

/// Darknet's `[shortcut]` for inputs of one shape: `activation(x + sum(others))`, in place in
/// `x`'s buffer when `x` is its only owner (the usual case: the conv just before), else into a
/// new buffer. `Err(x)` when a tensor is not f32 on flex or a shape differs.
///
/// `[batch, c, h, w]` (every input) → `[batch, c, h, w]`.
pub fn shortcut(
    x: Tensor<4>,
    others: &[Tensor<4>],
    activation: Activation,
) -> Result<Tensor<4>, Tensor<4>> {
    if crate::nn::cpu_maps::is_bf16(&x) {
        return shortcut_bf16(x, others, activation);
    }
    let dims = x.dims();
    if !is_flex(&x) || x.dtype() != DType::F32 || others.iter().any(|o| o.dims() != dims) {
        return Err(x);
    }
    let Some(prims) = others
        .iter()
        .map(|o| flex_primitive(o.clone()))
        .collect::<Option<Vec<_>>>()
    else {
        return Err(x);
    };
    let n = x.shape().num_elements();
    let Some(addends) = slices(&prims) else {
        return Err(x);
    };
    if addends.iter().any(|a| a.len() < n) {
        return Err(x);
    }
    let device = x.device();
    let Ok(p) = x.try_into_primitive::<Flex>() else {
        unreachable!("checked flex above")
    };
    let mut sum = owned_or_copied(p, n);
    sum.par_chunks_mut(CHUNK).enumerate().for_each(|(i, dst)| {
        for addend in &addends {
            for (d, a) in dst.iter_mut().zip(&addend[i * CHUNK..]) {
                *d += a;
            }
        }
        activate_slice(dst, activation);
    });
    Ok(Tensor::from_data(TensorData::new(sum, dims), &device))
}

/// The first `floats` floats of `p`'s buffer (an f32 map's values, or a bf16 map's pairs) to
/// add into: `p`'s own when it is their last owner (the usual case: the conv just before), else
/// a pooled copy. The caller checked that `p` holds that many.
fn owned_or_copied(p: FlexTensor, floats: usize) -> Vec<f32> {
    match owned_floats(p) {
        Ok(v) => v,
        Err(p) => {
            let p = crate::nn::cpu_maps::contiguous(p);
            let bytes = &p.bytes()[..4 * floats];
            let mut v = buffer(floats);
            for (d, b) in v.spare_capacity_mut()[..floats]
                .iter_mut()
                .zip(bytes.chunks_exact(4))
            {
                d.write(f32::from_ne_bytes([b[0], b[1], b[2], b[3]]));
            }
            // SAFETY: all `floats` values written just above (`bytes` holds 4 * floats).
            unsafe { v.set_len(floats) };
            v
        }
    }
}

/// [`shortcut`] of bf16 maps (`x` and every addend one): the sum in f32, in the order of the
/// f32 path, activated, then rounded, in place when `x` owns its buffer (as the f32 path).
/// `Err(x)` when an addend is not a bf16 map of `x`'s shape.
fn shortcut_bf16(
    x: Tensor<4>,
    others: &[Tensor<4>],
    activation: Activation,
) -> Result<Tensor<4>, Tensor<4>> {
    let dims = x.dims();
    let n = x.shape().num_elements();
    if !n.is_multiple_of(2)
        || others
            .iter()
            .any(|o| o.dims() != dims || !crate::nn::cpu_maps::is_bf16(o))
    {
        return Err(x);
    }
    let Some(prims) = others
        .iter()
        .map(|o| map_primitive(o.clone()))
        .collect::<Option<Vec<_>>>()
    else {
        return Err(x);
    };
    fn bits(p: &FlexTensor, n: usize) -> Option<&[u16]> {
        match values(p)? {
            Values::Bf16(v) => v.get(..n),
            Values::F32(_) => None,
        }
    }
    let Some(addends) = prims.iter().map(|p| bits(p, n)).collect::<Option<Vec<_>>>() else {
        return Err(x);
    };
    let Ok(p) = x.try_into_primitive::<Flex>() else {
        unreachable!("checked flex above")
    };
    let mut pairs = owned_or_copied(p, n / 2);
    bf16_bits_mut(&mut pairs)
        .par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(i, dst)| add_bf16(dst, &addends, i * CHUNK, activation));
    Ok(tensor(MapData::Bf16(pairs), dims))
}

crate::nn::cpu_maps::avx512_or_portable! {
    /// `dst = bf16(activation(dst + addends[..][at..]))` of bf16 values, the sums in f32 in
    /// blocks that stay in L1, each pass a loop the compiler vectorises (for AVX-512 where the
    /// CPU has it: SSE2's took 2.5x the f32 shortcut's time).
    fn add_bf16(dst: &mut [u16], addends: &[&[u16]], at: usize, activation: Activation) {
        let mut sum = [0f32; 512];
        for (k, dst) in dst.chunks_mut(sum.len()).enumerate() {
            let (sum, at) = (&mut sum[..dst.len()], at + k * 512);
            for (s, &b) in sum.iter_mut().zip(dst.iter()) {
                *s = bf16_value(b);
            }
            for addend in addends {
                for (s, &b) in sum.iter_mut().zip(&addend[at..]) {
                    *s += bf16_value(b);
                }
            }
            activate_slice(sum, activation);
            for (d, &s) in dst.iter_mut().zip(sum.iter()) {
                *d = bf16_bits(s);
            }
        }
    }
}

/// Nearest-neighbour upsampling by `stride`, times `scale` (darknet `upsample_cpu`), one plane
/// per task. `Err(x)` when `x` is not an f32 flex tensor.
///
/// `[batch, c, h, w]` → `[batch, c, h * stride, w * stride]`.
pub fn upsample_nearest(x: Tensor<4>, stride: usize, scale: f32) -> Result<Tensor<4>, Tensor<4>> {
    let [b, c, h, w] = x.dims();
    if !is_flex(&x) || stride == 0 {
        return Err(x);
    }
    let Some(p) = map_primitive(x.clone()) else {
        return Err(x);
    };
    let (Some(oh), Some(ow)) = (h.checked_mul(stride), w.checked_mul(stride)) else {
        return Err(x);
    };
    let Some(total) = (b * c).checked_mul(oh).and_then(|n| n.checked_mul(ow)) else {
        return Err(x);
    };
    let shape = [b, c, oh, ow];
    // Every plane of the output is written from one input plane (see `upsample_planes`).
    match values(&p).and_then(|v| v.get(0..b * c * h * w)) {
        Some(Values::F32(input)) => {
            let mut out = buffer(total);
            let dst = &mut out.spare_capacity_mut()[..total];
            upsample_planes(input, dst, (h, w), [stride, stride], |v| v * scale);
            // SAFETY: `upsample_planes` wrote every value.
            unsafe { out.set_len(total) };
            Ok(tensor(MapData::F32(out), shape))
        }
        // A bf16 map is repeated as it is (a scale other than 1 would round again). With a
        // stride of 2 each input value is one float of the output's pairs, both halves the
        // value: one 32-bit store per value, which the compiler vectorises. Storing each
        // 16-bit value twice had taken 1.7x the f32 map's time on 256 x 13 x 13 (Zen 4 VM, 2
        // threads); this takes 0.44-0.58 of that (per-layer medians of processes alternating, both
        // start orders).
        Some(Values::Bf16(input)) if scale == 1.0 && total.is_multiple_of(2) => {
            let mut out = bf16_buffer(total);
            if stride == 2 {
                let dst = &mut out.spare_capacity_mut()[..total / 2];
                upsample_planes(input, dst, (h, w), [2, 1], |v| {
                    f32::from_bits(u32::from(v) * 0x1_0001)
                });
            } else {
                let dst = bf16_slots(&mut out, total);
                upsample_planes(input, dst, (h, w), [stride, stride], |v| v);
            }
            // SAFETY: `upsample_planes` wrote every value: total / 2 floats.
            unsafe { out.set_len(total / 2) };
            Ok(tensor(MapData::Bf16(out), shape))
        }
        _ => Err(x),
    }
}

/// `dst` (planes of `h * sy x w * sx`) = each plane of `input` (`h x w`) with every value `v`
/// written `sx` times along its row as `map(v)`, each row `sy` times, one plane per task: every
/// value of `dst` written (slicing checks that the lengths agree).
fn upsample_planes<T: Copy + Send + Sync, U: Copy + Send + Sync>(
    input: &[T],
    dst: &mut [MaybeUninit<U>],
    (h, w): (usize, usize),
    [sy, sx]: [usize; 2],
    map: impl Fn(T) -> U + Sync,
) {
    let (oh, ow) = (h * sy, w * sx);
    if oh * ow == 0 {
        return;
    }
    dst.par_chunks_mut(oh * ow)
        .zip(input.par_chunks(h * w))
        .for_each(|(dst, src)| {
            if sx == 1 {
                // Each output row mapped from its input row, vectorised: copying the first to
                // the others took a memmove call per row (bf16 at 13 x 13).
                for (y, out) in dst.chunks_exact_mut(ow).enumerate() {
                    for (d, &v) in out.iter_mut().zip(&src[y / sy * w..(y / sy + 1) * w]) {
                        *d = MaybeUninit::new(map(v));
                    }
                }
                return;
            }
            for (y, row) in src.chunks_exact(w).enumerate() {
                let first = &mut dst[y * sy * ow..(y * sy + 1) * ow];
                for (d, &v) in first.chunks_exact_mut(sx).zip(row) {
                    d.fill(MaybeUninit::new(map(v)));
                }
                let (done, later) = dst[y * sy * ow..(y + 1) * sy * ow].split_at_mut(ow);
                for copy in later.chunks_exact_mut(ow) {
                    copy.copy_from_slice(done);
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::buffers::{BufferPool, recycle};
    use std::sync::Arc;

    fn tensor(dims: [usize; 4], base: f32) -> Tensor<4> {
        let n = dims.iter().product();
        let values: Vec<f32> = (0..n)
            .map(|i| base + (i % 97) as f32 * 0.25 - 7.0)
            .collect();
        Tensor::from_data(TensorData::new(values, dims), &crate::cpu_device())
    }

    fn values(t: Tensor<4>) -> Vec<f32> {
        match t.into_data().try_to_vec::<f32>() {
            Ok(v) => v,
            Err(e) => panic!("{e:?}"),
        }
    }

    #[test]
    fn concat_takes_each_range() {
        let (x, y) = (tensor([2, 3, 3, 4], 0.0), tensor([2, 4, 3, 4], 1000.0));
        let expected = Tensor::cat(vec![x.clone().narrow(1, 1, 2), y.clone()], 1);
        let Ok(got) = concat_channels(vec![(x, 1..3), (y, 0..4)]) else {
            panic!("flex inputs must take the fast path")
        };
        assert_eq!(got.dims(), [2, 6, 3, 4]);
        assert_eq!(values(got), values(expected));
        // Mismatched planes and ranges past the channels fall back.
        let narrow = tensor([1, 1, 3, 4], 0.0).narrow(3, 0, 2);
        assert!(concat_channels(vec![(tensor([1, 1, 3, 4], 0.0), 0..1), (narrow, 0..1)]).is_err());
        assert!(concat_channels(vec![(tensor([1, 2, 3, 4], 0.0), 1..3)]).is_err());
    }

    #[test]
    fn shortcut_equals_the_tensor_sum_owned_or_shared() {
        let dims = [1, 5, 7, 300];
        let (x, a, b) = (tensor(dims, 0.0), tensor(dims, 3.0), tensor(dims, -1.0));
        let expected = values(crate::nn::activate(
            x.clone() + a.clone() + b.clone(),
            Activation::Leaky,
        ));
        // `x` shared (the clone above is dropped only after): added into a new buffer.
        let keep = x.clone();
        let Ok(shared) = shortcut(x, &[a.clone(), b.clone()], Activation::Leaky) else {
            panic!("fast path")
        };
        assert_eq!(values(shared), expected);
        // `x` owned: added in place.
        let Ok(owned) = shortcut(keep, &[a.clone(), b], Activation::Leaky) else {
            panic!("fast path")
        };
        assert_eq!(values(owned), expected);
        assert!(shortcut(tensor([1, 5, 7, 2], 0.0), &[a], Activation::Linear).is_err());
    }

    #[test]
    fn upsample_repeats_each_pixel_scaled() {
        let x = tensor([2, 3, 5, 4], 0.0);
        for (stride, scale) in [(2, 1.0), (3, 0.5)] {
            let expected = values(crate::nn::ops::upsample_nearest_generic(
                x.clone(),
                stride,
                scale,
            ));
            let Ok(got) = upsample_nearest(x.clone(), stride, scale) else {
                panic!("fast path")
            };
            assert_eq!(got.dims(), [2, 3, 5 * stride, 4 * stride]);
            assert_eq!(values(got), expected);
        }
        // A stride of 0, or one whose output size overflows, falls back untouched.
        for stride in [0, usize::MAX / 2] {
            let back = upsample_nearest(x.clone(), stride, 1.0);
            assert_eq!(back.err().map(|t| t.dims()), Some([2, 3, 5, 4]));
        }
    }

    /// bf16 maps: concatenated and upsampled bit for bit as their values are; added in f32
    /// (in the f32 path's order), activated and rounded once; mixed with f32 maps, or an odd
    /// count, they are handed back for the caller to widen.
    #[test]
    fn bf16_maps_concatenate_upsample_and_add_as_their_values() {
        use crate::nn::cpu_maps::{bf16_bits, bf16_value, is_bf16, to_bf16, to_f32};
        let round = |t: Tensor<4>| to_bf16(t).unwrap_or_else(|| panic!("an even f32 map"));
        let (x, y) = (tensor([2, 4, 3, 4], 0.0), tensor([2, 6, 3, 4], 1000.0));
        let (xr, yr) = (to_f32(round(x.clone())), to_f32(round(y.clone())));
        let Ok(want) = concat_channels(vec![(xr.clone(), 1..3), (yr.clone(), 0..6)]) else {
            panic!("f32 maps")
        };
        let Ok(got) = concat_channels(vec![(round(x.clone()), 1..3), (round(y.clone()), 0..6)])
        else {
            panic!("bf16 maps")
        };
        assert!(is_bf16(&got));
        assert_eq!(values(to_f32(got)), values(want));
        assert!(concat_channels(vec![(round(x.clone()), 0..4), (y.clone(), 0..6)]).is_err());
        // Strides 3 (values repeated as bf16) and 2 (each value a whole pair), on an odd width.
        let z = tensor([2, 3, 5, 7], -3.0);
        for (map, stride) in [(&x, 3), (&x, 2), (&z, 2), (&z, 3)] {
            let Ok(up) = upsample_nearest(round(map.clone()), stride, 1.0) else {
                panic!("bf16 map")
            };
            assert!(is_bf16(&up));
            let rounded = to_f32(round(map.clone()));
            let want = crate::nn::ops::upsample_nearest_generic(rounded, stride, 1.0);
            assert_eq!(values(to_f32(up)), values(want), "stride {stride}");
        }
        // A scale other than 1 would round again: left to the caller (which widens).
        assert!(upsample_nearest(round(x.clone()), 2, 0.5).is_err());
        let dims = [1, 6, 5, 40];
        let (a, b, c) = (tensor(dims, 0.3), tensor(dims, 3.1), tensor(dims, -1.7));
        let sums: Vec<f32> = [&a, &b, &c]
            .iter()
            .map(|t| values(to_f32(round((*t).clone()))))
            .reduce(|s, t| s.iter().zip(&t).map(|(s, t)| s + t).collect())
            .unwrap_or_default();
        let want: Vec<f32> = sums
            .iter()
            .map(|&v| bf16_value(bf16_bits(if v > 0.0 { v } else { 0.1 * v })))
            .collect();
        let (ar, others) = (round(a.clone()), vec![round(b.clone()), round(c.clone())]);
        // Shared (a clone kept): into a copy; owned: in place. Both the same values.
        let keep = ar.clone();
        for x in [ar, keep] {
            let Ok(sum) = shortcut(x, &others, Activation::Leaky) else {
                panic!("bf16 maps")
            };
            assert!(is_bf16(&sum));
            assert_eq!(values(to_f32(sum)), want);
        }
        assert!(shortcut(round(a), &[b], Activation::Linear).is_err());
    }

    #[test]
    fn unique_buffers_go_back_to_the_pool_shared_ones_do_not() {
        let pool = Arc::new(BufferPool::new());
        pool.install(|| {
            let shared = tensor([1, 4, 128, 128], 0.0);
            let keep = shared.clone();
            recycle(shared);
            assert_eq!(pool.held().0, 0);
            recycle(keep);
            assert_eq!(pool.held(), (1, 4 * 128 * 128 * 4));
            // And the next large output of a layer reuses it.
            let _ = upsample_nearest(tensor([1, 4, 64, 64], 0.0), 2, 1.0);
            assert_eq!(pool.held().0, 0);
        });
    }
}

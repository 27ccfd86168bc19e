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

/// Floats per parallel task.
const CHUNK: usize = 1 << 16;

/// The f32 slices of `prims`, or `None` when one is not f32 contiguous storage.
fn slices(prims: &[FlexTensor]) -> Option<Vec<&[f32]>> {
    prims.iter().map(|p| p.as_slice::<f32>()).collect()
}

/// Darknet's `[route]`: channels `range_i` of every `[batch, c_i, h, w]` input, concatenated
/// along channels into one buffer, copied in parallel. `Err(inputs)` when an input is not an
/// f32 flex tensor or the batch or plane sizes differ.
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
    let device = first.device();
    let consistent = inputs.iter().all(|(t, r)| {
        let [b, c, th, tw] = t.dims();
        b == batch && th == h && tw == w && r.start <= r.end && r.end <= c && is_flex(t)
    });
    if !consistent {
        return Err(inputs);
    }
    let Some(prims) = inputs
        .iter()
        .map(|(t, _)| flex_primitive(t.clone()))
        .collect::<Option<Vec<_>>>()
    else {
        return Err(inputs);
    };
    let Some(sources) = slices(&prims) else {
        return Err(inputs);
    };
    let plane = h * w;
    let channels: usize = inputs.iter().map(|(_, r)| r.len()).sum();
    let total = batch * channels * plane;
    let mut out = buffer(total);
    {
        // Pieces of at most CHUNK floats, (destination, source), covering the output in order.
        let mut rest: &mut [MaybeUninit<f32>] = &mut out.spare_capacity_mut()[..total];
        let mut pieces = Vec::new();
        for b in 0..batch {
            for ((t, range), src) in inputs.iter().zip(&sources) {
                let start = (b * t.dims()[1] + range.start) * plane;
                let mut src = &src[start..start + range.len() * plane];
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
    // SAFETY: the pieces above cover out[..total] exactly (the ranges' lengths sum to
    // `channels`), and every piece was written.
    unsafe { out.set_len(total) };
    Ok(Tensor::from_data(
        TensorData::new(out, [batch, channels, h, w]),
        &device,
    ))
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
    // Added in place when `x` is the last owner of its buffer, else into a copy.
    let mut sum: Vec<f32> = match owned_floats(p) {
        Ok(v) => v,
        Err(p) => {
            let p = if p.is_contiguous() && p.layout().start_offset() == 0 {
                p
            } else {
                p.to_contiguous()
            };
            let Some(values) = p.as_slice::<f32>() else {
                unreachable!("checked f32 above")
            };
            let mut v = buffer(n);
            v.extend_from_slice(values);
            v
        }
    };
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

/// Nearest-neighbour upsampling by `stride`, times `scale` (darknet `upsample_cpu`), one plane
/// per task. `Err(x)` when `x` is not an f32 flex tensor.
///
/// `[batch, c, h, w]` → `[batch, c, h * stride, w * stride]`.
pub fn upsample_nearest(x: Tensor<4>, stride: usize, scale: f32) -> Result<Tensor<4>, Tensor<4>> {
    let [b, c, h, w] = x.dims();
    if !is_flex(&x) || stride == 0 {
        return Err(x);
    }
    let Some(p) = flex_primitive(x.clone()) else {
        return Err(x);
    };
    let (Some(oh), Some(ow)) = (h.checked_mul(stride), w.checked_mul(stride)) else {
        return Err(x);
    };
    let Some(total) = (b * c).checked_mul(oh).and_then(|n| n.checked_mul(ow)) else {
        return Err(x);
    };
    // Every plane of the output is written from one input plane (see the SAFETY below).
    let Some(input) = p.as_slice::<f32>().and_then(|v| v.get(..b * c * h * w)) else {
        return Err(x);
    };
    if total == 0 {
        return Ok(Tensor::from_data(
            TensorData::new(Vec::<f32>::new(), [b, c, oh, ow]),
            &x.device(),
        ));
    }
    let mut out = buffer(total);
    out.spare_capacity_mut()[..total]
        .par_chunks_mut(oh * ow)
        .zip(input.par_chunks(h * w))
        .for_each(|(dst, src)| {
            for (y, row) in src.chunks_exact(w).enumerate() {
                let first = &mut dst[y * stride * ow..(y * stride + 1) * ow];
                for (d, v) in first.chunks_exact_mut(stride).zip(row) {
                    d.fill(MaybeUninit::new(v * scale));
                }
                let (done, later) = dst[y * stride * ow..(y + 1) * stride * ow].split_at_mut(ow);
                for copy in later.chunks_exact_mut(ow) {
                    copy.copy_from_slice(done);
                }
            }
        });
    // SAFETY: every output plane's rows were written above (`stride` copies of each input row).
    unsafe { out.set_len(total) };
    Ok(Tensor::from_data(
        TensorData::new(out, [b, c, oh, ow]),
        &x.device(),
    ))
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

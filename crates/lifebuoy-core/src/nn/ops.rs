//! Darknet's parameter-free layers on Burn tensors.

use burn::prelude::*;
use burn::tensor::module::max_pool2d;
use burn::tensor::ops::MaxPoolOptions;

use crate::darknet::Activation;

/// darknet max-pooling (`forward_maxpool_layer`): window `size`, strides `[y, x]`, total
/// padding `padding` per axis split as `padding / 2` before and the rest after, padded cells
/// never win (`-FLT_MAX`). Output side `(in + padding - size) / stride + 1`.
///
/// `[batch, c, h, w]` → `[batch, c, h', w']`.
pub fn darknet_max_pool(
    x: Tensor<4>,
    size: usize,
    stride: [usize; 2],
    padding: usize,
) -> Tensor<4> {
    if size == 1 && stride == [1, 1] {
        return x;
    }
    let x = match crate::nn::cpu::max_pool(x, size, stride, padding) {
        Ok(y) => return y,
        Err(x) => widened(x),
    };
    let before = padding / 2;
    let after = padding - before;
    let options = MaxPoolOptions::new([size, size])
        .with_stride(stride)
        .with_padding_pairs([(before, after), (before, after)]);
    max_pool2d(x, options)
}

/// `x` with f32 values (a bf16 map between bf16 layers, see [`crate::Precision::Bf16`], widened
/// exactly; any other tensor as it is).
pub(crate) fn widened<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    #[cfg(feature = "flex")]
    let x = crate::nn::cpu_maps::to_f32(x);
    x
}

/// Nearest-neighbour upsampling by an integer factor, times `scale` (darknet `upsample_cpu`).
///
/// `[batch, c, h, w]` → `[batch, c, h * stride, w * stride]`.
pub fn upsample_nearest(x: Tensor<4>, stride: usize, scale: f32) -> Tensor<4> {
    #[cfg(feature = "flex")]
    let x = match crate::nn::cpu_ops::upsample_nearest(x, stride, scale) {
        Ok(y) => return y,
        Err(x) => x,
    };
    upsample_nearest_generic(widened(x), stride, scale)
}

/// [`upsample_nearest`] in generic tensor operations (any backend).
pub(crate) fn upsample_nearest_generic(x: Tensor<4>, stride: usize, scale: f32) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let y = x
        .reshape([b, c, h, 1, w, 1])
        .expand([b, c, h, stride, w, stride])
        .reshape([b, c, h * stride, w * stride]);
    if scale == 1.0 { y } else { y * scale }
}

/// darknet's reverse upsample (`upsample_cpu` with `forward = 0`): each output pixel is
/// `scale` times the sum of its `stride x stride` input block; trailing rows/columns that do not
/// fill a block are ignored.
///
/// `[batch, c, h, w]` → `[batch, c, h / stride, w / stride]`.
pub fn downsample_sum(x: Tensor<4>, stride: usize, scale: f32) -> Tensor<4> {
    let x = widened(x);
    let [b, c, h, w] = x.dims();
    let (oh, ow) = (h / stride, w / stride);
    let y = x
        .narrow(2, 0, oh * stride)
        .narrow(3, 0, ow * stride)
        .reshape([b, c, oh, stride, ow, stride])
        .sum_dim(5)
        .sum_dim(3)
        .reshape([b, c, oh, ow]);
    if scale == 1.0 { y } else { y * scale }
}

/// Concatenates channel group `group_id` of `groups` of every input (darknet `[route]`).
///
/// Inputs `[batch, c_i, h, w]` → `[batch, sum(c_i / groups), h, w]`.
pub fn route(inputs: Vec<Tensor<4>>, groups: usize, group_id: usize) -> Tensor<4> {
    // bf16 maps are concatenated as they are only with each other.
    #[cfg(feature = "flex")]
    let inputs = if inputs.iter().all(crate::nn::cpu_maps::is_bf16) {
        inputs
    } else {
        inputs.into_iter().map(widened).collect()
    };
    #[cfg(feature = "flex")]
    let inputs = if inputs.len() > 1 || groups > 1 {
        let ranges = inputs
            .into_iter()
            .map(|t| {
                let part = t.dims()[1] / groups.max(1);
                (t, group_id * part..(group_id + 1) * part)
            })
            .collect();
        match crate::nn::cpu_ops::concat_channels(ranges) {
            Ok(y) => return y,
            Err(ranges) => ranges.into_iter().map(|(t, _)| t).collect(),
        }
    } else {
        inputs
    };
    if inputs.len() == 1 && groups == 1 {
        // One whole input: the route is that map, as it is.
        return inputs.into_iter().next().unwrap_or_else(|| unreachable!());
    }
    let inputs: Vec<Tensor<4>> = inputs.into_iter().map(widened).collect();
    let parts: Vec<Tensor<4>> = if groups == 1 {
        inputs
    } else {
        inputs
            .into_iter()
            .map(|t| {
                let part = t.dims()[1] / groups;
                t.narrow(1, group_id * part, part)
            })
            .collect()
    };
    if parts.len() == 1 {
        parts.into_iter().next().unwrap_or_else(|| unreachable!())
    } else {
        Tensor::cat(parts, 1)
    }
}

/// darknet's `[shortcut]` for inputs of one shape: `activation(x + sum(others))`.
///
/// `[batch, c, h, w]` (every input) → `[batch, c, h, w]`.
pub fn shortcut(x: Tensor<4>, others: Vec<Tensor<4>>, activation: Activation) -> Tensor<4> {
    // bf16 maps are added as they are (in f32, the sum rounded) only to each other.
    #[cfg(feature = "flex")]
    let (x, others) =
        if crate::nn::cpu_maps::is_bf16(&x) && others.iter().all(crate::nn::cpu_maps::is_bf16) {
            (x, others)
        } else {
            (widened(x), others.into_iter().map(widened).collect())
        };
    #[cfg(feature = "flex")]
    let x = match crate::nn::cpu_ops::shortcut(x, &others, activation) {
        Ok(y) => return y,
        Err(x) => x,
    };
    let (x, others): (Tensor<4>, Vec<Tensor<4>>) =
        (widened(x), others.into_iter().map(widened).collect());
    let sum = others.into_iter().fold(x, |sum, o| sum + o);
    crate::nn::activate(sum, activation)
}

/// Global average pooling (darknet `[avgpool]`). `[batch, c, h, w]` → `[batch, c, 1, 1]`.
pub fn global_avg_pool(x: Tensor<4>) -> Tensor<4> {
    let x = widened(x);
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h * w]).mean_dim(2).reshape([b, c, 1, 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(data: Vec<f32>, shape: [usize; 4]) -> Tensor<4> {
        Tensor::from_data(TensorData::new(data, shape), &crate::cpu_device())
    }

    fn v(x: Tensor<4>) -> Vec<f32> {
        x.into_data().try_into_vec::<f32>().unwrap()
    }

    #[test]
    fn maxpool_pads_with_minus_infinity_and_splits_padding_like_darknet() {
        // 1x1x3x3 of negative values; size 2 stride 1 padding 1: 0 before, 1 after -> 3x3 out.
        let x = t((1..=9).map(|i| -(i as f32)).collect(), [1, 1, 3, 3]);
        let y = darknet_max_pool(x, 2, [1, 1], 1);
        assert_eq!(y.dims(), [1, 1, 3, 3]);
        assert_eq!(v(y), vec![-1., -2., -3., -4., -5., -6., -7., -8., -9.]);
        // SPP style: size 5 stride 1 padding 4 keeps the size, window centred.
        let x = t((0..25).map(|i| i as f32).collect(), [1, 1, 5, 5]);
        let y = v(darknet_max_pool(x, 5, [1, 1], 4));
        assert_eq!(y[0], 12.0); // rows 0..2, cols 0..2 -> max 2*5+2
        assert_eq!(y[24], 24.0);
        // size 2 stride 2 on odd input: darknet gives (5 + 1 - 2) / 2 + 1 = 3.
        let x = t((0..25).map(|i| i as f32).collect(), [1, 1, 5, 5]);
        let y = darknet_max_pool(x, 2, [2, 2], 1);
        assert_eq!(y.dims(), [1, 1, 3, 3]);
        assert_eq!(v(y), vec![6., 8., 9., 16., 18., 19., 21., 23., 24.]);
    }

    #[test]
    fn upsample_repeats_pixels() {
        let y = upsample_nearest(t(vec![1., 2., 3., 4.], [1, 1, 2, 2]), 3, 0.5);
        assert_eq!(y.dims(), [1, 1, 6, 6]);
        let y = v(y);
        assert_eq!(&y[0..6], &[0.5, 0.5, 0.5, 1.0, 1.0, 1.0]);
        assert_eq!(&y[30..36], &[1.5, 1.5, 1.5, 2.0, 2.0, 2.0]);
    }

    #[test]
    fn downsample_sums_blocks() {
        let y = downsample_sum(t((0..25).map(|i| i as f32).collect(), [1, 1, 5, 5]), 2, 1.0);
        assert_eq!(y.dims(), [1, 1, 2, 2]);
        assert_eq!(v(y), vec![12., 20., 52., 60.]);
    }

    #[test]
    fn route_takes_the_group_of_each_input() {
        let a = t((0..4).map(|i| i as f32).collect(), [1, 4, 1, 1]);
        let b = t((10..12).map(|i| i as f32).collect(), [1, 2, 1, 1]);
        assert_eq!(
            v(route(vec![a.clone(), b.clone()], 2, 1)),
            vec![2., 3., 11.]
        );
        assert_eq!(v(route(vec![a, b], 1, 0)), vec![0., 1., 2., 3., 10., 11.]);
    }

    #[test]
    fn avg_pool_is_the_mean() {
        let y = global_avg_pool(t(vec![1., 2., 3., 6., 10., 20., 30., 60.], [1, 2, 2, 2]));
        assert_eq!(v(y), vec![3.0, 30.0]);
    }
}

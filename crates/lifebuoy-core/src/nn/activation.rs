//! Darknet's activation functions (`src/activations.c`) on Burn tensors.

use burn::tensor::Tensor;
use burn::tensor::activation::{leaky_relu, relu, sigmoid};

use crate::darknet::Activation;
use crate::nn::cpu;

/// Above this input Mish is the identity in f32 (darknet's softplus threshold is 20, where
/// `tanh(softplus(x))` already rounds to 1).
const MISH_CLAMP: f32 = 20.0;

/// Applies `activation` element-wise. Shapes: any `[..]` in, same shape out.
///
/// Mish uses the single-exponential form `x * n / (n + 2)` with `n = e^x (e^x + 2)`, which equals
/// darknet's `x * tanh(softplus(x))` (`tanh(ln(1 + e^x)) = ((1+e^x)^2 - 1) / ((1+e^x)^2 + 1)`)
/// and is several times faster than composing `softplus` and `tanh`.
///
/// On the flex CPU backend, Mish, logistic and swish run as one fused in-place pass
/// (the crate-private fused kernels); elsewhere they are composed from tensor operations.
pub fn activate<const D: usize>(x: Tensor<D>, activation: Activation) -> Tensor<D> {
    let x = crate::nn::ops::widened(x);
    let fused = match activation {
        Activation::Mish => Some(cpu::mish_slice as fn(&mut [f32])),
        Activation::Logistic => Some(cpu::logistic_slice as fn(&mut [f32])),
        Activation::Swish => Some(cpu::swish_slice as fn(&mut [f32])),
        _ => None,
    };
    let x = match fused {
        Some(kernel) => match cpu::map_in_place(x, kernel) {
            Ok(y) => return y,
            Err(x) => x,
        },
        None => x,
    };
    composed(x, activation)
}

/// `activate` from tensor operations only (any backend).
pub fn composed<const D: usize>(x: Tensor<D>, activation: Activation) -> Tensor<D> {
    match activation {
        Activation::Linear => x,
        Activation::Leaky => leaky_relu(x, 0.1),
        Activation::Relu => relu(x),
        Activation::Logistic => sigmoid(x),
        Activation::Mish => {
            let e = x.clone().clamp_max(MISH_CLAMP).exp();
            let n = e.clone() * (e + 2.0);
            x * n.clone() / (n + 2.0)
        }
        Activation::Swish => x.clone() * sigmoid(x),
        Activation::Tanh => x.tanh(),
        Activation::Relu6 => x.clamp(0.0, 6.0),
        Activation::Elu => {
            let positive = x.clone().greater_elem(0.0);
            let negative = x.clone().exp() - 1.0;
            negative.mask_where(positive, x)
        }
        Activation::Selu => {
            // darknet: (x >= 0) * 1.0507 * x + (x < 0) * 1.0507 * 1.6732 * (exp(x) - 1)
            let positive = x.clone().greater_equal_elem(0.0);
            let negative = (x.clone().exp() - 1.0) * (1.0507 * 1.6732);
            negative.mask_where(positive, x * 1.0507)
        }
        Activation::HardMish => {
            // darknet: x > 0 ? x : (x > -2 ? x * x / 2 + x : 0)
            let positive = x.clone().greater_elem(0.0);
            let middle = x.clone().greater_elem(-2.0);
            let quadratic = x.clone() * x.clone() / 2.0 + x.clone();
            let below = quadratic.mask_where(middle.bool_not(), x.zeros_like());
            below.mask_where(positive, x)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn reference(a: Activation, x: f32) -> f32 {
        match a {
            Activation::Linear => x,
            Activation::Leaky => {
                if x > 0.0 {
                    x
                } else {
                    0.1 * x
                }
            }
            Activation::Relu => x.max(0.0),
            Activation::Logistic => 1.0 / (1.0 + (-x).exp()),
            Activation::Mish => {
                let sp = if x > 20.0 {
                    x
                } else if x < -20.0 {
                    x.exp()
                } else {
                    x.exp().ln_1p()
                };
                x * sp.tanh()
            }
            Activation::Swish => x / (1.0 + (-x).exp()),
            Activation::Tanh => x.tanh(),
            Activation::Relu6 => x.clamp(0.0, 6.0),
            Activation::Elu => {
                if x > 0.0 {
                    x
                } else {
                    x.exp() - 1.0
                }
            }
            Activation::Selu => {
                if x >= 0.0 {
                    1.0507 * x
                } else {
                    1.0507 * 1.6732 * (x.exp() - 1.0)
                }
            }
            Activation::HardMish => {
                if x > 0.0 {
                    x
                } else if x > -2.0 {
                    x * x / 2.0 + x
                } else {
                    0.0
                }
            }
        }
    }

    #[test]
    fn activations_match_darknet_formulas() {
        let device = crate::cpu_device();
        let xs: Vec<f32> = (-400..=400)
            .map(|i| i as f32 * 0.25)
            .chain([1e4, -1e4, 88.0, 89.0])
            .collect();
        let all = [
            Activation::Linear,
            Activation::Leaky,
            Activation::Relu,
            Activation::Logistic,
            Activation::Mish,
            Activation::Swish,
            Activation::Tanh,
            Activation::Relu6,
            Activation::Elu,
            Activation::Selu,
            Activation::HardMish,
        ];
        for a in all {
            let t = Tensor::<1>::from_data(TensorData::new(xs.clone(), [xs.len()]), &device);
            let fused = activate(t.clone(), a)
                .into_data()
                .try_into_vec::<f32>()
                .unwrap();
            let got = composed(t, a).into_data().try_into_vec::<f32>().unwrap();
            for (x, (f, c)) in xs.iter().zip(fused.iter().zip(&got)) {
                assert!(
                    (f - c).abs() <= 2e-6 * c.abs().max(1.0),
                    "{a:?}({x}): fused {f} vs composed {c}"
                );
            }
            for (x, y) in xs.iter().zip(got) {
                let want = reference(a, *x);
                assert!(y.is_finite(), "{a:?}({x}) = {y}");
                assert!(
                    (y - want).abs() <= 2e-6 * want.abs().max(1.0),
                    "{a:?}({x}) = {y}, want {want}"
                );
            }
        }
    }
}

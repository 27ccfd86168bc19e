//! Deterministic random darknet weights, for tests and benchmarks without a trained model.
//!
//! The same stream is implemented in `tools/gen_opencv_fixtures.py`, so a Python reference
//! (OpenCV's darknet importer) and this library can run the same multi-hundred-megabyte model
//! without committing it: both generate it from a seed and compare a hash of the bytes.
//!
//! Draw `k` of a stream with seed `s` is SplitMix64 of `s + (k + 1) * 0x9E3779B97F4A7C15`,
//! whose top 24 bits give `u = bits / 2^24` in `[0, 1)` (exact in `f32` and `f64`). Per conv
//! layer, in darknet order, drawing consecutively from one stream:
//! - `biases[f] = 0.1 (2u - 1)`;
//! - with batch norm: `g[f] = u`, `rolling_mean[f] = 0.1 (2u - 1)`, `rolling_variance[f] =
//!   100 + 100 u`, and `scales[f] = sqrt(variance) * gain * (0.9 + 0.2 g) / sqrt(m)`;
//! - `weights[i] = (2u - 1) sqrt(3 / fan_in)` (variance `1 / fan_in`),
//!
//! where `gain` is `1.41` after leaky/relu, `1.49` after mish (`1 / sqrt(E[act(x)^2])` for
//! `x ~ N(0, 1)`), 1 otherwise, and `m` is the estimated mean square of the layer's input.
//! This is a data-free batch-norm calibration: the variances sit far above darknet's (1e-5)
//! and OpenCV's (1e-6) batch-norm epsilon, so the epsilon does not matter, and the folded
//! kernel `gain / sqrt(m)` brings every conv's output back to a mean square of about one, so
//! activations of a deep random net stay of order one instead of growing through the
//! residual sums (without it, yolov4's reach 1e5). The estimate `m` is propagated through the
//! layers: 1 for the input and after a batch-normalised conv; unchanged through a conv without
//! batch norm, pooling, dropout and yolo; sums for shortcuts; the channel-weighted mean for
//! routes; times `scale^2` for upsampling; the product for scale_channels.
//! All arithmetic is in `f64`, rounded to `f32` once.

use crate::{Activation, ConvWeights, LayerKind, NetworkSpec, WeightsHeader, write_weights};

/// SplitMix64's increment: the golden ratio in 64 bits.
const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function (Stafford's "Mix13" finaliser).
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Counter-based SplitMix64: draw `k` of the stream `seed`, the `k + 1`-th output of
/// [`SplitMix64::new`]`(seed)`.
pub fn splitmix64(seed: u64, k: u64) -> u64 {
    mix(seed.wrapping_add(k.wrapping_add(1).wrapping_mul(GOLDEN_GAMMA)))
}

/// SplitMix64 (Steele, Lea & Flood, 2014; the generator of `java.util.SplittableRandom`): a
/// 64-bit state advanced by the golden-ratio increment and a two-multiply finaliser, on `u64`
/// arithmetic only, so a seed gives the same stream on every platform. Not cryptographic; the
/// project's one PRNG (random weights, data set shuffles, benchmark inputs).
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        mix(self.state)
    }

    /// A value in `0..n` (`n > 0`) by Lemire's multiply-shift (bias below `n / 2^64`).
    pub fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// A uniform value in `[0, 1)` with 53 random bits.
    pub fn unit_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Draw `k` of stream `seed` as a uniform `[0, 1)` value with 24 random bits.
pub fn uniform(seed: u64, k: u64) -> f64 {
    (splitmix64(seed, k) >> 40) as f64 / 16_777_216.0
}

/// `len` uniform `[0, 1)` values of stream `seed` as `f32` (e.g. a random input image).
pub fn uniform_f32(seed: u64, len: usize) -> Vec<f32> {
    (0..len as u64).map(|k| uniform(seed, k) as f32).collect()
}

fn gain(activation: Activation) -> f64 {
    match activation {
        Activation::Leaky | Activation::Relu => 1.41,
        Activation::Mish => 1.49,
        _ => 1.0,
    }
}

/// The conv layers' parameters of `spec`, drawn from stream `seed` as documented above.
pub fn random_conv_weights(spec: &NetworkSpec, seed: u64) -> Vec<ConvWeights> {
    let mut k = 0u64;
    let mut draw = |n: usize, f: &dyn Fn(f64) -> f64| -> Vec<f64> {
        let v = (0..n as u64).map(|i| f(uniform(seed, k + i))).collect();
        k += n as u64;
        v
    };
    let to_f32 = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let mut out = Vec::new();
    let mut mean_square: Vec<f64> = Vec::with_capacity(spec.layers.len());
    for layer in &spec.layers {
        let input_ms = if layer.index == 0 {
            1.0
        } else {
            mean_square[layer.index - 1]
        };
        let ms = match &layer.kind {
            LayerKind::Conv(c) if c.batch_normalize => 1.0,
            LayerKind::Shortcut(s) => s.from.iter().fold(input_ms, |acc, &j| acc + mean_square[j]),
            LayerKind::Route(r) => {
                let (sum, channels) = r.layers.iter().fold((0.0, 0.0), |(s, c), &j| {
                    let cj = spec.layers[j].output.c as f64;
                    (s + cj * mean_square[j], c + cj)
                });
                sum / channels
            }
            LayerKind::Upsample(u) => input_ms * f64::from(u.scale) * f64::from(u.scale),
            LayerKind::ScaleChannels(s) => input_ms * mean_square[s.from],
            _ => input_ms,
        };
        mean_square.push(ms);
        let LayerKind::Conv(conv) = &layer.kind else {
            continue;
        };
        let n = conv.filters;
        let biases = draw(n, &|u| 0.1 * (2.0 * u - 1.0));
        let batch_norm = if conv.batch_normalize {
            let g = draw(n, &|u| u);
            let mean = draw(n, &|u| 0.1 * (2.0 * u - 1.0));
            let var = draw(n, &|u| 100.0 + 100.0 * u);
            let norm = gain(conv.activation) / input_ms.sqrt();
            let scales: Vec<f64> = g
                .iter()
                .zip(&var)
                .map(|(g, v)| v.sqrt() * norm * (0.9 + 0.2 * g))
                .collect();
            Some((to_f32(&scales), to_f32(&mean), to_f32(&var)))
        } else {
            None
        };
        let fan_in = (layer.input.c / conv.groups * conv.size * conv.size) as f64;
        let bound = (3.0 / fan_in).sqrt();
        let kernel = draw(conv.kernel_len(layer.input.c), &|u| (2.0 * u - 1.0) * bound);
        out.push(ConvWeights {
            layer: layer.index,
            biases: to_f32(&biases),
            batch_norm,
            kernel: to_f32(&kernel),
        });
    }
    out
}

/// A complete `.weights` file (header 0.2.5, `seen = 0`) for `spec` from stream `seed`.
pub fn random_weights_file(spec: &NetworkSpec, seed: u64) -> Vec<u8> {
    write_weights(&WeightsHeader::current(0), &random_conv_weights(spec, seed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_the_reference_values() {
        // SplitMix64 with state 0: the first outputs of Vigna's reference implementation.
        assert_eq!(splitmix64(0, 0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(0, 1), 0x6E78_9E6A_A1B9_65F4);
        assert!((0..1000).all(|k| (0.0..1.0).contains(&uniform(7, k))));
        // The stateful generator is the same stream.
        let mut rng = SplitMix64::new(7);
        assert!((0..100).all(|k| rng.next_u64() == splitmix64(7, k)));
        assert!((0..1000).all(|_| rng.below(10) < 10 && (0.0..1.0).contains(&rng.unit_f64())));
    }

    #[test]
    fn file_has_the_exact_size() {
        let spec = NetworkSpec::from_cfg("[net]\nwidth=8\nheight=8\nchannels=3\n[convolutional]\nbatch_normalize=1\nfilters=4\nsize=3\npad=1\nactivation=mish\n").unwrap();
        let bytes = random_weights_file(&spec, 1);
        assert_eq!(bytes.len() as u64, crate::weights::expected_len(&spec, 20));
    }
}

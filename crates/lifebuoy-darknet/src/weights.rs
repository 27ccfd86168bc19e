//! Darknet `.weights` files: header, exact size check, per-layer float arrays, batch-norm folding.
//!
//! Layout (AlexeyAB `src/parser.c`, `load_weights_upto` and `load_convolutional_weights`):
//! `int32 major, int32 minor, int32 revision`, then `seen` as a `uint64` when
//! `major * 10 + minor >= 2 && major < 1000 && minor < 1000`, else as a `uint32`; then, for every
//! `[convolutional]` layer in cfg order, little-endian `f32` arrays: `biases[filters]`, and if
//! `batch_normalize=1` `scales[filters]`, `rolling_mean[filters]`, `rolling_variance[filters]`;
//! then `weights[filters][in_channels / groups][size][size]`. No other supported layer type
//! carries weights. See `weights-format.md` at the repository root.
//!
//! The expected length is computed from the cfg and compared with the file length *before* any
//! layer is read, so a short, long or lying file is rejected without allocating for it.
// Parses input-derived data: no indexing that could panic (see HOSTILE_INPUTS.md).
#![cfg_attr(not(test), deny(clippy::indexing_slicing))]

use std::io::Read;

use crate::error::WeightsError;
use crate::layers::{ConvSpec, LayerKind, NetworkSpec};

/// The epsilon darknet adds to the rolling variance when it folds batch norm into the
/// convolution (AlexeyAB `fuse_conv_batchnorm`: `sqrt(rolling_variance + .00001)`).
pub const BATCH_NORM_EPSILON: f64 = 1e-5;

/// The weights file header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WeightsHeader {
    /// Major version (0 in every darknet release).
    pub major: i32,
    /// Minor version (2 since 2017).
    pub minor: i32,
    /// Revision.
    pub revision: i32,
    /// Images seen in training.
    pub seen: u64,
}

impl WeightsHeader {
    /// Header for files this library writes: version 0.2.5, as current darknet writes.
    pub fn current(seen: u64) -> Self {
        Self {
            major: 0,
            minor: 2,
            revision: 5,
            seen,
        }
    }

    /// Whether `seen` is stored in 8 bytes (darknet's rule).
    pub fn wide_seen(major: i32, minor: i32) -> bool {
        i64::from(major) * 10 + i64::from(minor) >= 2 && major < 1000 && minor < 1000
    }

    /// Header length in bytes: 20 or 16.
    pub fn len(&self) -> usize {
        if Self::wide_seen(self.major, self.minor) {
            20
        } else {
            16
        }
    }

    /// Always false: a header has at least 16 bytes.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Parses the header from the start of `bytes`.
    pub fn parse(bytes: &[u8]) -> Result<Self, WeightsError> {
        let too_short = |needed: u64| WeightsError::ShortHeader {
            len: bytes.len() as u64,
            needed,
        };
        let int = |i: usize| -> Result<i32, WeightsError> {
            let b: [u8; 4] = bytes
                .get(4 * i..4 * i + 4)
                .and_then(|s| s.try_into().ok())
                .ok_or(too_short(16))?;
            Ok(i32::from_le_bytes(b))
        };
        let (major, minor, revision) = (int(0)?, int(1)?, int(2)?);
        if !(0..1000).contains(&major) || !(0..1000).contains(&minor) || revision < 0 {
            return Err(WeightsError::BadHeader {
                major,
                minor,
                revision,
            });
        }
        let seen = if Self::wide_seen(major, minor) {
            let b: [u8; 8] = bytes
                .get(12..20)
                .and_then(|s| s.try_into().ok())
                .ok_or(too_short(20))?;
            u64::from_le_bytes(b)
        } else {
            u64::from(u32::from_le_bytes(
                bytes
                    .get(12..16)
                    .and_then(|s| s.try_into().ok())
                    .ok_or(too_short(16))?,
            ))
        };
        Ok(Self {
            major,
            minor,
            revision,
            seen,
        })
    }

    /// The header's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(20);
        out.extend_from_slice(&self.major.to_le_bytes());
        out.extend_from_slice(&self.minor.to_le_bytes());
        out.extend_from_slice(&self.revision.to_le_bytes());
        if Self::wide_seen(self.major, self.minor) {
            out.extend_from_slice(&self.seen.to_le_bytes());
        } else {
            out.extend_from_slice(&(self.seen as u32).to_le_bytes());
        }
        out
    }
}

/// One convolution's parameters as stored in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvWeights {
    /// Darknet layer index.
    pub layer: usize,
    /// `biases[filters]` (darknet stores the batch-norm shift here when BN is on).
    pub biases: Vec<f32>,
    /// `(scales, rolling_mean, rolling_variance)`, each `[filters]`, when `batch_normalize=1`.
    pub batch_norm: Option<(Vec<f32>, Vec<f32>, Vec<f32>)>,
    /// `weights[filters][in_channels / groups][size][size]` (OIHW).
    pub kernel: Vec<f32>,
}

/// A convolution with batch norm folded in: `y = kernel * x + bias`.
#[derive(Debug, Clone, PartialEq)]
pub struct FoldedConv {
    /// OIHW kernel, `[filters][in_channels / groups][size][size]`.
    pub kernel: Vec<f32>,
    /// `[filters]`.
    pub bias: Vec<f32>,
}

impl ConvWeights {
    /// Folds batch norm into the kernel and bias exactly as AlexeyAB's `fuse_conv_batchnorm`
    /// (in `f64`, rounded to `f32` at the end): `bias' = bias - scale * mean / sqrt(var + 1e-5)`,
    /// `kernel' = kernel * scale / sqrt(var + 1e-5)`.
    pub fn fold(self) -> FoldedConv {
        let Some((scales, means, variances)) = self.batch_norm else {
            return FoldedConv {
                kernel: self.kernel,
                bias: self.biases,
            };
        };
        let filters = self.biases.len();
        let per_filter = (self.kernel.len() / filters.max(1)).max(1);
        let mut kernel = self.kernel;
        let mut bias = self.biases;
        // Filter by filter; arrays shorter than `filters` (only possible for a hand-built
        // `ConvWeights`) leave the rest unfolded instead of panicking.
        let per_channel = bias.iter_mut().zip(&scales).zip(&means).zip(&variances);
        for ((((b, &scale), &mean), &variance), filter) in
            per_channel.zip(kernel.chunks_mut(per_filter))
        {
            let denom = (f64::from(variance) + BATCH_NORM_EPSILON).sqrt();
            *b = (f64::from(*b) - f64::from(scale) * f64::from(mean) / denom) as f32;
            let factor = f64::from(scale) / denom;
            for w in filter {
                *w = (f64::from(*w) * factor) as f32;
            }
        }
        FoldedConv { kernel, bias }
    }
}

/// Expected byte length of a weights file with this header length for `spec`.
pub fn expected_len(spec: &NetworkSpec, header_len: usize) -> u64 {
    (header_len as u64).saturating_add(spec.parameter_count().saturating_mul(4))
}

/// Reads a weights stream of known total length conv layer by conv layer, in the order of a
/// [`NetworkSpec`]. The header is read and the total length checked against the cfg when the
/// reader is created, before any layer is read; each [`ConvWeightsReader::next_conv`] then
/// reads and validates one layer, so at most one layer's raw floats are held at a time.
pub struct ConvWeightsReader<'s, R: Read> {
    spec: &'s NetworkSpec,
    reader: R,
    header: WeightsHeader,
    file_len: u64,
    expected_len: u64,
    offset: u64,
    /// Index into `spec.layers` of the next layer to look at.
    next_layer: usize,
}

impl<'s, R: Read> ConvWeightsReader<'s, R> {
    /// Reads the header and checks the file length against the cfg.
    pub fn new(spec: &'s NetworkSpec, mut reader: R, file_len: u64) -> Result<Self, WeightsError> {
        let mut head = [0u8; 20];
        let first = read_up_to(&mut reader, &mut head[..16]);
        if first < 16 {
            return Err(WeightsError::ShortHeader {
                len: file_len.min(first as u64),
                needed: 16,
            });
        }
        let major = i32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let minor = i32::from_le_bytes([head[4], head[5], head[6], head[7]]);
        let wide = WeightsHeader::wide_seen(major, minor);
        if wide {
            let got = read_up_to(&mut reader, &mut head[16..20]);
            if got < 4 {
                return Err(WeightsError::ShortHeader {
                    len: 16 + got as u64,
                    needed: 20,
                });
            }
        }
        let header = WeightsHeader::parse(if wide { &head } else { &head[..16] })?;
        let expected = expected_len(spec, header.len());
        if file_len > expected {
            let excess = file_len - expected;
            return Err(WeightsError::TrailingBytes {
                excess,
                excess_floats: excess / 4,
                file_len,
                expected_len: expected,
            });
        }
        if file_len < expected {
            // Name the layer where the data runs out, before reading any of it.
            let mut offset = header.len() as u64;
            for layer in &spec.layers {
                let needed = (layer.parameter_count() as u64).saturating_mul(4);
                if needed > 0 && offset.saturating_add(needed) > file_len {
                    return Err(WeightsError::Truncated {
                        layer: layer.index,
                        kind: layer.kind.short_name().into(),
                        line: layer.line,
                        offset,
                        needed,
                        available: file_len.saturating_sub(offset),
                        file_len,
                        expected_len: expected,
                    });
                }
                offset = offset.saturating_add(needed);
            }
        }
        Ok(Self {
            spec,
            reader,
            header,
            file_len,
            expected_len: expected,
            offset: header.len() as u64,
            next_layer: 0,
        })
    }

    /// The file header.
    pub fn header(&self) -> WeightsHeader {
        self.header
    }

    /// Reads the next conv layer's parameters. Errors if the cfg has no further conv layer, if
    /// `expected` (the block the caller is building) differs from it, or if data runs out.
    pub fn next_conv(
        &mut self,
        expected: Option<(&ConvSpec, usize)>,
    ) -> Result<(usize, ConvWeights), WeightsError> {
        let layers = &self.spec.layers;
        let next = layers
            .iter()
            .enumerate()
            .skip(self.next_layer)
            .find_map(|(i, layer)| match &layer.kind {
                LayerKind::Conv(conv) => Some((i, layer, conv)),
                _ => None,
            });
        let Some((position, layer, conv)) = next else {
            self.next_layer = layers.len();
            return Err(WeightsError::Mismatch {
                layer: self.next_layer,
                message: "the network asks for more conv layers than the cfg has".into(),
            });
        };
        self.next_layer = position;
        if let Some((want, in_c)) = expected
            && (want != conv || in_c != layer.input.c)
        {
            return Err(WeightsError::Mismatch {
                layer: layer.index,
                message: format!(
                    "the network builds {want:?} on {in_c} channels, the cfg has {conv:?} on {}",
                    layer.input.c
                ),
            });
        }
        self.next_layer += 1;
        let needed = (layer.parameter_count() as u64).saturating_mul(4);
        let (index, line, offset) = (layer.index, layer.line, self.offset);
        let expected_len = self.expected_len;
        let truncated = |available: u64, file_len: u64| WeightsError::Truncated {
            layer: index,
            kind: "conv".into(),
            line,
            offset,
            needed,
            available,
            file_len,
            expected_len,
        };
        let available = self.file_len.saturating_sub(offset);
        if available < needed {
            return Err(truncated(available, self.file_len));
        }
        let n = conv.filters;
        let reader = &mut self.reader;
        // Bytes of this layer read so far: if the stream ends before its announced length,
        // the error says where it really ended.
        let mut consumed = 0u64;
        let mut read = |count: usize, what: &'static str| -> Result<Vec<f32>, WeightsError> {
            let v = read_f32s(reader, count).map_err(|delivered| {
                let available = consumed.saturating_add(delivered);
                truncated(available, offset.saturating_add(available))
            })?;
            consumed = consumed.saturating_add(4 * v.len() as u64);
            if let Some((position, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(WeightsError::NonFinite {
                    layer: index,
                    line,
                    what,
                    position,
                    value,
                });
            }
            Ok(v)
        };
        let biases = read(n, "biases")?;
        let batch_norm = if conv.batch_normalize {
            let scales = read(n, "scales")?;
            let mean = read(n, "rolling_mean")?;
            let var = read(n, "rolling_variance")?;
            if let Some((position, &value)) = var.iter().enumerate().find(|(_, v)| **v < 0.0) {
                return Err(WeightsError::NegativeVariance {
                    layer: index,
                    line,
                    position,
                    value,
                });
            }
            Some((scales, mean, var))
        } else {
            None
        };
        let kernel = read(conv.kernel_len(layer.input.c), "weights")?;
        self.offset = self.offset.saturating_add(needed);
        Ok((
            layer.input.c,
            ConvWeights {
                layer: index,
                biases,
                batch_norm,
                kernel,
            },
        ))
    }

    /// Checks that every conv layer of the cfg was read.
    pub fn finish(self) -> Result<WeightsHeader, WeightsError> {
        let unused = self
            .spec
            .layers
            .iter()
            .skip(self.next_layer)
            .find(|layer| matches!(layer.kind, LayerKind::Conv(_)));
        if let Some(layer) = unused {
            return Err(WeightsError::Mismatch {
                layer: layer.index,
                message: "the network did not use every conv layer of the cfg".into(),
            });
        }
        Ok(self.header)
    }
}

/// Reads every conv layer of `spec` from a weights stream of known total length, handing each
/// to `sink` with its input channel count (so at most one layer's raw floats are held).
pub fn read_conv_weights<R: Read>(
    spec: &NetworkSpec,
    reader: R,
    file_len: u64,
    mut sink: impl FnMut(&ConvSpec, usize, ConvWeights) -> Result<(), WeightsError>,
) -> Result<WeightsHeader, WeightsError> {
    let mut r = ConvWeightsReader::new(spec, reader, file_len)?;
    for layer in &spec.layers {
        if let LayerKind::Conv(conv) = &layer.kind {
            let (in_c, w) = r.next_conv(None)?;
            sink(conv, in_c, w)?;
        }
    }
    r.finish()
}

fn read_up_to<R: Read>(reader: &mut R, buf: &mut [u8]) -> usize {
    let mut filled = 0;
    while let Some(rest) = buf.get_mut(filled..).filter(|rest| !rest.is_empty()) {
        match reader.read(rest) {
            Ok(0) => break,
            Ok(k) => filled += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    filled
}

/// Bytes read per step by [`read_f32s`].
const READ_CHUNK: usize = 1 << 20;

/// Reads `count` little-endian floats, or fails with the number of bytes the stream delivered
/// before it ended (or failed). Memory grows with the bytes the stream really delivers (one
/// [`READ_CHUNK`] at a time), not with `count`: a stream that ends early, whatever length its
/// caller claimed, costs at most what it held plus one chunk.
fn read_f32s<R: Read>(reader: &mut R, count: usize) -> Result<Vec<f32>, u64> {
    let mut out = Vec::with_capacity(count.min(READ_CHUNK / 4));
    let mut buf = Vec::new();
    let mut left = count;
    let mut delivered = 0u64;
    while left > 0 {
        let n = left.min(READ_CHUNK / 4);
        buf.resize(4 * n, 0u8);
        let got = read_up_to(reader, &mut buf);
        delivered = delivered.saturating_add(got as u64);
        if got < buf.len() {
            return Err(delivered);
        }
        out.extend(
            buf.as_chunks::<4>()
                .0
                .iter()
                .map(|c| f32::from_le_bytes(*c)),
        );
        left -= n;
    }
    Ok(out)
}

/// Serialises parameters in darknet order (used to write test fixtures and random models).
pub fn write_weights(header: &WeightsHeader, layers: &[ConvWeights]) -> Vec<u8> {
    let mut out = header.to_bytes();
    for l in layers {
        let mut put = |v: &[f32]| {
            v.iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes()))
        };
        put(&l.biases);
        if let Some((s, m, v)) = &l.batch_norm {
            put(s);
            put(m);
            put(v);
        }
        put(&l.kernel);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const CFG: &str = "[net]\nwidth=8\nheight=8\nchannels=3\n\n[convolutional]\nbatch_normalize=1\nfilters=4\nsize=3\nstride=1\npad=1\nactivation=leaky\n\n[convolutional]\nfilters=2\nsize=1\nactivation=linear\n";

    fn spec() -> NetworkSpec {
        NetworkSpec::from_cfg(CFG).unwrap()
    }

    fn layers() -> Vec<ConvWeights> {
        vec![
            ConvWeights {
                layer: 0,
                biases: vec![0.1, 0.2, 0.3, 0.4],
                batch_norm: Some((
                    vec![1.0, 2.0, 0.5, 1.5],
                    vec![0.0, 0.5, -0.5, 1.0],
                    vec![1.0, 4.0, 0.25, 2.0],
                )),
                kernel: (0..4 * 3 * 9).map(|i| i as f32 * 0.01).collect(),
            },
            ConvWeights {
                layer: 1,
                biases: vec![1.0, -1.0],
                batch_norm: None,
                kernel: (0..8).map(|i| i as f32).collect(),
            },
        ]
    }

    fn read_all(bytes: &[u8]) -> Result<(WeightsHeader, Vec<ConvWeights>), WeightsError> {
        let mut got = Vec::new();
        let h = read_conv_weights(&spec(), bytes, bytes.len() as u64, |_, _, w| {
            got.push(w);
            Ok(())
        })?;
        Ok((h, got))
    }

    #[test]
    fn round_trips_and_counts_bytes() {
        let bytes = write_weights(&WeightsHeader::current(12345), &layers());
        // 20 header + 4 * (4 biases + 12 bn + 108 kernel + 2 biases + 8 kernel)
        assert_eq!(bytes.len(), 20 + 4 * (4 + 12 + 108 + 2 + 8));
        assert_eq!(expected_len(&spec(), 20), bytes.len() as u64);
        let (h, got) = read_all(&bytes).unwrap();
        assert_eq!(h.seen, 12345);
        assert_eq!(got, layers());
    }

    #[test]
    fn narrow_seen_for_old_versions() {
        let header = WeightsHeader {
            major: 0,
            minor: 1,
            revision: 0,
            seen: 7,
        };
        let bytes = write_weights(&header, &layers());
        assert_eq!(header.len(), 16);
        let (h, _) = read_all(&bytes).unwrap();
        assert_eq!(h, header);
    }

    #[test]
    fn fold_matches_closed_form() {
        let folded = layers().remove(0).fold();
        for f in 0..4 {
            let (s, m, v) = (
                [1.0, 2.0, 0.5, 1.5][f],
                [0.0, 0.5, -0.5, 1.0][f],
                [1.0f64, 4.0, 0.25, 2.0][f],
            );
            let d = (v + 1e-5).sqrt();
            let b = [0.1f32, 0.2, 0.3, 0.4][f];
            assert!((f64::from(folded.bias[f]) - (f64::from(b) - s * m / d)).abs() < 1e-6);
            let k0 = (f * 27) as f64 * 0.01;
            assert!((f64::from(folded.kernel[f * 27]) - k0 * s / d).abs() < 1e-6);
        }
    }

    #[test]
    fn short_long_and_lying_files_are_rejected() {
        let bytes = write_weights(&WeightsHeader::current(0), &layers());
        assert!(matches!(
            read_all(&[]),
            Err(WeightsError::ShortHeader { .. })
        ));
        assert!(matches!(
            read_all(&bytes[..10]),
            Err(WeightsError::ShortHeader { .. })
        ));
        // Cut inside layer 1: the error names layer 1 and cfg line 14.
        match read_all(&bytes[..bytes.len() - 4]) {
            Err(WeightsError::Truncated {
                layer: 1,
                line: 14,
                needed: 40,
                available: 36,
                ..
            }) => {}
            other => panic!("{other:?}"),
        }
        match read_all(&bytes[..30]) {
            Err(WeightsError::Truncated { layer: 0, .. }) => {}
            other => panic!("{other:?}"),
        }
        let mut long = bytes.clone();
        long.extend_from_slice(&[0; 8]);
        assert_eq!(
            read_all(&long).unwrap_err(),
            WeightsError::TrailingBytes {
                excess: 8,
                excess_floats: 2,
                file_len: long.len() as u64,
                expected_len: bytes.len() as u64
            }
        );
        // A header that claims the old 4-byte `seen` on an 8-byte-seen file: 4 bytes too many.
        let mut lying = bytes.clone();
        lying[4..8].copy_from_slice(&1i32.to_le_bytes());
        assert!(matches!(
            read_all(&lying),
            Err(WeightsError::TrailingBytes { excess: 4, .. })
        ));
        let mut absurd = bytes.clone();
        absurd[0..4].copy_from_slice(&i32::MAX.to_le_bytes());
        assert!(matches!(
            read_all(&absurd),
            Err(WeightsError::BadHeader { .. })
        ));
    }

    #[test]
    fn non_finite_and_negative_variance_are_rejected() {
        let mut l = layers();
        l[1].kernel[3] = f32::NAN;
        let bytes = write_weights(&WeightsHeader::current(0), &l);
        assert!(matches!(
            read_all(&bytes),
            Err(WeightsError::NonFinite {
                layer: 1,
                what: "weights",
                position: 3,
                ..
            })
        ));
        let mut l = layers();
        if let Some((_, _, v)) = &mut l[0].batch_norm {
            v[2] = -1.0;
        }
        let bytes = write_weights(&WeightsHeader::current(0), &l);
        assert!(matches!(
            read_all(&bytes),
            Err(WeightsError::NegativeVariance {
                layer: 0,
                position: 2,
                ..
            })
        ));
    }
}

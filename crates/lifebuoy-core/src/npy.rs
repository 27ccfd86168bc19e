//! Minimal `.npy` (NumPy array file, format 1.0/2.0/3.0) reading and writing for little-endian
//! `float32` C-order arrays — the exchange format of the `dump_heads` example and the test
//! fixtures.
// Parses input-derived data: no indexing that could panic (see HOSTILE_INPUTS.md).
#![cfg_attr(not(test), deny(clippy::indexing_slicing))]

use std::fmt::Write as _;

/// An `.npy` error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NpyError {
    /// Not an `.npy` file or an unsupported variant.
    #[error("not a supported .npy file: {0}")]
    Format(String),
}

/// A float32 array: shape and values in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// Dimensions.
    pub shape: Vec<usize>,
    /// `product(shape)` values.
    pub data: Vec<f32>,
}

/// Parses `.npy` bytes holding a little-endian float32 C-order array.
pub fn read_npy(bytes: &[u8]) -> Result<NpyArray, NpyError> {
    let bad = |m: &str| NpyError::Format(m.to_string());
    if bytes.len() < 10 || bytes.get(..6) != Some(b"\x93NUMPY".as_slice()) {
        return Err(bad("missing the \\x93NUMPY magic"));
    }
    let (header_len, start): (usize, usize) = match (bytes.get(6).copied(), bytes.get(8..12)) {
        (Some(1), _) => match bytes.get(8..10) {
            Some(&[a, b]) => (usize::from(u16::from_le_bytes([a, b])), 10),
            _ => return Err(bad("truncated header")),
        },
        (Some(2 | 3), Some(&[a, b, c, d])) => (u32::from_le_bytes([a, b, c, d]) as usize, 12),
        (Some(v @ (2 | 3)), None) => {
            return Err(NpyError::Format(format!(
                "version {v} with a truncated header"
            )));
        }
        (v, _) => return Err(NpyError::Format(format!("version {}", v.unwrap_or(0)))),
    };
    let end = start
        .checked_add(header_len)
        .ok_or_else(|| bad("truncated header"))?;
    let (header, body) = match (bytes.get(start..end), bytes.get(end..)) {
        (Some(header), Some(body)) => (header, body),
        _ => return Err(bad("truncated header")),
    };
    let header = std::str::from_utf8(header).map_err(|_| bad("header is not text"))?;
    let field = |key: &str| -> Option<&str> {
        let at = header.find(&format!("'{key}'"))? + key.len() + 2;
        let rest = header
            .get(at..)?
            .trim_start()
            .strip_prefix(':')?
            .trim_start();
        Some(rest)
    };
    let descr = field("descr").ok_or_else(|| bad("no descr"))?;
    if !(descr.starts_with("'<f4'") || descr.starts_with("'float32'")) {
        return Err(NpyError::Format(format!(
            "dtype {} (only little-endian float32)",
            descr.split(',').next().unwrap_or("")
        )));
    }
    if !field("fortran_order").is_some_and(|v| v.starts_with("False")) {
        return Err(bad("Fortran order"));
    }
    let shape_text = field("shape").ok_or_else(|| bad("no shape"))?;
    let inner = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| bad("bad shape"))?;
    let shape = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| bad("bad shape")))
        .collect::<Result<Vec<_>, _>>()?;
    let count = shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| bad("shape overflows"))?;
    if body.len() != count.checked_mul(4).ok_or_else(|| bad("shape overflows"))? {
        return Err(NpyError::Format(format!(
            "shape {shape:?} needs {} bytes of data, found {}",
            count * 4,
            body.len()
        )));
    }
    let data = body
        .as_chunks::<4>()
        .0
        .iter()
        .map(|c| f32::from_le_bytes(*c))
        .collect();
    Ok(NpyArray { shape, data })
}

/// Serialises a float32 array as `.npy` version 1.0.
pub fn write_npy(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let mut dims = String::new();
    for d in shape {
        let _ = write!(dims, "{d}, ");
    }
    let dims = if shape.len() == 1 {
        dims.trim_end().to_string()
    } else {
        dims.trim_end_matches(", ").to_string()
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({dims}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let bytes = write_npy(&[1, 2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
        assert_eq!(bytes.len() % 16, (6 * 4) % 16);
        let a = read_npy(&bytes).unwrap();
        assert_eq!(a.shape, vec![1, 2, 3]);
        assert_eq!(a.data[5], 6.5);
        let one = read_npy(&write_npy(&[2], &[1.0, 2.0])).unwrap();
        assert_eq!(one.shape, vec![2]);
        assert!(read_npy(b"garbage").is_err());
        assert!(read_npy(&bytes[..bytes.len() - 1]).is_err());
    }
}

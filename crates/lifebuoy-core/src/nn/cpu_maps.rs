//! Feature maps kept in bf16 between layers ([`crate::Precision::Bf16`]).
//!
//! A bf16 convolution rounds its input to bf16 before its products, so a map that only bf16
//! convolutions (directly, or through routes, upsampling and shortcuts) read loses nothing by
//! being stored rounded: the executor asks such a convolution for a bf16 map, and it rounds
//! its f32 sums once, after bias and activation, instead of the next layer rounding them. That
//! halves the bytes each map takes to write and read. A bf16 map is a flex tensor of
//! `DType::BF16`, contiguous, whose bytes are a pooled `Vec<f32>` of half as many elements
//! (two bf16 per float, so the network's buffer pool serves both kinds); it is made only for
//! an even element count. Every layer without a bf16 kernel gets its input widened to f32
//! first ([`to_f32`], exact), and the heads and extra outputs leave the network in f32.

use std::borrow::Cow;
use std::mem::MaybeUninit;

use burn::tensor::{Bytes, DType, Shape, Tensor};
use burn_flex::{Flex, FlexTensor, Layout};
use rayon::prelude::*;

use crate::nn::buffers::{buffer, recycle};
use crate::nn::cpu::is_flex;

/// Elements per parallel task of the conversions.
const CHUNK: usize = 1 << 15;

/// A feature map's values: f32, or the bits of bf16 values.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Values<'a> {
    /// f32 values.
    F32(&'a [f32]),
    /// bf16 bits (`f32::from_bits(u32::from(b) << 16)` is the value).
    Bf16(&'a [u16]),
}

impl<'a> Values<'a> {
    /// Number of values.
    pub(crate) fn len(&self) -> usize {
        match self {
            Values::F32(v) => v.len(),
            Values::Bf16(v) => v.len(),
        }
    }

    /// The values in `range`, `None` where it is not inside.
    pub(crate) fn get(&self, range: std::ops::Range<usize>) -> Option<Values<'a>> {
        Some(match self {
            Values::F32(v) => Values::F32(v.get(range)?),
            Values::Bf16(v) => Values::Bf16(v.get(range)?),
        })
    }

    /// The values as f32 (bf16 widened exactly, into a new buffer).
    pub(crate) fn to_f32(self) -> Cow<'a, [f32]> {
        match self {
            Values::F32(v) => Cow::Borrowed(v),
            Values::Bf16(bits) => {
                let mut out = buffer(bits.len());
                widen(bits, &mut out.spare_capacity_mut()[..bits.len()]);
                // SAFETY: `widen` wrote all `bits.len()` values.
                unsafe { out.set_len(bits.len()) };
                Cow::Owned(out)
            }
        }
    }
}

/// A kernel's output: f32 values, or bf16 values two to a float (the bits of element `2i` in
/// the low half of float `i`, as memory holds them on a little-endian CPU).
pub(crate) enum MapData {
    /// f32 values.
    F32(Vec<f32>),
    /// bf16 values in pairs.
    Bf16(Vec<f32>),
}

/// Where a kernel writes a map: f32 values, or a bf16 map's bits (rounded after bias and
/// activation). Crosses threads: every job writes its own part.
#[derive(Clone, Copy, Debug)]
pub(crate) enum OutRows {
    /// f32 values.
    F32(*mut f32),
    /// bf16 bits.
    Bf16(*mut u16),
}
// SAFETY: a pointer into an output whose jobs write disjoint parts (see each kernel).
unsafe impl Send for OutRows {}
// SAFETY: as above.
unsafe impl Sync for OutRows {}

impl OutRows {
    /// The output `n` elements further (a method, so closures capture the whole value).
    ///
    /// # Safety
    /// The result must stay inside (or one past the end of) the allocation.
    pub(crate) unsafe fn add(self, n: usize) -> Self {
        // SAFETY: (the caller guarantees) inside the allocation.
        unsafe {
            match self {
                OutRows::F32(p) => OutRows::F32(p.add(n)),
                OutRows::Bf16(p) => OutRows::Bf16(p.add(n)),
            }
        }
    }
}

/// The value of bf16 bits.
#[inline(always)]
pub(crate) fn bf16_value(bits: u16) -> f32 {
    f32::from_bits(u32::from(bits) << 16)
}

/// f32 to bf16 bits, rounding to nearest even (as `cpu_bf16` rounds operands); NaN stays NaN.
#[inline(always)]
pub(crate) fn bf16_bits(x: f32) -> u16 {
    let bits = x.to_bits();
    let rounded = bits.wrapping_add(0x7fff + ((bits >> 16) & 1)) >> 16;
    // A select, not a branch, so that loops of it vectorise.
    let nan = (bits & 0x7fff_ffff) > 0x7f80_0000;
    (if nan { (bits >> 16) | 0x40 } else { rounded }) as u16
}

/// Defines `fn $name(args) body` whose body is compiled twice: for AVX-512F, run where the CPU
/// has it, and portable, run elsewhere (loops the compiler vectorises to the widest vectors the
/// CPU has). `body` sees only its arguments and the items in scope where the macro is used.
macro_rules! avx512_or_portable {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn wide($($arg: $ty),*) {
                    body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports AVX-512F (checked just above).
                    return unsafe { wide($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
pub(crate) use avx512_or_portable;

avx512_or_portable! {
    /// `dst[i] = bf16_value(bits[i])` (a loop the compiler vectorises). Lengths must agree
    /// (slicing checks).
    pub(crate) fn widen(bits: &[u16], dst: &mut [MaybeUninit<f32>]) {
        for (d, &b) in dst[..bits.len()].iter_mut().zip(bits) {
            d.write(bf16_value(b));
        }
    }
}

avx512_or_portable! {
    /// `dst[i] = bf16_bits(src[i])` (a loop the compiler vectorises).
    pub(crate) fn round_into(src: &[f32], dst: &mut [MaybeUninit<u16>]) {
        for (d, &x) in dst[..src.len()].iter_mut().zip(src) {
            d.write(bf16_bits(x));
        }
    }
}

/// A pooled buffer for a bf16 map of `len` values (`len` even): `len / 2` floats of capacity.
pub(crate) fn bf16_buffer(len: usize) -> Vec<f32> {
    buffer(len / 2)
}

/// The first `len` bf16 slots of `v`'s capacity (`2 * capacity >= len`, checked by slicing).
pub(crate) fn bf16_slots(v: &mut Vec<f32>, len: usize) -> &mut [MaybeUninit<u16>] {
    let spare = v.spare_capacity_mut();
    // SAFETY: a float's 4 bytes are two u16 slots of its alignment or less; the slice covers
    // the same bytes, uninitialised either way.
    let slots = unsafe {
        std::slice::from_raw_parts_mut(
            spare.as_mut_ptr().cast::<MaybeUninit<u16>>(),
            2 * spare.len(),
        )
    };
    &mut slots[..len]
}

/// The bf16 values of a bf16 map's floats (two per float).
pub(crate) fn bf16_bits_mut(pairs: &mut [f32]) -> &mut [u16] {
    // SAFETY: a float's 4 bytes are two u16 of its alignment or less, every bit pattern valid
    // for both.
    unsafe { std::slice::from_raw_parts_mut(pairs.as_mut_ptr().cast::<u16>(), 2 * pairs.len()) }
}

/// Whether `x` is a bf16 map (a bf16 flex tensor).
pub(crate) fn is_bf16<const D: usize>(x: &Tensor<D>) -> bool {
    is_flex(x) && x.dtype() == DType::BF16
}

/// `data` as a tensor of `shape` on flex (a bf16 map for [`MapData::Bf16`], whose buffer must
/// hold exactly half of `shape`'s even element count).
pub(crate) fn tensor(data: MapData, shape: [usize; 4]) -> Tensor<4> {
    match data {
        MapData::F32(v) => Tensor::from_data(
            burn::tensor::TensorData::new(v, shape),
            &burn::tensor::Device::flex(),
        ),
        MapData::Bf16(v) => {
            debug_assert_eq!(2 * v.len(), shape.iter().product::<usize>());
            let p = FlexTensor::new(
                Bytes::from_elems(v),
                Layout::contiguous(Shape::new(shape)),
                DType::BF16,
            );
            Tensor::from_primitive::<Flex>(p)
        }
    }
}

/// The flex primitive of an f32 or bf16 map, contiguous from offset 0; `None` for other
/// tensors.
pub(crate) fn map_primitive<const D: usize>(t: Tensor<D>) -> Option<FlexTensor> {
    let p = t.try_into_primitive::<Flex>().ok()?;
    if p.dtype() != DType::F32 && p.dtype() != DType::BF16 {
        return None;
    }
    Some(contiguous(p))
}

/// `p` itself when it is contiguous from offset 0, else a contiguous copy.
pub(crate) fn contiguous(p: FlexTensor) -> FlexTensor {
    if p.is_contiguous() && p.layout().start_offset() == 0 {
        p
    } else {
        p.to_contiguous()
    }
}

/// The values of a primitive [`map_primitive`] gave (its buffer may be longer than the map:
/// callers take their heads).
pub(crate) fn values(p: &FlexTensor) -> Option<Values<'_>> {
    match p.dtype() {
        DType::F32 => Some(Values::F32(p.storage::<f32>())),
        DType::BF16 => {
            let v = p.storage::<burn::tensor::bf16>();
            // SAFETY: `half::bf16` is a transparent wrapper of its u16 bits.
            Some(Values::Bf16(unsafe {
                std::slice::from_raw_parts(v.as_ptr().cast::<u16>(), v.len())
            }))
        }
        _ => None,
    }
}

/// `x` with f32 values: a bf16 map widened (exactly) into a pooled buffer, its own buffer
/// recycled; any other tensor as it is.
pub(crate) fn to_f32<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if !is_bf16(&x) {
        return x;
    }
    let dims = x.dims();
    let Some(p) = map_primitive(x.clone()) else {
        return x.cast(DType::F32);
    };
    let n = dims.iter().product::<usize>();
    let Some(Values::Bf16(bits)) = values(&p).and_then(|v| v.get(0..n)) else {
        return x.cast(DType::F32);
    };
    let mut out = buffer(n);
    out.spare_capacity_mut()[..n]
        .par_chunks_mut(CHUNK)
        .zip(bits.par_chunks(CHUNK))
        .for_each(|(dst, src)| widen(src, dst));
    // SAFETY: the chunks above wrote all n values.
    unsafe { out.set_len(n) };
    drop(p);
    recycle(x);
    Tensor::from_data(
        burn::tensor::TensorData::new(out, dims),
        &burn::tensor::Device::flex(),
    )
}

/// An f32 map rounded to a bf16 map (for tests and for callers that hand the network bf16
/// maps); `None` where `x` is not an f32 flex map of an even element count.
#[cfg(test)]
pub(crate) fn to_bf16(x: Tensor<4>) -> Option<Tensor<4>> {
    let dims = x.dims();
    let n = dims.iter().product::<usize>();
    if !is_flex(&x) || x.dtype() != DType::F32 || !n.is_multiple_of(2) {
        return None;
    }
    let p = map_primitive(x)?;
    let Some(Values::F32(src)) = values(&p).and_then(|v| v.get(0..n)) else {
        return None;
    };
    let mut out = bf16_buffer(n);
    round_into(src, bf16_slots(&mut out, n));
    // SAFETY: all n slots, n / 2 floats, written above.
    unsafe { out.set_len(n / 2) };
    Some(tensor(MapData::Bf16(out), dims))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bf16_maps_round_to_nearest_even_and_widen_exactly() {
        for (x, bits) in [
            (1.0f32, 0x3f80u16),
            (f32::from_bits(0x3f80_8000), 0x3f80), // a tie, to the even mantissa
            (f32::from_bits(0x3f81_8000), 0x3f82), // a tie, to the even mantissa
            (f32::from_bits(0x3f80_8001), 0x3f81),
            (-2.5, 0xc020),
            (f32::MAX, 0x7f80), // rounds up to infinity, as bf16 does
        ] {
            assert_eq!(bf16_bits(x), bits, "{x}");
        }
        assert!(bf16_value(bf16_bits(f32::NAN)).is_nan());
        let values: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) * 0.37).collect();
        let t = Tensor::from_data(
            burn::tensor::TensorData::new(values.clone(), [2, 5, 10, 10]),
            &crate::cpu_device(),
        );
        let Some(map) = to_bf16(t) else {
            panic!("an even f32 map rounds")
        };
        assert!(is_bf16(&map));
        assert_eq!(map.dims(), [2, 5, 10, 10]);
        let back = to_f32(map);
        assert_eq!(back.dtype(), DType::F32);
        let back = back.into_data().try_to_vec::<f32>().unwrap_or_default();
        assert_eq!(back.len(), values.len());
        for (b, v) in back.iter().zip(&values) {
            assert_eq!(*b, bf16_value(bf16_bits(*v)));
            assert!((b - v).abs() <= v.abs() * 2f32.powi(-8));
        }
        // Odd element counts stay f32.
        let odd = Tensor::<4>::zeros([1, 1, 3, 3], &crate::cpu_device());
        assert!(to_bf16(odd).is_none());
    }
}

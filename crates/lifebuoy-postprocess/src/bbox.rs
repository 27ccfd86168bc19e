//! Axis-aligned boxes in pixel `xyxy`, the one box type of the lifebuoy crates, and the overlap
//! measures the NMS family uses.
//!
//! Darknet keeps boxes as centre/size (`x, y, w, h`) in relative (0-1) image coordinates
//! (darknet `src/box.c`, `src/yolo_layer.c`); the detector decodes them that way and hands
//! [`BBox`]es in pixels of the original image to everything after it: NMS (`BBox<f32>`, the
//! detector's precision), ranging and evaluation (`BBox<f64>`, through the lossless
//! `From<BBox<f32>>`). Where darknet's NMS arithmetic on relative coordinates is reproduced, see
//! [`BBox::to_relative`] and [`NmsConfig::reference_size`](crate::NmsConfig::reference_size).

use core::fmt;
use core::ops::{Add, Div, Mul, Sub};

/// A box coordinate: `f32` (the detector's and NMS's precision) or `f64` (ranging, evaluation).
/// Sealed: the overlap arithmetic is written once for both and for nothing else.
pub trait Coord:
    Copy
    + PartialOrd
    + Default
    + fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + sealed::Sealed
{
    /// `0`.
    const ZERO: Self;
    /// `0.5`.
    const HALF: Self;
    /// The largest accepted coordinate magnitude, `1e18` (see [`BBox::validate`]).
    const MAX_ABS_COORD: Self;
    /// The smaller of two (the other if one is NaN).
    fn min(self, other: Self) -> Self;
    /// The larger of two (the other if one is NaN).
    fn max(self, other: Self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// Neither NaN nor infinite.
    fn is_finite(self) -> bool;
    /// `sqrt(x^2 + y^2)` without undue overflow.
    fn hypot(self, other: Self) -> Self;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

macro_rules! coord {
    ($t:ty, $hypot:path) => {
        impl Coord for $t {
            const ZERO: Self = 0.0;
            const HALF: Self = 0.5;
            const MAX_ABS_COORD: Self = 1e18;
            #[inline]
            fn min(self, other: Self) -> Self {
                <$t>::min(self, other)
            }
            #[inline]
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            #[inline]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline]
            fn hypot(self, other: Self) -> Self {
                $hypot(self, other)
            }
        }
    };
}
coord!(f32, libm::hypotf);
coord!(f64, libm::hypot);

/// An axis-aligned box: corners `(xmin, ymin)`-`(xmax, ymax)` in pixels of the image it refers to
/// (the original image for the pipeline's detections), `x` to the right, `y` down, origin at the
/// top-left corner. `T` is `f32` (the default: detector, NMS, reports) or `f64` (ranging,
/// evaluation); `BBox<f64>::from(BBox<f32>)` is exact.
///
/// A *valid* box (see [`BBox::validate`]) has finite corners within
/// ±[`Coord::MAX_ABS_COORD`] and `xmin <= xmax`, `ymin <= ymax`; zero width or height is valid
/// (such a box has area 0, IoU 0 with everything, and so never suppresses nor is suppressed).
/// The overlap measures below are finite for any input, but only meaningful for valid boxes.
///
/// With the `serde` feature, it (de)serializes as the array `[xmin, ymin, xmax, ymax]`, the form
/// of darknet-style JSON reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BBox<T = f32> {
    /// Left edge, pixels.
    pub xmin: T,
    /// Top edge, pixels.
    pub ymin: T,
    /// Right edge, pixels.
    pub xmax: T,
    /// Bottom edge, pixels.
    pub ymax: T,
}

#[cfg(feature = "serde")]
impl<T: serde::Serialize> serde::Serialize for BBox<T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        (&self.xmin, &self.ymin, &self.xmax, &self.ymax).serialize(s)
    }
}

#[cfg(feature = "serde")]
impl<'de, T: serde::Deserialize<'de>> serde::Deserialize<'de> for BBox<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let (xmin, ymin, xmax, ymax) = <(T, T, T, T)>::deserialize(d)?;
        Ok(Self {
            xmin,
            ymin,
            xmax,
            ymax,
        })
    }
}

impl<T: fmt::Display> fmt::Display for BBox<T> {
    /// `[xmin, ymin, xmax, ymax]`, each coordinate with the formatter's options (`{:.1}`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[")?;
        for (i, v) in [&self.xmin, &self.ymin, &self.xmax, &self.ymax]
            .iter()
            .enumerate()
        {
            if i > 0 {
                f.write_str(", ")?;
            }
            fmt::Display::fmt(v, f)?;
        }
        f.write_str("]")
    }
}

/// Why [`BBox::validate`] rejected a box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoxDefect {
    /// A coordinate is NaN or infinite.
    NonFinite,
    /// A coordinate's magnitude exceeds [`Coord::MAX_ABS_COORD`].
    OutOfRange,
    /// `xmin > xmax` or `ymin > ymax`.
    Inverted,
}

impl fmt::Display for BoxDefect {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BoxDefect::NonFinite => "a coordinate is NaN or infinite",
            BoxDefect::OutOfRange => "a coordinate exceeds 1e18 in magnitude",
            BoxDefect::Inverted => "inverted corners (xmin > xmax or ymin > ymax)",
        })
    }
}

impl<T> BBox<T> {
    /// A box from its corners.
    #[must_use]
    pub const fn new(xmin: T, ymin: T, xmax: T, ymax: T) -> Self {
        Self {
            xmin,
            ymin,
            xmax,
            ymax,
        }
    }
}

impl<T> From<[T; 4]> for BBox<T> {
    /// From `[xmin, ymin, xmax, ymax]`.
    fn from([xmin, ymin, xmax, ymax]: [T; 4]) -> Self {
        Self::new(xmin, ymin, xmax, ymax)
    }
}

impl<T> From<BBox<T>> for [T; 4] {
    /// To `[xmin, ymin, xmax, ymax]`.
    fn from(b: BBox<T>) -> Self {
        [b.xmin, b.ymin, b.xmax, b.ymax]
    }
}

impl From<BBox<f32>> for BBox<f64> {
    /// Exact: every `f32` is an `f64`.
    fn from(b: BBox<f32>) -> Self {
        Self::new(
            f64::from(b.xmin),
            f64::from(b.ymin),
            f64::from(b.xmax),
            f64::from(b.ymax),
        )
    }
}

impl<T: Coord> BBox<T> {
    /// Largest accepted coordinate magnitude, `1e18`. Within it every product the algorithms form
    /// (areas, squared diagonals) stays finite in `f32`, which is what makes them NaN-free.
    pub const MAX_ABS_COORD: T = T::MAX_ABS_COORD;

    /// A box from darknet's centre/size form (`box.x, box.y, box.w, box.h`, darknet
    /// `src/box.c`), in whatever unit the inputs have.
    #[must_use]
    pub fn from_center_size(cx: T, cy: T, w: T, h: T) -> Self {
        let (hw, hh) = (w * T::HALF, h * T::HALF);
        Self::new(cx - hw, cy - hh, cx + hw, cy + hh)
    }

    /// `xmax - xmin` (negative for an inverted box).
    #[must_use]
    pub fn width(&self) -> T {
        self.xmax - self.xmin
    }

    /// `ymax - ymin` (negative for an inverted box).
    #[must_use]
    pub fn height(&self) -> T {
        self.ymax - self.ymin
    }

    /// Area, with negative extents counted as 0 (so never negative and never NaN for NaN
    /// extents).
    #[must_use]
    pub fn area(&self) -> T {
        self.width().max(T::ZERO) * self.height().max(T::ZERO)
    }

    /// Centre `(x, y)`.
    #[must_use]
    pub fn center(&self) -> (T, T) {
        (
            (self.xmin + self.xmax) * T::HALF,
            (self.ymin + self.ymax) * T::HALF,
        )
    }

    /// The diagonal `sqrt(width^2 + height^2)` (the lifebuoy paper's Eq. 8 box size `w`).
    #[must_use]
    pub fn diagonal(&self) -> T {
        self.width().hypot(self.height())
    }

    /// Checks the box is usable by the NMS family and ranging (see the type's documentation).
    ///
    /// # Errors
    /// The first [`BoxDefect`] found: non-finite, then out of range, then inverted.
    pub fn validate(&self) -> Result<(), BoxDefect> {
        let c = [self.xmin, self.ymin, self.xmax, self.ymax];
        if c.iter().any(|v| !v.is_finite()) {
            Err(BoxDefect::NonFinite)
        } else if c.iter().any(|v| v.abs() > T::MAX_ABS_COORD) {
            Err(BoxDefect::OutOfRange)
        } else if self.xmin > self.xmax || self.ymin > self.ymax {
            Err(BoxDefect::Inverted)
        } else {
            Ok(())
        }
    }

    /// The box in coordinates relative to an image of `width` x `height` (darknet's 0-1 image
    /// coordinates, as `get_network_boxes(..., relative = 1, ...)` returns them, darknet
    /// `src/yolo_layer.c`).
    #[must_use]
    pub fn to_relative(&self, width: T, height: T) -> Self {
        Self::new(
            self.xmin / width,
            self.ymin / height,
            self.xmax / width,
            self.ymax / height,
        )
    }

    /// The smallest box enclosing both.
    #[must_use]
    pub fn hull(&self, other: &Self) -> Self {
        Self::new(
            self.xmin.min(other.xmin),
            self.ymin.min(other.ymin),
            self.xmax.max(other.xmax),
            self.ymax.max(other.ymax),
        )
    }

    /// Whether `other` lies within this box (edges included).
    #[must_use]
    pub fn contains(&self, other: &Self) -> bool {
        other.xmin >= self.xmin
            && other.ymin >= self.ymin
            && other.xmax <= self.xmax
            && other.ymax <= self.ymax
    }

    /// Intersection over union, in `[0, 1]`; 0 when the boxes do not overlap with positive area
    /// (darknet `src/box.c` `box_iou`: `if (I == 0 || U == 0) return 0;`). The one IoU of the
    /// crates: NMS, evaluation matching and tests all call it.
    #[must_use]
    pub fn iou(&self, other: &Self) -> T {
        finite_or_zero(Geom::new(self).iou(&Geom::new(other)))
    }

    /// Distance-IoU (Zheng et al., AAAI 2020), `IoU - rho^2 / c^2`, with `rho` the distance
    /// between the centres and `c` the diagonal of the enclosing box; in `[-1, 1]`.
    /// Returns the IoU when the enclosing box has zero diagonal (as darknet does).
    #[must_use]
    pub fn diou(&self, other: &Self) -> T {
        finite_or_zero(Geom::new(self).diou(&Geom::new(other)))
    }
}

impl BBox<f32> {
    /// Darknet's `box_diou` (darknet `src/box.c`): `IoU - (d / c)^0.6`, with `d` the squared
    /// centre distance and `c` the squared enclosing diagonal, the exponent 0.6 hard-coded and
    /// `pow` evaluated in double precision as C does. This is what `nms_kind=greedynms` compares
    /// to the NMS threshold. Darknet evaluates it on relative (0-1) coordinates: pass boxes
    /// through [`BBox::to_relative`] to get its number for a non-square image.
    #[must_use]
    pub fn darknet_diou(&self, other: &Self) -> f32 {
        finite_or_zero(Geom::new(self).darknet_diou(&Geom::new(other), DARKNET_GREEDY_EXPONENT))
    }

    /// Darknet's `box_diounms(a, b, beta1)` (darknet `src/box.c`): `IoU - (d / c)^beta`, used by
    /// `nms_kind=diounms` with `beta = beta_nms` (darknet `src/parser.c`, default 0.6). `beta = 1`
    /// gives the plain [`BBox::diou`] up to rounding.
    #[must_use]
    pub fn darknet_diounms(&self, other: &Self, beta: f32) -> f32 {
        finite_or_zero(Geom::new(self).darknet_diou(&Geom::new(other), f64::from(beta)))
    }
}

/// The exponent darknet's `box_diou` hard-codes (`pow(d / c, 0.6)`, a C double literal).
pub(crate) const DARKNET_GREEDY_EXPONENT: f64 = 0.6;

fn finite_or_zero<T: Coord>(v: T) -> T {
    if v.is_finite() { v } else { T::ZERO }
}

/// A box prepared for repeated overlap tests: corners plus precomputed area and centre.
/// The one implementation of the overlap arithmetic; [`BBox`]'s methods wrap it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Geom<T = f32> {
    pub(crate) x0: T,
    pub(crate) y0: T,
    pub(crate) x1: T,
    pub(crate) y1: T,
    pub(crate) area: T,
    pub(crate) cx: T,
    pub(crate) cy: T,
}

impl<T: Coord> Geom<T> {
    #[inline]
    pub(crate) fn new(b: &BBox<T>) -> Self {
        let (cx, cy) = b.center();
        Self {
            x0: b.xmin,
            y0: b.ymin,
            x1: b.xmax,
            y1: b.ymax,
            area: b.area(),
            cx,
            cy,
        }
    }

    /// Intersection area; 0 unless both overlaps are positive (darknet `src/box.c`
    /// `box_intersection`: `if (w < 0 || h < 0) return 0;`, and a zero overlap gives area 0).
    #[inline]
    fn intersection(&self, o: &Self) -> T {
        let w = self.x1.min(o.x1) - self.x0.max(o.x0);
        if !(w > T::ZERO) {
            return T::ZERO;
        }
        let h = self.y1.min(o.y1) - self.y0.max(o.y0);
        if !(h > T::ZERO) {
            return T::ZERO;
        }
        w * h
    }

    /// Darknet `src/box.c` `box_iou`: `I / U`, 0 when `I == 0 || U == 0`.
    #[inline]
    pub(crate) fn iou(&self, o: &Self) -> T {
        match self.intersection_and_union(o) {
            Some((i, u)) => i / u,
            None => T::ZERO,
        }
    }

    /// `(I, U)` of [`Geom::iou`], both positive; `None` where the IoU is 0 without a division.
    #[inline]
    pub(crate) fn intersection_and_union(&self, o: &Self) -> Option<(T, T)> {
        let i = self.intersection(o);
        if !(i > T::ZERO) {
            return None;
        }
        let u = self.area + o.area - i;
        if !(u > T::ZERO) {
            return None;
        }
        Some((i, u))
    }

    /// `(d, c)`: squared centre distance and squared diagonal of the enclosing box (darknet
    /// `src/box.c` `box_c` and `box_diou`).
    #[inline]
    pub(crate) fn distance_terms(&self, o: &Self) -> (T, T) {
        let w = self.x1.max(o.x1) - self.x0.min(o.x0);
        let h = self.y1.max(o.y1) - self.y0.min(o.y0);
        let c = w * w + h * h;
        let dx = self.cx - o.cx;
        let dy = self.cy - o.cy;
        (dx * dx + dy * dy, c)
    }

    /// Plain DIoU, `IoU - d / c`; the IoU alone when `c == 0`.
    #[inline]
    pub(crate) fn diou(&self, o: &Self) -> T {
        let iou = self.iou(o);
        let (d, c) = self.distance_terms(o);
        if !(c > T::ZERO) {
            return iou;
        }
        iou - d / c
    }
}

impl Geom<f32> {
    /// Darknet's `box_diou` / `box_diounms`: `IoU - pow(d / c, exponent)`, `pow` in double as in
    /// C (`d / c` is a float promoted to double, the result stored back into a float); the IoU
    /// alone when `c == 0` (darknet `src/box.c`).
    #[inline]
    pub(crate) fn darknet_diou(&self, o: &Self, exponent: f64) -> f32 {
        self.darknet_diou_with_iou(o, self.iou(o), exponent)
    }

    /// [`Geom::darknet_diou`] with the IoU already computed.
    #[inline]
    pub(crate) fn darknet_diou_with_iou(&self, o: &Self, iou: f32, exponent: f64) -> f32 {
        let (d, c) = self.distance_terms(o);
        if !(c > 0.0) {
            return iou;
        }
        let ratio = d / c;
        if !(ratio >= 0.0) {
            // Only reachable for non-finite input (inf - inf); valid boxes give 0 <= d/c <~ 1.
            return iou;
        }
        let term = libm::pow(f64::from(ratio), exponent) as f32;
        iou - term
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-6
    }

    #[test]
    fn iou_of_known_pairs() {
        let a = BBox::new(0.0, 0.0, 2.0, 2.0);
        let b = BBox::new(1.0, 1.0, 3.0, 3.0);
        assert!(close(a.iou(&b), 1.0 / 7.0));
        assert!(close(a.iou(&a), 1.0));
        // Touching edges: zero intersection.
        assert_eq!(a.iou(&BBox::new(2.0, 0.0, 4.0, 2.0)), 0.0);
        // Disjoint.
        assert_eq!(a.iou(&BBox::new(5.0, 5.0, 6.0, 6.0)), 0.0);
        // Containment.
        assert!(close(a.iou(&BBox::new(0.0, 0.0, 1.0, 1.0)), 0.25));
    }

    #[test]
    fn diou_of_known_pairs() {
        let a = BBox::new(0.0, 0.0, 2.0, 2.0);
        let b = BBox::new(1.0, 1.0, 3.0, 3.0);
        // d = 1 + 1 = 2, c = 3^2 + 3^2 = 18.
        assert!(close(a.diou(&b), 1.0 / 7.0 - 2.0 / 18.0));
        let expected = 1.0 / 7.0 - libm::pow(2.0 / 18.0, 0.6) as f32;
        assert!(close(a.darknet_diou(&b), expected));
        assert!(close(a.darknet_diounms(&b, 1.0), a.diou(&b)));
        // Identical boxes: d = 0.
        assert!(close(a.darknet_diou(&a), 1.0));
        // Disjoint boxes: negative.
        assert!(a.diou(&BBox::new(10.0, 0.0, 12.0, 2.0)) < 0.0);
    }

    #[test]
    fn degenerate_boxes_give_finite_numbers() {
        let point = BBox::new(1.0, 1.0, 1.0, 1.0);
        let a = BBox::new(0.0, 0.0, 2.0, 2.0);
        assert_eq!(point.area(), 0.0);
        assert_eq!(point.iou(&a), 0.0);
        // c == 0: two identical points, darknet returns the IoU.
        assert_eq!(point.darknet_diou(&point), 0.0);
        assert_eq!(point.diou(&point), 0.0);
        let inverted = BBox::new(2.0, 2.0, 0.0, 0.0);
        assert_eq!(inverted.area(), 0.0);
        assert_eq!(inverted.iou(&a), 0.0);
        let nan = BBox::new(f32::NAN, 0.0, 1.0, 1.0);
        let inf = BBox::new(f32::NEG_INFINITY, 0.0, f32::INFINITY, 1.0);
        for x in [nan, inf] {
            for v in [
                x.iou(&a),
                x.diou(&a),
                x.darknet_diou(&a),
                a.darknet_diounms(&x, 0.6),
                x.iou(&x),
                x.diou(&x),
            ] {
                assert!(v.is_finite(), "{x:?}: {v}");
            }
            assert!(!x.area().is_nan());
        }
    }

    #[test]
    fn validate_reports_the_defect() {
        assert_eq!(BBox::new(0.0, 0.0, 0.0, 0.0).validate(), Ok(()));
        assert_eq!(
            BBox::new(f32::NAN, 0.0, 1.0, 1.0).validate(),
            Err(BoxDefect::NonFinite)
        );
        assert_eq!(
            BBox::new(0.0, 0.0, f32::INFINITY, 1.0).validate(),
            Err(BoxDefect::NonFinite)
        );
        assert_eq!(
            BBox::new(0.0, 0.0, 2e18, 1.0).validate(),
            Err(BoxDefect::OutOfRange)
        );
        assert_eq!(
            BBox::new(1.0, 0.0, 0.0, 1.0).validate(),
            Err(BoxDefect::Inverted)
        );
    }

    #[test]
    fn extreme_valid_boxes_stay_finite() {
        let m = BBox::<f32>::MAX_ABS_COORD;
        let a = BBox::new(-m, -m, m, m);
        let b = BBox::new(0.0, 0.0, m, m);
        assert!(a.area().is_finite());
        for v in [a.iou(&b), a.diou(&b), a.darknet_diou(&b)] {
            assert!(v.is_finite() && (-1.0..=1.0).contains(&v), "{v}");
        }
    }

    #[test]
    fn center_size_round_trip_and_relative() {
        let b = BBox::from_center_size(10.0, 20.0, 4.0, 6.0);
        assert_eq!(b, BBox::new(8.0, 17.0, 12.0, 23.0));
        assert_eq!(b.center(), (10.0, 20.0));
        let r = b.to_relative(20.0, 40.0);
        assert_eq!(r, BBox::new(0.4, 0.425, 0.6, 0.575));
        assert!(b.hull(&BBox::new(0.0, 30.0, 1.0, 31.0)).contains(&b));
    }

    #[test]
    fn f64_boxes_share_the_arithmetic() {
        let a = BBox::new(0.5_f32, 1.25, 7.0, 9.5);
        let b = BBox::new(2.0_f32, 0.0, 8.25, 6.0);
        let (a64, b64) = (BBox::<f64>::from(a), BBox::<f64>::from(b));
        assert_eq!(a64, BBox::new(0.5, 1.25, 7.0, 9.5));
        // Same formula, so f64 agrees with f32 to f32 rounding.
        assert!((a64.iou(&b64) - f64::from(a.iou(&b))).abs() < 1e-6);
        assert!((a64.diou(&b64) - f64::from(a.diou(&b))).abs() < 1e-6);
        // Closed form: intersection 5 x 4.75 = 23.75, areas 6.5 x 8.25 and 6.25 x 6.
        let expected = 23.75 / (53.625 + 37.5 - 23.75);
        assert!((a64.iou(&b64) - expected).abs() < 1e-15);
        assert_eq!(BBox::new(0.0, 0.0, 3.0, 4.0).diagonal(), 5.0_f64);
        assert_eq!(BBox::new(0.0_f32, 0.0, 3.0, 4.0).diagonal(), 5.0_f32);
        assert_eq!(
            BBox::new(f64::NAN, 0.0, 1.0, 1.0).validate(),
            Err(BoxDefect::NonFinite)
        );
    }

    #[cfg(feature = "serde")]
    #[test]
    fn serde_form_is_the_xyxy_array() {
        let b = BBox::new(1.5_f32, 2.0, 30.25, 40.0);
        let json = serde_json::to_string(&b).unwrap();
        assert_eq!(json, "[1.5,2.0,30.25,40.0]");
        assert_eq!(serde_json::from_str::<BBox>(&json).unwrap(), b);
        assert!(serde_json::from_str::<BBox>("[1.0,2.0,3.0]").is_err());
        assert!(serde_json::from_str::<BBox>(r#"{"xmin":1.0}"#).is_err());
    }
}

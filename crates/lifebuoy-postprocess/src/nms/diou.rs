//! The DIoU suppression rules of darknet (darknet `src/box.c`): `GREEDY_NMS` compares
//! `box_diou(a, b) = IoU - pow(d / c, 0.6)` and `DIOU_NMS` compares
//! `box_diounms(a, b, beta_nms) = IoU - pow(d / c, beta_nms)` with the threshold, on darknet's
//! relative coordinates (the caller scales the boxes, see `NmsConfig::reference_size`).
//!
//! The decision is exactly darknet's (`iou - (float)pow(d / c, beta) > t` in float, `pow` in
//! double), but the double `pow` (~100 ns here) is only evaluated when needed: the distance
//! term is `>= 0`, so `IoU <= t` already decides; otherwise a cheap approximation of the term
//! with a relative error below 1e-4 ([`approx_pow`], checked by a test) decides whenever the
//! term is more than 0.1% (+1e-7) away from `IoU - t`, which no float rounding of the exact
//! expression can cross; only pairs closer than that to the threshold evaluate `pow`.

use super::greedy::Criterion;
use crate::bbox::Geom;

/// `IoU - (d / c)^exponent > t`.
pub(crate) struct DarknetDiou {
    pub(crate) threshold: f32,
    /// 0.6 exactly for `box_diou` (a C double literal); `f64::from(beta_nms)` for `box_diounms`
    /// (a C float promoted to double by `pow`).
    pub(crate) exponent: f64,
}

/// Exponents up to this use the approximation; larger ones (never darknet's) go straight to
/// `pow`.
const APPROX_MAX_EXPONENT: f64 = 8.0;

impl Criterion for DarknetDiou {
    /// `IoU - term > t` with `term >= 0` needs `IoU > t` (the first test below).
    fn min_iou(&self) -> f32 {
        self.threshold
    }

    #[inline]
    fn suppresses(&self, a: &Geom, b: &Geom) -> bool {
        let t = self.threshold;
        let iou = a.iou(b);
        if !(iou > t) {
            return false;
        }
        let (d, c) = a.distance_terms(b);
        let ratio = d / c;
        // c == 0 (darknet returns the IoU) and d == 0 (term 0) both leave `iou > t`: true.
        if !(c > 0.0 && ratio > 0.0) {
            return a.darknet_diou_with_iou(b, iou, self.exponent) > t;
        }
        if self.exponent <= APPROX_MAX_EXPONENT {
            let margin = f64::from(iou) - f64::from(t);
            let term = approx_pow(f64::from(ratio), self.exponent);
            if term * (1.0 + 1e-3) + 1e-7 < margin {
                return true;
            }
            if term * (1.0 - 1e-3) - 1e-7 > margin {
                return false;
            }
        }
        a.darknet_diou_with_iou(b, iou, self.exponent) > t
    }
}

/// `x^e` for `x` in `(0, ~1]` (a ratio `d / c`) and `e` in `(0, 8]`, relative error < 1e-4:
/// `2^(e * log2 x)` with `log2` of the mantissa from the `atanh` series (4 terms, error
/// < 2e-5) and `2^f` from a degree-6 Taylor polynomial around `f = 1/2` (error < 3e-7).
#[inline]
pub(crate) fn approx_pow(x: f64, e: f64) -> f64 {
    let bits = x.to_bits();
    let exp = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let m = f64::from_bits((bits & ((1 << 52) - 1)) | (1023 << 52)); // [1, 2)
    let t = (m - 1.0) / (m + 1.0); // [0, 1/3)
    let t2 = t * t;
    let log2_m = t
        * (2.0 / core::f64::consts::LN_2)
        * (1.0 + t2 * (1.0 / 3.0 + t2 * (1.0 / 5.0 + t2 * (1.0 / 7.0))));
    let y = e * (exp as f64 + log2_m);
    if y < -1000.0 {
        return 0.0;
    }
    if y > 1000.0 {
        return f64::INFINITY;
    }
    // y = k + f, f in [0, 1): 2^f = sqrt(2) * 2^(f - 1/2), |f - 1/2| <= 1/2.
    let k = if y >= 0.0 { y as i64 } else { y as i64 - 1 };
    let u = (y - k as f64 - 0.5) * core::f64::consts::LN_2;
    let p = 1.0
        + u * (1.0
            + u * (1.0 / 2.0
                + u * (1.0 / 6.0 + u * (1.0 / 24.0 + u * (1.0 / 120.0 + u * (1.0 / 720.0))))));
    let scale = f64::from_bits(((k + 1023).clamp(1, 2046) as u64) << 52);
    core::f64::consts::SQRT_2 * p * scale
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbox::{BBox, DARKNET_GREEDY_EXPONENT};

    #[test]
    fn approx_pow_is_within_1e_4() {
        let mut worst = 0.0f64;
        for &e in &[0.05, 0.3, 0.6, f64::from(0.6f32), 1.0, 2.0, 4.0, 8.0] {
            let mut x = 1.0f64;
            while x > 1e-30 {
                for k in 0..50 {
                    let xi = x * (1.0 - f64::from(k) / 100.0);
                    let exact = libm::pow(xi, e);
                    if exact > 1e-300 {
                        worst = worst.max((approx_pow(xi, e) - exact).abs() / exact);
                    }
                }
                x *= 0.37;
            }
            assert!((approx_pow(1.0, e) - 1.0).abs() < 1e-4);
        }
        assert!(worst < 1e-4, "worst relative error {worst}");
    }

    /// The fast decision equals the exact formula, also for thresholds placed right at the
    /// criterion value (which forces the exact fallback).
    #[test]
    fn fast_decision_is_exact() {
        let mut rng = crate::test_util::XorShift(0x853c_49e6_748f_ea9b);
        let mut next = || rng.next_f32();
        for _ in 0..20_000 {
            let a = BBox::new(0.0, 0.0, 1.0 + next(), 1.0 + next());
            let (dx, dy) = (next() * 0.6 - 0.3, next() * 0.6 - 0.3);
            let b = BBox::new(dx, dy, dx + 1.0 + next(), dy + 1.0 + next());
            let (ga, gb) = (Geom::new(&a), Geom::new(&b));
            for exponent in [DARKNET_GREEDY_EXPONENT, f64::from(0.3f32), 1.0, 20.0] {
                let v = ga.darknet_diou(&gb, exponent);
                for t in [
                    next() * 0.8,
                    v,
                    v - 1e-7,
                    v + 1e-7,
                    next() * 0.05 + v - 0.025,
                ] {
                    if !(0.0..=1.0).contains(&t) {
                        continue;
                    }
                    let c = DarknetDiou {
                        threshold: t,
                        exponent,
                    };
                    assert_eq!(
                        c.suppresses(&ga, &gb),
                        v > t,
                        "{a:?} {b:?} e {exponent} t {t}"
                    );
                }
            }
        }
    }

    #[test]
    fn early_exit_agrees_with_the_full_formula() {
        let a = Geom::new(&BBox::new(0.0, 0.0, 10.0, 10.0));
        let c = DarknetDiou {
            threshold: 0.45,
            exponent: DARKNET_GREEDY_EXPONENT,
        };
        for dx in 0..40 {
            let off = dx as f32 * 0.25;
            let b = Geom::new(&BBox::new(off, off * 0.5, 10.0 + off, 10.0 + off * 0.5));
            let full = a.darknet_diou(&b, DARKNET_GREEDY_EXPONENT) > 0.45;
            assert_eq!(c.suppresses(&a, &b), full, "offset {off}");
        }
    }
}

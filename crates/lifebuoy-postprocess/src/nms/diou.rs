//! The DIoU suppression rules of darknet (darknet `src/box.c`): `GREEDY_NMS` compares
//! `box_diou(a, b) = IoU - pow(d / c, 0.6)` and `DIOU_NMS` compares
//! `box_diounms(a, b, beta_nms) = IoU - pow(d / c, beta_nms)` with the threshold, on darknet's
//! relative coordinates (the caller scales the boxes, see `NmsConfig::reference_size`).
//!
//! The decision is exactly darknet's (`iou - (float)pow(d / c, beta) > t` in float, `pow` in
//! double), but the double `pow` (~100 ns here) is only evaluated when needed: the distance
//! term is `>= 0`, so `IoU <= t` already decides; otherwise bounds of the term from the binary
//! exponent of `d / c` alone (a table per exponent), then a cheap approximation of the term
//! with a relative error below 1e-4 ([`approx_pow`], checked by a test) decide whenever the
//! term is more than 0.1% (+1e-7) away from `IoU - t`, which no float rounding of the exact
//! expression can cross; only pairs closer than that to the threshold evaluate `pow`.

use super::greedy::Criterion;
use crate::bbox::Geom;

/// `IoU - (d / c)^exponent > t`.
pub(crate) struct DarknetDiou {
    threshold: f32,
    /// 0.6 exactly for `box_diou` (a C double literal); `f64::from(beta_nms)` for `box_diounms`
    /// (a C float promoted to double by `pow`).
    exponent: f64,
    /// `2^(-q * exponent)` for `q` in `0..=OCTAVES`: a ratio in `[2^-q, 2^(1-q))` has its term
    /// in `[octaves[q], octaves[q - 1])` (`x^e` increases with `x` for `e > 0`).
    octaves: [f64; OCTAVES + 1],
}

/// Exponents up to this use the approximation; larger ones (never darknet's) go straight to
/// `pow`.
const APPROX_MAX_EXPONENT: f64 = 8.0;

/// Octaves of the ratio `d / c` tabulated by [`DarknetDiou::octaves`]; smaller ratios share
/// the last bracket, `[0, 2^(-OCTAVES * e))`.
const OCTAVES: usize = 64;

impl DarknetDiou {
    /// For a threshold in `[0, 1]` and a finite exponent `> 0` (as the config's validation
    /// ensures).
    pub(crate) fn new(threshold: f32, exponent: f64) -> Self {
        let mut octaves = [0.0; OCTAVES + 1];
        for (q, o) in octaves.iter_mut().enumerate() {
            *o = libm::exp2(-(q as f64) * exponent);
        }
        Self {
            threshold,
            exponent,
            octaves,
        }
    }

    /// Bounds `[lo, hi]` of `ratio^exponent` from the ratio's binary exponent alone, for
    /// `0 < ratio < 1` (a factor `2^exponent` apart; exact but for the rounding of the table,
    /// ~1e-16 relative, far inside the decision's slack); `None` otherwise.
    #[inline]
    fn term_bounds(&self, ratio: f32) -> Option<(f64, f64)> {
        if !(ratio > 0.0 && ratio < 1.0) {
            return None;
        }
        // ratio in [2^-q, 2^(1-q)) with q >= 1: below 1, the biased exponent is at most 126
        // (subnormals: 0, q = 127).
        let q = 127 - ((ratio.to_bits() >> 23) & 0xff) as usize;
        let hi = *self.octaves.get(q.min(OCTAVES + 1) - 1)?;
        let lo = if q <= OCTAVES {
            *self.octaves.get(q)?
        } else {
            0.0
        };
        Some((lo, hi))
    }
}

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
            // The term is more than 0.1% (+1e-7) away from `IoU - t` on the same side for
            // every value it can take: no float rounding of the exact expression can cross.
            let margin = f64::from(iou) - f64::from(t);
            let decided = |lo: f64, hi: f64| {
                if hi * (1.0 + 1e-3) + 1e-7 < margin {
                    Some(true)
                } else if lo * (1.0 - 1e-3) - 1e-7 > margin {
                    Some(false)
                } else {
                    None
                }
            };
            // First from the ratio's octave (no arithmetic), then from the approximation.
            if let Some(v) = self.term_bounds(ratio).and_then(|(lo, hi)| decided(lo, hi)) {
                return v;
            }
            let term = approx_pow(f64::from(ratio), self.exponent);
            if let Some(v) = decided(term, term) {
                return v;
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
                    let c = DarknetDiou::new(t, exponent);
                    assert_eq!(
                        c.suppresses(&ga, &gb),
                        v > t,
                        "{a:?} {b:?} e {exponent} t {t}"
                    );
                }
            }
        }
    }

    /// The octave brackets hold the exact term, for ratios over all binary exponents (normal
    /// and subnormal) and the exponents the rules use.
    #[test]
    fn octave_bounds_hold_the_term() {
        let mut rng = crate::test_util::XorShift(0x0bad_5eed_1234_5678);
        for exponent in [DARKNET_GREEDY_EXPONENT, f64::from(0.3f32), 1.0, 2.5, 8.0] {
            let c = DarknetDiou::new(0.45, exponent);
            for _ in 0..20_000 {
                // Random bits below 1.0: every exponent field from 0 (subnormal) to 126.
                let ratio = f32::from_bits((rng.next_u64() % 0x3f80_0000) as u32);
                let Some((lo, hi)) = c.term_bounds(ratio) else {
                    assert!(ratio == 0.0, "{ratio:e}");
                    continue;
                };
                let term = libm::pow(f64::from(ratio), exponent);
                let slack = 1e-12 * term;
                assert!(
                    lo - slack <= term && term <= hi + slack,
                    "{ratio:e}^{exponent}"
                );
                assert!(hi <= lo * libm::exp2(exponent) * (1.0 + 1e-12) || lo == 0.0);
            }
            assert_eq!(c.term_bounds(1.0), None);
            assert_eq!(c.term_bounds(0.0), None);
            assert_eq!(c.term_bounds(f32::NAN), None);
        }
    }

    #[test]
    fn early_exit_agrees_with_the_full_formula() {
        let a = Geom::new(&BBox::new(0.0, 0.0, 10.0, 10.0));
        let c = DarknetDiou::new(0.45, DARKNET_GREEDY_EXPONENT);
        for dx in 0..40 {
            let off = dx as f32 * 0.25;
            let b = Geom::new(&BBox::new(off, off * 0.5, 10.0 + off, 10.0 + off * 0.5));
            let full = a.darknet_diou(&b, DARKNET_GREEDY_EXPONENT) > 0.45;
            assert_eq!(c.suppresses(&a, &b), full, "offset {off}");
        }
    }
}

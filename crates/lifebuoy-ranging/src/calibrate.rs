//! Calibration of Eq. 9: the least-squares fit of `D = a × (W / w) + b` from samples of
//! known distance (§V.D, where it gave Eq. 13), with its RMSE and R².
//!
//! The samples' boxes are in pixels of the calibration images, whose resolution becomes the
//! [`Calibration`]'s reference resolution: frames of another resolution are scaled to it at
//! ranging time (see [`distance`](crate::distance)).
//!
//! Samples can be read from CSV text (see [`parse_calibration_csv`]); the reader needs only
//! `alloc`, so it works on `&str` whatever the file came from.
// Parses input-derived data: no indexing that could panic (see HOSTILE_INPUTS.md).
#![cfg_attr(not(test), deny(clippy::indexing_slicing))]

use alloc::string::String;
use alloc::vec::Vec;

use crate::distance::Calibration;
use crate::error::{CsvIssue, RangingError, Result};
use crate::real_size::RealSizeTable;
use lifebuoy_postprocess::BBox;

/// One calibration sample: a part of known real size seen at a known distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationSample {
    /// Real size W of the part, cm (Table I).
    pub real_size_cm: f64,
    /// Box diagonal w (Eq. 8) in pixels of the calibration image.
    pub box_diagonal_px: f64,
    /// The true distance D, m.
    pub distance_m: f64,
}

impl CalibrationSample {
    /// A sample from a detection of `class_name` (looked up in `real_sizes`) with its box in
    /// pixels of the calibration image. `None` if the class is not in the table.
    pub fn from_box(
        real_sizes: &RealSizeTable,
        class_name: &str,
        bbox: BBox<f64>,
        distance_m: f64,
    ) -> Option<Self> {
        let real_size_cm = real_sizes.get(class_name)?;
        Some(Self {
            real_size_cm,
            box_diagonal_px: bbox.diagonal(),
            distance_m,
        })
    }

    /// The regressor of Eq. 9, W / w, in cm/px.
    pub fn size_ratio(&self) -> f64 {
        self.real_size_cm / self.box_diagonal_px
    }
}

/// The result of [`fit_calibration`]. (With the `serde` feature, `Serialize` only.)
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct CalibrationFit {
    /// The fitted a (m·px/cm), b (m) and the reference resolution.
    pub calibration: Calibration,
    /// Root-mean-square residual `sqrt(Σ (D_i − a·x_i − b)² / n)`, m.
    pub rmse_m: f64,
    /// Coefficient of determination `1 − SS_res / SS_tot`; `None` when all distances are
    /// equal (SS_tot = 0, R² undefined).
    pub r_squared: Option<f64>,
    /// Number of samples.
    pub samples: usize,
}

/// Ordinary least squares of Eq. 9 over `samples`, with x = W / w and y = D:
/// `a = Σ(x − x̄)(y − ȳ) / Σ(x − x̄)²`, `b = ȳ − a·x̄` (centred sums, for accuracy).
///
/// Errors: [`RangingError::InvalidSample`] naming the first sample whose W / w or distance is
/// not finite and positive; [`RangingError::DegenerateCalibration`] with fewer than two
/// distinct W / w values (the slope is undetermined); [`RangingError::InvalidCalibration`]
/// when the fitted slope is not positive (the data contradict Eq. 9: bigger boxes farther);
/// [`RangingError::InvalidResolution`] for a zero reference side;
/// [`RangingError::CalibrationOutOfRange`] naming the first sample whose Eq. 9 residual
/// overflows `f64` (values near `f64::MAX`). A returned fit is finite throughout.
pub fn fit_calibration(
    samples: &[CalibrationSample],
    reference_width_px: u32,
    reference_height_px: u32,
) -> Result<CalibrationFit> {
    for (index, s) in samples.iter().enumerate() {
        let (x, y) = (s.size_ratio(), s.distance_m);
        if !(x.is_finite() && x > 0.0 && y.is_finite() && y > 0.0) {
            return Err(RangingError::InvalidSample { index });
        }
    }
    let distinct = match samples.split_first() {
        None => 0,
        Some((first, rest)) => {
            1 + usize::from(rest.iter().any(|s| s.size_ratio() != first.size_ratio()))
        }
    };
    let degenerate = RangingError::DegenerateCalibration {
        distinct,
        samples: samples.len(),
    };
    if distinct < 2 {
        return Err(degenerate);
    }
    let n = samples.len() as f64;
    let mean_x = samples
        .iter()
        .map(CalibrationSample::size_ratio)
        .sum::<f64>()
        / n;
    let mean_y = samples.iter().map(|s| s.distance_m).sum::<f64>() / n;
    let (mut s_xx, mut s_xy) = (0.0, 0.0);
    for s in samples {
        let (dx, dy) = (s.size_ratio() - mean_x, s.distance_m - mean_y);
        s_xx += dx * dx;
        s_xy += dx * dy;
    }
    if s_xx <= 0.0 {
        return Err(degenerate);
    }
    let a = s_xy / s_xx;
    let b = mean_y - a * mean_x;
    let calibration = Calibration {
        a,
        b,
        reference_width_px,
        reference_height_px,
    };
    calibration.validate()?;
    let residual = |s: &CalibrationSample| {
        s.distance_m - calibration.eq9_distance_m(s.real_size_cm, s.box_diagonal_px)
    };
    if let Some(index) = samples.iter().position(|s| !residual(s).is_finite()) {
        return Err(RangingError::CalibrationOutOfRange { index });
    }
    // Sums of squares with scaling, so that distances near f64::MAX neither overflow the
    // RMSE nor make R² inf / inf = NaN.
    let res = ScaledSquares::of(samples.iter().map(residual));
    let tot = ScaledSquares::of(samples.iter().map(|s| s.distance_m - mean_y));
    let r_squared = (tot.sum > 0.0).then(|| {
        let ratio = res.scale / tot.scale * libm::sqrt(res.sum / tot.sum);
        1.0 - ratio * ratio
    });
    Ok(CalibrationFit {
        calibration,
        rmse_m: res.rms(samples.len()),
        r_squared,
        samples: samples.len(),
    })
}

/// `Σ v²` as `scale² × sum` with `scale = max |v|`, so every term is at most 1: finite for any
/// finite values (the plain sum overflows once a value exceeds ~1e154).
struct ScaledSquares {
    scale: f64,
    sum: f64,
}

impl ScaledSquares {
    fn of(values: impl Iterator<Item = f64> + Clone) -> Self {
        let scale = values.clone().fold(0.0, |m: f64, v| m.max(libm::fabs(v)));
        if scale == 0.0 {
            return Self {
                scale: 1.0,
                sum: 0.0,
            };
        }
        let sum = values.map(|v| (v / scale) * (v / scale)).sum();
        Self { scale, sum }
    }

    /// `sqrt(Σ v² / n)`.
    fn rms(&self, n: usize) -> f64 {
        self.scale * libm::sqrt(self.sum / n as f64)
    }
}

/// Root-mean-square error of `calibration`'s Eq. 9 on `samples` (e.g. a held-out test set
/// taken at the calibration resolution), m; `None` for no samples. Infinite if a sample's
/// residual overflows.
pub fn rmse_m(calibration: &Calibration, samples: &[CalibrationSample]) -> Option<f64> {
    (!samples.is_empty()).then(|| {
        ScaledSquares::of(
            samples.iter().map(|s| {
                s.distance_m - calibration.eq9_distance_m(s.real_size_cm, s.box_diagonal_px)
            }),
        )
        .rms(samples.len())
    })
}

/// The header a calibration CSV must start with.
pub const CSV_HEADER: [&str; 6] = ["class", "xmin", "ymin", "xmax", "ymax", "distance_m"];

/// Reads calibration samples from CSV text `class,xmin,ymin,xmax,ymax,distance_m`.
///
/// The first non-blank line must be that header (case-insensitive, spaces around fields
/// allowed). Then one sample per line: the class by name from `real_sizes`, the box in pixels
/// of the calibration image (whose size is given to [`fit_calibration`], not in the file), the
/// true distance in metres. Blank lines and lines starting with `#` are skipped; fields are
/// not quoted. Errors: [`RangingError::Csv`] with the 1-based line number and a [`CsvIssue`].
pub fn parse_calibration_csv(
    text: &str,
    real_sizes: &RealSizeTable,
) -> Result<Vec<CalibrationSample>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, line)| (i + 1, line.trim()))
        .filter(|(_, line)| !line.is_empty() && !line.starts_with('#'));
    let csv_error = |line, issue| RangingError::Csv { line, issue };
    let header_line = match lines.next() {
        Some((number, line)) if is_header(line) => number,
        Some((number, _)) => return Err(csv_error(number, CsvIssue::BadHeader)),
        None => return Err(csv_error(1, CsvIssue::BadHeader)),
    };
    let samples = lines
        .map(|(number, line)| parse_row(line, real_sizes).map_err(|issue| csv_error(number, issue)))
        .collect::<Result<Vec<_>>>()?;
    if samples.is_empty() {
        return Err(csv_error(header_line, CsvIssue::NoData));
    }
    Ok(samples)
}

/// [`parse_calibration_csv`] then [`fit_calibration`] at the given calibration image size.
pub fn fit_calibration_csv(
    text: &str,
    real_sizes: &RealSizeTable,
    image_width_px: u32,
    image_height_px: u32,
) -> Result<CalibrationFit> {
    fit_calibration(
        &parse_calibration_csv(text, real_sizes)?,
        image_width_px,
        image_height_px,
    )
}

fn is_header(line: &str) -> bool {
    let mut fields = line.split(',').map(str::trim);
    CSV_HEADER.iter().all(|expected| {
        fields
            .next()
            .is_some_and(|f| f.eq_ignore_ascii_case(expected))
    }) && fields.next().is_none()
}

fn parse_row(
    line: &str,
    real_sizes: &RealSizeTable,
) -> core::result::Result<CalibrationSample, CsvIssue> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    let [class, numbers @ ..] = fields.as_slice() else {
        return Err(CsvIssue::FieldCount { found: 0 });
    };
    let mut values = [0.0; 5];
    if numbers.len() != values.len() {
        return Err(CsvIssue::FieldCount {
            found: fields.len(),
        });
    }
    for ((value, field), column) in values.iter_mut().zip(numbers).zip(&CSV_HEADER[1..]) {
        *value = field
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or(CsvIssue::BadNumber { column })?;
    }
    let [xmin, ymin, xmax, ymax, distance_m] = values;
    let bbox = BBox::new(xmin, ymin, xmax, ymax);
    if crate::observation::check_box(&bbox).is_err() {
        return Err(CsvIssue::NonPositiveSize);
    }
    if distance_m <= 0.0 {
        return Err(CsvIssue::NonPositiveDistance);
    }
    CalibrationSample::from_box(real_sizes, class, bbox, distance_m).ok_or_else(|| {
        CsvIssue::UnknownClass {
            class: String::from(*class),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_out_rmse_is_the_fit_rmse_on_the_fit_samples() {
        let samples: alloc::vec::Vec<CalibrationSample> =
            [(30.0, 200.0, 7.0), (30.0, 100.0, 17.5), (70.0, 300.0, 12.0)]
                .iter()
                .map(|&(w, d, m)| CalibrationSample {
                    real_size_cm: w,
                    box_diagonal_px: d,
                    distance_m: m,
                })
                .collect();
        let fit = fit_calibration(&samples, 1920, 1080).unwrap();
        let rmse = rmse_m(&fit.calibration, &samples).unwrap();
        assert!((rmse - fit.rmse_m).abs() < 1e-12);
        assert_eq!(rmse_m(&fit.calibration, &[]), None);
    }

    fn sample(real_size_cm: f64, box_diagonal_px: f64, distance_m: f64) -> CalibrationSample {
        CalibrationSample {
            real_size_cm,
            box_diagonal_px,
            distance_m,
        }
    }

    #[test]
    fn exact_line_is_recovered() {
        // Points on the paper's Eq. 13.
        let eq13 = Calibration::default();
        let samples: Vec<_> = [(30.0, 200.0), (20.0, 50.0), (70.0, 400.0), (50.0, 120.0)]
            .iter()
            .map(|&(w_cm, px)| sample(w_cm, px, eq13.eq9_distance_m(w_cm, px)))
            .collect();
        let fit = fit_calibration(&samples, 1920, 1080).unwrap();
        assert!((fit.calibration.a - 66.38).abs() < 1e-9);
        assert!((fit.calibration.b + 2.71).abs() < 1e-9);
        assert!(fit.rmse_m < 1e-9);
        assert!((fit.r_squared.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(fit.samples, 4);
    }

    #[test]
    fn hand_computed_fit_with_residuals() {
        // x = 1, 2, 3 (W = 10, 20, 30 cm at w = 10 px), y = 1, 2, 4:
        // x̄ = 2, ȳ = 7/3, Sxx = 2, Sxy = 3 → a = 1.5, b = 7/3 − 3 = −2/3.
        // Residuals 1/6, −1/3, 1/6 → SSres = 1/6, RMSE = sqrt(1/18); SStot = 14/3 → R² = 27/28.
        let samples = [
            sample(10.0, 10.0, 1.0),
            sample(20.0, 10.0, 2.0),
            sample(30.0, 10.0, 4.0),
        ];
        let fit = fit_calibration(&samples, 640, 480).unwrap();
        assert!((fit.calibration.a - 1.5).abs() < 1e-12);
        assert!((fit.calibration.b + 2.0 / 3.0).abs() < 1e-12);
        assert!((fit.rmse_m - (1.0f64 / 18.0).sqrt()).abs() < 1e-12);
        assert!((fit.r_squared.unwrap() - 27.0 / 28.0).abs() < 1e-12);
        assert_eq!(fit.calibration.reference_width_px, 640);
    }

    #[test]
    fn degenerate_sets_are_rejected() {
        assert_eq!(
            fit_calibration(&[], 1920, 1080),
            Err(RangingError::DegenerateCalibration {
                distinct: 0,
                samples: 0
            })
        );
        // The same W/w three times (face at 300 px, hand at 200 px: both 0.1), any distances.
        let same = [
            sample(30.0, 300.0, 5.0),
            sample(20.0, 200.0, 6.0),
            sample(30.0, 300.0, 7.0),
        ];
        assert_eq!(
            fit_calibration(&same, 1920, 1080),
            Err(RangingError::DegenerateCalibration {
                distinct: 1,
                samples: 3
            })
        );
    }

    #[test]
    fn bad_samples_and_slopes_are_rejected() {
        let bad = [sample(30.0, 200.0, 5.0), sample(30.0, 0.0, 5.0)];
        assert_eq!(
            fit_calibration(&bad, 1920, 1080),
            Err(RangingError::InvalidSample { index: 1 })
        );
        let nan = [sample(30.0, 200.0, f64::NAN), sample(30.0, 100.0, 5.0)];
        assert_eq!(
            fit_calibration(&nan, 1920, 1080),
            Err(RangingError::InvalidSample { index: 0 })
        );
        // Bigger boxes farther: a < 0.
        let inverted = [sample(30.0, 100.0, 2.0), sample(30.0, 300.0, 8.0)];
        assert!(matches!(
            fit_calibration(&inverted, 1920, 1080),
            Err(RangingError::InvalidCalibration { .. })
        ));
    }

    #[test]
    fn constant_distance_has_no_r_squared() {
        let samples = [sample(30.0, 100.0, 5.0), sample(30.0, 300.0, 5.0)];
        // The slope is 0, which is not a usable calibration.
        assert!(matches!(
            fit_calibration(&samples, 1920, 1080),
            Err(RangingError::InvalidCalibration { .. })
        ));
    }

    const CSV: &str = "class,xmin,ymin,xmax,ymax,distance_m\n\
        face, 100, 100, 220, 260, 7.247\n\
        \n\
        # a comment\n\
        hand,0,0,30,40,23.842\r\n\
        arm,10,10,70,90,30.48\n";

    #[test]
    fn csv_is_read() {
        let samples = parse_calibration_csv(CSV, &RealSizeTable::default()).unwrap();
        assert_eq!(samples.len(), 3);
        assert_eq!(samples[0], sample(30.0, 200.0, 7.247));
        assert_eq!(samples[1], sample(20.0, 50.0, 23.842));
        assert_eq!(samples[2], sample(50.0, 100.0, 30.48));
        let fit = fit_calibration_csv(CSV, &RealSizeTable::default(), 1920, 1080).unwrap();
        assert!(
            (fit.calibration.a - 66.38).abs() < 1e-9 && (fit.calibration.b + 2.71).abs() < 1e-9
        );
    }

    #[test]
    fn csv_errors_name_the_line() {
        let table = RealSizeTable::default();
        let error = |text: &str| match parse_calibration_csv(text, &table) {
            Err(RangingError::Csv { line, issue }) => (line, issue),
            other => panic!("{other:?}"),
        };
        let h = "class,xmin,ymin,xmax,ymax,distance_m\n";
        assert_eq!(error(""), (1, CsvIssue::BadHeader));
        assert_eq!(error("\n\nface,1,2,3,4,5\n"), (3, CsvIssue::BadHeader));
        assert_eq!(error(h), (1, CsvIssue::NoData));
        assert_eq!(
            error(&[h, "face,1,2,3,4\n"].concat()),
            (2, CsvIssue::FieldCount { found: 5 })
        );
        assert_eq!(
            error(&[h, "face,1,2,3,4,5\nface,1,x,3,4,5\n"].concat()),
            (3, CsvIssue::BadNumber { column: "ymin" })
        );
        assert_eq!(
            error(&[h, "face,1,2,3,4,NaN\n"].concat()),
            (
                2,
                CsvIssue::BadNumber {
                    column: "distance_m"
                }
            )
        );
        assert_eq!(
            error(&[h, "boat,1,2,3,4,5\n"].concat()),
            (
                2,
                CsvIssue::UnknownClass {
                    class: String::from("boat")
                }
            )
        );
        assert_eq!(
            error(&[h, "face,3,2,3,4,5\n"].concat()),
            (2, CsvIssue::NonPositiveSize)
        );
        assert_eq!(
            error(&[h, "face,1,2,3,4,0\n"].concat()),
            (2, CsvIssue::NonPositiveDistance)
        );
    }
}

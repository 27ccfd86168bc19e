//! Fits the distance model `D = a (W / w) + b` (paper Eq. 9) to labelled samples and reports
//! the error, as the paper's Eq. 13 was fitted.
//!
//! ```sh
//! cargo run --release --example calibrate -- --samples train.csv --test test.csv --image-size 1920x1080
//! ```
//!
//! CSV: a header `class,xmin,ymin,xmax,ymax,distance_m`, then one detection per line: the class
//! name (a key of the real-size table: face, face_side, arm, hand, back, lifejacket, person),
//! its box in pixels of an image of `--image-size`, and the true distance in metres.
//! `--json` prints `{"a": .., "b": .., "rmse_m": .., "test_rmse_m": ..}` instead of text.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use lifebuoy::RealSizeTable;
use lifebuoy::ranging::{fit_calibration, parse_calibration_csv, rmse_m};

#[derive(Parser)]
#[command(about = "Fit the paper's distance calibration D = a (W / w) + b from labelled boxes")]
struct Args {
    /// Training samples (CSV).
    #[arg(long)]
    samples: PathBuf,
    /// Held-out samples to report the error on (CSV).
    #[arg(long)]
    test: Option<PathBuf>,
    /// Size of the images the boxes are in, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    image_size: (u32, u32),
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT"))?;
    match (w.parse::<u32>(), h.parse::<u32>()) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => Ok((w, h)),
        _ => Err(format!("`{s}` is not WIDTHxHEIGHT with positive integers")),
    }
}

fn read_samples(
    path: &PathBuf,
    table: &RealSizeTable,
) -> Result<Vec<lifebuoy::ranging::CalibrationSample>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse_calibration_csv(&text, table).map_err(|e| format!("{}: {e}", path.display()))
}

fn run(args: Args) -> Result<(), String> {
    let table = RealSizeTable::with_person();
    let train = read_samples(&args.samples, &table)?;
    let fit = fit_calibration(&train, args.image_size.0, args.image_size.1)
        .map_err(|e| format!("{}: {e}", args.samples.display()))?;
    let test_rmse = match &args.test {
        Some(path) => rmse_m(&fit.calibration, &read_samples(path, &table)?),
        None => None,
    };
    let c = fit.calibration;
    if args.json {
        let value = serde_json::json!({ "a": c.a, "b": c.b, "rmse_m": fit.rmse_m, "test_rmse_m": test_rmse });
        println!("{value}");
    } else {
        println!(
            "D = {:.4} x (W / w) {} {:.4}   (W in cm, w in px at {}x{}, D in m)",
            c.a,
            if c.b < 0.0 { '-' } else { '+' },
            c.b.abs(),
            c.reference_width_px,
            c.reference_height_px
        );
        println!(
            "training: {} samples, RMSE {:.3} m, R^2 {}",
            fit.samples,
            fit.rmse_m,
            fit.r_squared
                .map_or("undefined".to_string(), |r| format!("{r:.4}"))
        );
        if let Some(t) = test_rmse {
            println!("test: RMSE {t:.3} m");
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

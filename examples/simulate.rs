//! Runs a simulated mission in closed loop: people in the water (lifebuoy-sim), the rescue
//! loop's stages after detection (grouping, tracking, target, command), and a lifebuoy that
//! moves by the commands. Writes the frames as `rescue --replay` input and the loop's records
//! as JSON Lines, and prints one line per second.
//!
//! ```sh
//! cargo run --example simulate -- two_crossing --out mission.jsonl --config-out sim.toml
//! cargo run --example rescue -- --replay mission.jsonl --config sim.toml --jsonl - # its records
//! ```
//!
//! Scenarios: `one_person`, `two_far_apart`, `two_crossing`, `crossing_same_range`,
//! `occluded`, `false_positives`, `drifting_out_of_view` (see `lifebuoy_sim::Scenario::builtin`). `--config` takes a
//! pipeline configuration (TOML or JSON, as `cfg/pipeline.toml`); its camera, bearing model
//! and Eq. 9 calibration are replaced by the simulated camera's (a 120° pinhole, for which
//! `a = f / 100`, `b = 0`). `--config-out` writes the configuration used, for
//! `rescue --replay MISSION --config CONFIG`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use lifebuoy::{PipelineConfig, RescueLoop};
use lifebuoy_sim::{Scenario, World};

#[derive(Parser)]
#[command(about = "Closed-loop simulated rescue mission through the rescue loop")]
struct Args {
    /// Scenario name.
    scenario: String,
    /// Write the simulated frames here (`rescue --replay` input, with a `truth` key).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the loop's records here as JSON Lines.
    #[arg(long)]
    jsonl: Option<PathBuf>,
    /// Pipeline configuration file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the configuration used (the simulated camera's calibration included) as TOML.
    #[arg(long)]
    config_out: Option<PathBuf>,
}

fn create(path: &Option<PathBuf>) -> Result<Option<std::io::BufWriter<std::fs::File>>, String> {
    path.as_ref()
        .map(|p| {
            std::fs::File::create(p)
                .map(std::io::BufWriter::new)
                .map_err(|e| format!("{}: {e}", p.display()))
        })
        .transpose()
}

fn simulate(args: &Args) -> Result<(), String> {
    let scenario = Scenario::builtin(&args.scenario).ok_or_else(|| {
        format!(
            "unknown scenario `{}`; one of {}",
            args.scenario,
            Scenario::BUILTIN.join(", ")
        )
    })?;
    let mut config = match &args.config {
        Some(path) => PipelineConfig::from_file(path).map_err(|e| e.to_string())?,
        None => PipelineConfig::default(),
    };
    // The simulated camera is a 120° pinhole, which the paper's Eq. 13 does not describe.
    config.ranging = scenario.ranging_config(config.ranging);
    if let Some(path) = &args.config_out {
        let toml = config.to_toml_string().map_err(|e| e.to_string())?;
        std::fs::write(path, toml).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    let mut world = World::new(scenario).map_err(|e| e.to_string())?;
    let mut rescue = RescueLoop::replay(&config).map_err(|e| e.to_string())?;
    let (mut out, mut jsonl) = (create(&args.out)?, create(&args.jsonl)?);
    let fps = world.scenario().fps.round().max(1.0) as u64;
    let mut closest: Vec<(u64, f64)> = Vec::new();
    let mut stdout = std::io::stdout().lock();
    while !world.done() {
        let frame = world.observe();
        let line = frame.to_replay_line();
        let record = rescue.replay_line(frame.frame, &line);
        for t in &frame.truth {
            match closest.iter_mut().find(|(id, _)| *id == t.id) {
                Some((_, d)) => *d = d.min(t.distance_m),
                None => closest.push((t.id, t.distance_m)),
            }
        }
        if let Some(w) = out.as_mut() {
            writeln!(w, "{line}").map_err(|e| e.to_string())?;
        }
        if let Some(w) = jsonl.as_mut() {
            let json = serde_json::to_string(&record).map_err(|e| e.to_string())?;
            writeln!(w, "{json}").map_err(|e| e.to_string())?;
        }
        if frame.frame % fps == 0 {
            let truth: Vec<String> = frame
                .truth
                .iter()
                .map(|t| format!("#{} {:+.0}° {:.1} m", t.id, t.bearing_deg, t.distance_m))
                .collect();
            let tracks: Vec<String> = record
                .persons
                .iter()
                .filter_map(|p| p.id.map(|id| (id, p)))
                .map(|(id, p)| {
                    let b = p.bearing_deg.map_or("-".into(), |b| format!("{b:+.0}°"));
                    let d = p
                        .distance_filtered_m
                        .map_or("-".into(), |d| format!("{d:.1} m"));
                    format!("#{id} {b} {d}")
                })
                .collect();
            writeln!(
                stdout,
                "t {:5.1} s  truth [{}]  tracks [{}]  target {}  {} {:.1} m/s heading {}",
                frame.t_s,
                truth.join(", "),
                tracks.join(", "),
                record.target.map_or("-".into(), |t| format!("#{t}")),
                record.level,
                record.speed_mps,
                record
                    .heading_deg
                    .map_or("hold".into(), |h| format!("{h:+.0}°"))
            )
            .map_err(|e| e.to_string())?;
        }
        world.advance(record.speed_mps, record.heading_deg);
    }
    for (id, d) in closest {
        writeln!(stdout, "person {id}: closest approach {d:.2} m").map_err(|e| e.to_string())?;
    }
    writeln!(stdout, "{}", rescue.stats().summary()).map_err(|e| e.to_string())?;
    Ok(())
}

fn main() -> ExitCode {
    match simulate(&Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

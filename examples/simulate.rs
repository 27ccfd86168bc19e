//! Runs a simulated mission in closed loop: people in the water (lifebuoy-sim), the rescue
//! loop's stages after detection (grouping, tracking, target, command), and a lifebuoy that
//! moves by the commands. Writes the frames as `rescue --replay` input and the loop's records
//! as JSON Lines, and prints one line per second.
//!
//! ```sh
//! cargo run --example simulate -- two_crossing --out mission.jsonl --jsonl records.jsonl
//! cargo run --example rescue -- --replay mission.jsonl --jsonl - # the same records again
//! ```
//!
//! Scenarios: `one_person`, `two_far_apart`, `two_crossing`, `occluded`, `false_positives`,
//! `drifting_out_of_view` (see `lifebuoy_sim::Scenario::builtin`). `--config` takes a
//! pipeline configuration (TOML or JSON, as `cfg/pipeline.toml`).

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
    let config = match &args.config {
        Some(path) => PipelineConfig::from_file(path).map_err(|e| e.to_string())?,
        None => PipelineConfig::default(),
    };
    let mut world = World::new(scenario).map_err(|e| e.to_string())?;
    let mut rescue = RescueLoop::replay(&config).map_err(|e| e.to_string())?;
    let (mut out, mut jsonl) = (create(&args.out)?, create(&args.jsonl)?);
    let fps = world.scenario().fps.round().max(1.0) as u64;
    let mut closest: Vec<(u64, f64)> = Vec::new();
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
            println!(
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
            );
        }
        world.advance(record.speed_mps, record.heading_deg);
    }
    for (id, d) in closest {
        println!("person {id}: closest approach {d:.2} m");
    }
    println!("{}", rescue.stats().summary());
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

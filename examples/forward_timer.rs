//! A timing server for `tools/bench_vs_opencv.py`: loads a darknet model once, then answers
//! commands on stdin so that another process can alternate its own runs with this library's.
//!
//! ```sh
//! cargo run --release --example forward_timer -- --cfg C [--weights W | --write-random-weights W] --size 416 [--bf16]
//! ```
//!
//! With `--write-random-weights W` it first writes deterministic random weights for the cfg at
//! that size to `W` (so both sides run the same model). Commands, one per line:
//! `run` → `ok <seconds>` (one forward pass on a fixed random input, heads read back);
//! `peak` → `peak <GFLOP/s>` (a 2048^3 f32 matrix product, the GEMM ceiling);
//! `pingpong` → `pingpong <ns>` (the round trip of a cache line between the first two workers
//! of a pool bound to their own CPUs: what handing a layer's output from one core to the other
//! costs on this machine now; a VM's vCPUs may sit on cores of one cache or of two);
//! `bandwidth` → `bandwidth <GB/s> <GB/s>` (one thread reading 16 MiB, about the size of
//! a large model's layer and its maps, and 128 MiB, beyond any cache: what the neighbours of a
//! VM leave of the memory system now);
//! `layers [passes] [gap_ms]` → one line per layer,
//! `layer <index> <kind> <out c x h x w> <median ms> <GFLOP/s>` (each layer's wall time over
//! `passes` timed passes, 20 by default, run as a normal pass runs; with `gap_ms` the server
//! sleeps that long before each pass, as between camera frames), then `ok`; `quit`.

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use lifebuoy::core::darknet::random::{random_weights_file, uniform_f32};
use lifebuoy::core::darknet::{NetworkSpec, ParseConfig};
use lifebuoy::core::{DarknetNetwork, Precision, Tensor, TensorData, cpu_device};

#[derive(Parser)]
#[command(about = "Forward-pass timing server (see tools/bench_vs_opencv.py)")]
struct Args {
    /// Darknet .cfg file.
    #[arg(long)]
    cfg: PathBuf,
    /// Darknet .weights file to load.
    #[arg(long, conflicts_with = "write_random_weights")]
    weights: Option<PathBuf>,
    /// Write random weights for the cfg here, then load them.
    #[arg(long)]
    write_random_weights: Option<PathBuf>,
    /// Square input size (replaces the cfg's width and height).
    #[arg(long)]
    size: usize,
    /// Run the convolutions in bf16 (the opt-in `Precision::Bf16`, on AMX or AVX-512 BF16);
    /// fails on a CPU with neither.
    #[arg(long)]
    bf16: bool,
}

fn run(args: Args) -> Result<(), String> {
    let device = cpu_device();
    let options = ParseConfig {
        input_size: Some((args.size, args.size)),
        ..Default::default()
    };
    let text = std::fs::read(&args.cfg).map_err(|e| format!("{}: {e}", args.cfg.display()))?;
    let spec = NetworkSpec::from_cfg_with(&text, &options)
        .map_err(|e| format!("{}: {e}", args.cfg.display()))?;
    let path = match (&args.weights, &args.write_random_weights) {
        (Some(w), _) => w.clone(),
        (None, Some(out)) => {
            std::fs::write(out, random_weights_file(&spec, 1))
                .map_err(|e| format!("{}: {e}", out.display()))?;
            out.clone()
        }
        (None, None) => return Err("give --weights or --write-random-weights".into()),
    };
    let bflops = spec.bflops();
    // Streamed from the file, as DarknetNetwork::from_files does: the model plus one layer.
    let file = std::fs::File::open(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let len = file
        .metadata()
        .map_err(|e| format!("{}: {e}", path.display()))?
        .len();
    let (mut net, _) = DarknetNetwork::load(spec, std::io::BufReader::new(file), len, &device)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    if args.bf16 && net.set_precision(Precision::Bf16) != Precision::Bf16 {
        return Err("--bf16: this CPU or OS offers neither AMX nor AVX-512 BF16".into());
    }
    let input = uniform_f32(2, 3 * args.size * args.size);
    println!("ready {bflops:.3}");
    let stdin = std::io::stdin();
    let mut out = std::io::stdout();
    for line in stdin.lock().lines() {
        let line = line.map_err(|e| e.to_string())?;
        let mut words = line.split_whitespace();
        match words.next().unwrap_or("") {
            "run" => {
                let started = Instant::now();
                let x = Tensor::from_data(
                    TensorData::new(input.clone(), [1, 3, args.size, args.size]),
                    &device,
                );
                let heads = net.forward(x).map_err(|e| e.to_string())?;
                let floats: usize = heads
                    .into_iter()
                    .map(|h| h.into_data().num_elements())
                    .sum();
                let elapsed = started.elapsed().as_secs_f64();
                writeln!(out, "ok {elapsed:.6} {floats}").map_err(|e| e.to_string())?;
            }
            "peak" => {
                let n = 2048;
                let a =
                    Tensor::<2>::from_data(TensorData::new(uniform_f32(3, n * n), [n, n]), &device);
                let b =
                    Tensor::<2>::from_data(TensorData::new(uniform_f32(4, n * n), [n, n]), &device);
                let mut best = f64::MAX;
                for _ in 0..5 {
                    let started = Instant::now();
                    let _ = a.clone().matmul(b.clone()).into_data();
                    best = best.min(started.elapsed().as_secs_f64());
                }
                writeln!(out, "peak {:.1}", 2.0 * (n * n * n) as f64 / best / 1e9)
                    .map_err(|e| e.to_string())?;
            }
            "pingpong" => match pingpong_ns() {
                Ok(ns) => writeln!(out, "pingpong {ns:.1}").map_err(|e| e.to_string())?,
                Err(e) => writeln!(out, "error pingpong: {e}").map_err(|e| e.to_string())?,
            },
            "bandwidth" => {
                let [cache, memory] = [16usize << 20, 128 << 20].map(read_gb_per_s);
                writeln!(out, "bandwidth {cache:.1} {memory:.1}").map_err(|e| e.to_string())?;
            }
            "layers" => {
                let number = |w: Option<&str>, default: u64| {
                    w.map_or(Ok(default), |w| {
                        w.parse::<u64>().map_err(|e| format!("layers: {w}: {e}"))
                    })
                };
                let (passes, gap) = match (number(words.next(), 20), number(words.next(), 0)) {
                    (Ok(passes), Ok(gap)) => (passes.max(1), std::time::Duration::from_millis(gap)),
                    (Err(e), _) | (_, Err(e)) => {
                        // Like an unknown command: say so and wait for the next one.
                        writeln!(out, "error {e}").map_err(|e| e.to_string())?;
                        out.flush().map_err(|e| e.to_string())?;
                        continue;
                    }
                };
                let x = || {
                    Tensor::from_data(
                        TensorData::new(input.clone(), [1, 3, args.size, args.size]),
                        &device,
                    )
                };
                let mut per_layer: Vec<Vec<f64>> = Vec::new();
                for _ in 0..passes {
                    std::thread::sleep(gap);
                    let (_, times) = net.forward_timed(x()).map_err(|e| e.to_string())?;
                    per_layer.resize(times.len(), Vec::new());
                    for (all, t) in per_layer.iter_mut().zip(times) {
                        all.push(t.as_secs_f64());
                    }
                }
                for (layer, mut times) in net.spec().layers.iter().zip(per_layer) {
                    times.sort_by(f64::total_cmp);
                    let median = times[times.len() / 2];
                    let kind = format!("{:?}", layer.kind);
                    let kind = kind.split(['(', ' ', '{']).next().unwrap_or("?");
                    let o = &layer.output;
                    writeln!(
                        out,
                        "layer {} {kind} {}x{}x{} {:.3} {:.1}",
                        layer.index,
                        o.c,
                        o.h,
                        o.w,
                        median * 1e3,
                        layer.bflops() / median
                    )
                    .map_err(|e| e.to_string())?;
                }
                writeln!(out, "ok").map_err(|e| e.to_string())?;
            }
            "quit" | "" => break,
            other => writeln!(out, "error unknown command {other}").map_err(|e| e.to_string())?,
        }
        out.flush().map_err(|e| e.to_string())?;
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

/// The median round trip, in nanoseconds, of a cache line bounced between the two workers of
/// a pool bound to their own CPUs ([`lifebuoy::core::pinned_thread_pool`]): worker 0 writes an
/// odd count, worker 1 waits for it and writes the next even one, 100,000 times, five rounds.
fn pingpong_ns() -> Result<f64, String> {
    use std::sync::atomic::{AtomicU64, Ordering};
    const TRIPS: u64 = 100_000;
    if std::thread::available_parallelism().map_or(1, |n| n.get()) < 2 {
        // Two workers on one CPU would take turns by time slice, once per trip.
        return Err("fewer than two CPUs".into());
    }
    let pool = lifebuoy::core::pinned_thread_pool(2).map_err(|e| e.to_string())?;
    let mut rounds: Vec<f64> = (0..5)
        .map(|_| {
            let count = AtomicU64::new(0);
            let times = pool.broadcast(|ctx| {
                let started = Instant::now();
                for trip in 0..TRIPS {
                    let (wait_for, then) = match ctx.index() {
                        0 => (2 * trip, 2 * trip + 1),
                        _ => (2 * trip + 1, 2 * trip + 2),
                    };
                    while count.load(Ordering::Acquire) != wait_for {
                        std::hint::spin_loop();
                    }
                    count.store(then, Ordering::Release);
                }
                started.elapsed().as_secs_f64()
            });
            times[0] / TRIPS as f64 * 1e9
        })
        .collect();
    rounds.sort_by(f64::total_cmp);
    Ok(rounds[rounds.len() / 2])
}

/// The best of three passes of one thread summing a buffer of `bytes` (after one pass that
/// writes it), in GB/s.
fn read_gb_per_s(bytes: usize) -> f64 {
    let words: Vec<u64> = (0..bytes / 8).map(|i| i as u64).collect();
    let mut best = f64::MAX;
    let mut total = 0u64;
    for _ in 0..3 {
        let started = Instant::now();
        // Eight independent sums, so that the loop is bound by the loads, not by an add chain.
        let mut sums = [0u64; 8];
        for chunk in words.chunks_exact(8) {
            for (s, &w) in sums.iter_mut().zip(chunk) {
                *s = s.wrapping_add(w);
            }
        }
        best = best.min(started.elapsed().as_secs_f64());
        total = total.wrapping_add(sums.iter().fold(0, |a, &b| a.wrapping_add(b)));
    }
    std::hint::black_box(total);
    bytes as f64 / best / 1e9
}

//! Writes the raw YOLO head outputs of a darknet model for a preprocessed input, to compare a
//! conversion with another implementation (darknet, OpenCV, PyTorch) tensor by tensor.
//!
//! ```sh
//! cargo run --release --example dump_heads -- --cfg yolov4.cfg --weights yolov4.weights \
//!     --input x.npy --out heads/
//! ```
//!
//! `x.npy` is a float32 NCHW `[1, 3, H, W]` array, already preprocessed (H, W = the cfg's net
//! size). For every `[yolo]` layer with darknet index `i` the program writes
//! `heads/head_<i>.npy`: the float32 `[1, C, h, w]` output of the layer feeding it (pre-decode).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use lifebuoy::core::darknet::ParseConfig;
use lifebuoy::core::npy::{read_npy, write_npy};
use lifebuoy::core::{DarknetNetwork, Precision, Tensor, TensorData, cpu_device};

#[derive(Parser)]
#[command(about = "Dump the raw [yolo] head inputs of a darknet model as .npy files")]
struct Args {
    /// Darknet .cfg file.
    #[arg(long)]
    cfg: PathBuf,
    /// Darknet .weights file.
    #[arg(long)]
    weights: PathBuf,
    /// Preprocessed input: float32 [1, 3, H, W] .npy.
    #[arg(long)]
    input: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Run the convolutions in bf16 (the opt-in `Precision::Bf16`), to measure its error
    /// against an f32 dump; fails on a CPU without AMX or AVX-512 BF16.
    #[arg(long)]
    bf16: bool,
}

fn run(args: &Args) -> Result<Vec<PathBuf>, String> {
    let device = cpu_device();
    let mut net =
        DarknetNetwork::from_files(&args.cfg, &args.weights, &ParseConfig::default(), &device)
            .map_err(|e| e.to_string())?;
    if args.bf16 && net.set_precision(Precision::Bf16) != Precision::Bf16 {
        return Err("--bf16: this CPU has neither AMX nor AVX-512 BF16".into());
    }
    let input = args.input.display();
    let bytes = std::fs::read(&args.input).map_err(|e| format!("{input}: {e}"))?;
    let x = read_npy(&bytes).map_err(|e| format!("{input}: {e}"))?;
    let dims: [usize; 4] = x.shape.as_slice().try_into().map_err(|_| {
        format!(
            "{input}: expected a [1, 3, H, W] array, found shape {:?}",
            x.shape
        )
    })?;
    net.check_input(dims).map_err(|e| format!("{input}: {e}"))?;
    let heads = net
        .forward(Tensor::from_data(TensorData::new(x.data, dims), &device))
        .map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let mut written = Vec::new();
    for (layer, head) in net.yolo_layers().iter().zip(heads) {
        let shape = head.dims();
        let values = head
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| format!("{e:?}"))?;
        let path = args.out.join(format!("head_{layer}.npy"));
        std::fs::write(&path, write_npy(&shape, &values))
            .map_err(|e| format!("{}: {e}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(paths) => {
            for p in paths {
                println!("{}", p.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

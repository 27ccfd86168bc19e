//! Prints a darknet cfg's layer table — type, filters, size/stride, input → output, BFLOPs —
//! like darknet prints when it loads a network, plus the weights file size the cfg implies.
//!
//! `cargo run --example model_summary -- CFG [WIDTHxHEIGHT]`
use std::process::ExitCode;

use lifebuoy_core::darknet::weights::expected_len;
use lifebuoy_core::darknet::{NetworkSpec, ParseConfig};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = args.first().filter(|a| !a.starts_with('-')) else {
        eprintln!("usage: model_summary CFG [WIDTHxHEIGHT]");
        return ExitCode::from(2);
    };
    let input_size = match args.get(1).map(|s| {
        s.split_once('x')
            .map(|(w, h)| (w.parse::<usize>(), h.parse::<usize>()))
    }) {
        None => None,
        Some(Some((Ok(w), Ok(h)))) => Some((w, h)),
        Some(_) => {
            eprintln!("error: `{}` is not WIDTHxHEIGHT", args[1]);
            return ExitCode::from(2);
        }
    };
    let text = match std::fs::read(path) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {path}: {e}");
            return ExitCode::FAILURE;
        }
    };
    match NetworkSpec::from_cfg_with(
        &text,
        &ParseConfig {
            input_size,
            ..Default::default()
        },
    ) {
        Ok(spec) => {
            print!("{}", spec.summary());
            println!(
                "weights file: {} bytes ({} parameters)",
                expected_len(&spec, 20),
                spec.parameter_count()
            );
            for unused in &spec.unused_options {
                println!(
                    "warning: line {}: [{}] {} is not a darknet option (ignored)",
                    unused.option.line, unused.section, unused.option.key
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {path}: {e}");
            ExitCode::FAILURE
        }
    }
}

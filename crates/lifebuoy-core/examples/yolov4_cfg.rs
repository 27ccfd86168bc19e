//! Prints the darknet cfg of the improved YOLOv4.
//!
//! `cargo run --example yolov4_cfg -- [--classes N] [--scales 3|4] [--width W] [--height H] > my.cfg`
//!
//! Defaults: the lifebuoy network (6 classes, 4 scales, 416x416, the 12 lifebuoy anchors). With
//! `--scales 3` the anchors are yolov4.cfg's nine.
use lifebuoy_core::yolov4::{LIFEBUOY_ANCHORS, YOLOV4_ANCHORS, YoloV4Config};

fn main() {
    let mut config = YoloV4Config::lifebuoy();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let value = |i: usize| -> usize {
            args.get(i + 1)
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| {
                    eprintln!("error: {} needs a positive integer", args[i]);
                    std::process::exit(2)
                })
        };
        match args[i].as_str() {
            "--classes" => config.num_classes = value(i),
            "--scales" => {
                config.scales = value(i);
                config.anchors = if config.scales == 3 {
                    YOLOV4_ANCHORS.to_vec()
                } else {
                    LIFEBUOY_ANCHORS.to_vec()
                };
            }
            "--width" => config.width = value(i),
            "--height" => config.height = value(i),
            "-h" | "--help" => {
                println!("usage: yolov4_cfg [--classes N] [--scales 3|4] [--width W] [--height H]");
                return;
            }
            other => {
                eprintln!("error: unknown argument {other} (see --help)");
                std::process::exit(2);
            }
        }
        i += 2;
    }
    match config.to_cfg() {
        Ok(cfg) => print!("{cfg}"),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}

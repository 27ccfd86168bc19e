#![allow(dead_code)]
//! Locates `../shared` (the project's test data, not redistributed with the code).
//! `LIFEBUOY_SHARED` overrides the location. A missing directory is a test failure, not a skip.

use std::path::PathBuf;

/// The shared data directory.
pub fn shared_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("LIFEBUOY_SHARED") {
        return PathBuf::from(dir);
    }
    // CARGO_MANIFEST_DIR is the root package or crates/<name>; find the workspace root.
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        if dir.join(".git").exists() || dir.join(".ci").exists() {
            break;
        }
        if !dir.pop() {
            panic!(
                "cannot find the workspace root above {}",
                env!("CARGO_MANIFEST_DIR")
            );
        }
    }
    let shared = dir.join("../shared");
    assert!(
        shared.join("README.md").exists(),
        "test data not found at {} (set LIFEBUOY_SHARED)",
        shared.display()
    );
    shared
}

/// A file under the shared directory, which must exist.
pub fn shared(rel: &str) -> PathBuf {
    let p = shared_dir().join(rel);
    assert!(p.exists(), "missing test data file {}", p.display());
    p
}

/// The models in `../shared/models`: (name, cfg, weights, names).
pub fn shared_models() -> Vec<(&'static str, PathBuf, PathBuf, PathBuf)> {
    [
        (
            "yolo-fastest-1.1",
            "yolo-fastest-1.1/yolo-fastest-1.1.cfg",
            "yolo-fastest-1.1/yolo-fastest-1.1.weights",
            "yolo-fastest-1.1/coco.names",
        ),
        (
            "yolo-fastest-1.1-body",
            "yolo-fastest-1.1-body/yolo-fastest-1.1_body.cfg",
            "yolo-fastest-1.1-body/yolo-fastest-1.1_body.weights",
            "yolo-fastest-1.1-body/body.names",
        ),
        (
            "mobilenetv2-yolov3-nano-coco",
            "mobilenetv2-yolov3-nano-coco/MobileNetV2-YOLOv3-Nano-coco.cfg",
            "mobilenetv2-yolov3-nano-coco/MobileNetV2-YOLOv3-Nano-coco.weights",
            "mobilenetv2-yolov3-nano-coco/coco.names",
        ),
        (
            "mobilenetv2-yolo-fastest-voc-v2",
            "mobilenetv2-yolo-fastest-voc-v2/MobileNetV2-YOLO-Fastest-voc-v2.cfg",
            "mobilenetv2-yolo-fastest-voc-v2/MobileNetV2-YOLO-Fastest-voc-v2.weights",
            "mobilenetv2-yolo-fastest-voc-v2/voc.names",
        ),
    ]
    .into_iter()
    .map(|(n, c, w, names)| {
        (
            n,
            shared(&format!("models/{c}")),
            shared(&format!("models/{w}")),
            shared(&format!("models/{names}")),
        )
    })
    .collect()
}

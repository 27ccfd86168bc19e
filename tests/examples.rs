//! The examples as a user runs them: exit 0 with the documented outputs, non-zero with a clear
//! message on bad input. `cargo test` builds the examples next to the test binaries.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use std::path::PathBuf;
use std::process::{Command, Output};

fn example(name: &str) -> Command {
    // target/<profile>/deps/<test> -> target/<profile>/examples/<name>
    let mut path = std::env::current_exe().unwrap();
    path.pop();
    if path.ends_with("deps") {
        path.pop();
    }
    let exe = path.join("examples").join(name);
    assert!(
        exe.exists(),
        "{} not built (cargo test builds the examples)",
        exe.display()
    );
    // Cross-built tests (e.g. aarch64 under qemu-user) run the examples through the same
    // runner as themselves: `LIFEBUOY_EXAMPLE_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"`.
    match std::env::var("LIFEBUOY_EXAMPLE_RUNNER") {
        Ok(runner) if !runner.trim().is_empty() => {
            let mut words = runner.split_whitespace();
            let mut command = Command::new(words.next().unwrap_or_default());
            command.args(words).arg(exe);
            command
        }
        _ => Command::new(exe),
    }
}

fn ok(out: Output) -> String {
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        out.status.success(),
        "exit {:?}\nstdout:\n{stdout}\nstderr:\n{stderr}",
        out.status
    );
    stdout.to_string()
}

fn fails(out: Output, message: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure");
    assert!(
        stderr.contains(message),
        "stderr does not mention `{message}`:\n{stderr}"
    );
    assert!(!stderr.contains("panicked"), "panic:\n{stderr}");
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lifebuoy-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn model() -> (PathBuf, PathBuf, PathBuf) {
    let (_, cfg, weights, names) = support::shared_models().remove(0);
    (cfg, weights, names)
}

#[test]
fn detect_writes_annotated_images_and_schema_valid_json() {
    let (cfg, weights, names) = model();
    let dir = temp_dir("detect");
    let json = dir.join("report.json");
    let out = example("detect")
        .args([
            "--cfg".as_ref(),
            cfg.as_os_str(),
            "--weights".as_ref(),
            weights.as_os_str(),
            "--names".as_ref(),
            names.as_os_str(),
        ])
        .args([
            "--json".as_ref(),
            json.as_os_str(),
            "--out-dir".as_ref(),
            dir.as_os_str(),
        ])
        .arg(support::shared("images/person.jpg"))
        .arg(support::shared("images/dog.png"))
        .output()
        .unwrap();
    let stdout = ok(out);
    assert!(stdout.contains("person in the water"), "{stdout}");
    let annotated = image::open(dir.join("person.detections.png")).unwrap();
    assert_eq!((annotated.width(), annotated.height()), (640, 424));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let images = report.as_array().expect("an array of images");
    assert_eq!(images.len(), 2);
    for img in images {
        let obj = img.as_object().unwrap();
        let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "bearing_deg",
                "confidence_sum",
                "detections",
                "distance_m",
                "height",
                "identified",
                "image",
                "width"
            ]
        );
        assert!(img["image"].is_string() && img["width"].is_u64() && img["height"].is_u64());
        assert!(img["identified"].is_boolean() && img["confidence_sum"].is_f64());
        assert!(img["bearing_deg"].is_f64() || img["bearing_deg"].is_null());
        assert!(img["distance_m"].is_f64() || img["distance_m"].is_null());
        assert_eq!(
            img["identified"].as_bool().unwrap(),
            img["distance_m"].is_f64()
        );
        for d in img["detections"].as_array().unwrap() {
            let mut keys: Vec<&str> = d.as_object().unwrap().keys().map(String::as_str).collect();
            keys.sort_unstable();
            assert_eq!(keys, ["bbox", "class_id", "class_name", "confidence"]);
            assert!(
                d["class_id"].is_u64() && d["class_name"].is_string() && d["confidence"].is_f64()
            );
            let bbox: Vec<f64> = d["bbox"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(bbox.len(), 4);
            assert!(
                bbox[0] < bbox[2] && bbox[1] < bbox[3],
                "xmin < xmax, ymin < ymax: {bbox:?}"
            );
        }
    }
    assert_eq!(images[0]["identified"], true);
    assert_eq!(images[1]["width"], 768);
}

#[test]
fn detect_fails_clearly_on_missing_files() {
    let (cfg, weights, _) = model();
    let out = example("detect")
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg("/nonexistent.weights")
        .arg("x.png")
        .output()
        .unwrap();
    fails(out, "/nonexistent.weights");
    let out = example("detect")
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg("/nonexistent.png")
        .output()
        .unwrap();
    fails(out, "/nonexistent.png");
    let out = example("detect")
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg("--nms")
        .arg("bogus")
        .arg("x.png")
        .output()
        .unwrap();
    fails(out, "bogus");
    let help = ok(example("detect").arg("--help").output().unwrap());
    assert!(help.contains("--letterbox") && help.contains("--nms"));
}

#[test]
fn calibrate_recovers_a_known_line() {
    let dir = temp_dir("calibrate");
    // Faces (W = 30 cm) at D = 60 * W / w + 1.5 exactly.
    let mut csv = String::from("class,xmin,ymin,xmax,ymax,distance_m\n");
    for w in [60.0, 90.0, 150.0, 240.0, 400.0] {
        let side = w / 2f64.sqrt();
        csv.push_str(&format!(
            "face,100,100,{},{},{}\n",
            100.0 + side,
            100.0 + side,
            60.0 * 30.0 / w + 1.5
        ));
    }
    std::fs::write(dir.join("train.csv"), &csv).unwrap();
    let out = example("calibrate")
        .arg("--samples")
        .arg(dir.join("train.csv"))
        .arg("--test")
        .arg(dir.join("train.csv"))
        .args(["--image-size", "1920x1080", "--json"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_str(ok(out).trim()).unwrap();
    assert!((v["a"].as_f64().unwrap() - 60.0).abs() < 1e-9, "{v}");
    assert!((v["b"].as_f64().unwrap() - 1.5).abs() < 1e-9, "{v}");
    assert!(v["rmse_m"].as_f64().unwrap() < 1e-9 && v["test_rmse_m"].as_f64().unwrap() < 1e-9);
    std::fs::write(
        dir.join("bad.csv"),
        "class,xmin,ymin,xmax,ymax,distance_m\nface,1,2,3\n",
    )
    .unwrap();
    let out = example("calibrate")
        .arg("--samples")
        .arg(dir.join("bad.csv"))
        .args(["--image-size", "1920x1080"])
        .output()
        .unwrap();
    fails(out, "line 2");
}

#[test]
fn rescue_runs_a_folder_in_name_order() {
    let (cfg, weights, names) = model();
    let dir = temp_dir("rescue");
    std::fs::copy(
        support::shared("images/person.png"),
        dir.join("frame_002.png"),
    )
    .unwrap();
    std::fs::copy(
        support::shared("images/eagle.png"),
        dir.join("frame_001.png"),
    )
    .unwrap();
    let out = example("rescue")
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg("--names")
        .arg(&names)
        .args(["--speed", "1.5", "--fps", "5"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = ok(out);
    let lines: Vec<&str> = stdout.lines().collect();
    assert!(
        lines[1].starts_with("frame_001.png") && lines[1].contains(" no "),
        "{stdout}"
    );
    assert!(
        lines[2].starts_with("frame_002.png") && lines[2].contains(" yes "),
        "{stdout}"
    );
    assert!(
        stdout.contains("2 frames, person identified in 1 (first at frame 2)"),
        "{stdout}"
    );
    let out = example("rescue")
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg(temp_dir("rescue-empty"))
        .output()
        .unwrap();
    fails(out, "no png/jpg/jpeg frames");
}

#[test]
fn dump_heads_writes_one_npy_per_yolo_layer() {
    let (cfg, weights, _) = model();
    let dir = temp_dir("dump");
    let input = lifebuoy::core::npy::write_npy(
        &[1, 3, 320, 320],
        &lifebuoy::core::darknet::random::uniform_f32(1, 3 * 320 * 320),
    );
    std::fs::write(dir.join("x.npy"), input).unwrap();
    let out = example("dump_heads")
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg("--input")
        .arg(dir.join("x.npy"))
        .arg("--out")
        .arg(dir.join("heads"))
        .output()
        .unwrap();
    ok(out);
    for (layer, side) in [(121, 10), (130, 20)] {
        let head = lifebuoy::core::npy::read_npy(
            &std::fs::read(dir.join(format!("heads/head_{layer}.npy"))).unwrap(),
        )
        .unwrap();
        assert_eq!(head.shape, vec![1, 255, side, side]);
    }
    std::fs::write(
        dir.join("small.npy"),
        lifebuoy::core::npy::write_npy(&[1, 3, 32, 32], &vec![0.0; 3 * 32 * 32]),
    )
    .unwrap();
    let out = example("dump_heads")
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg("--input")
        .arg(dir.join("small.npy"))
        .arg("--out")
        .arg(dir.join("heads"))
        .output()
        .unwrap();
    fails(out, "expects [batch, 3, 320, 320]");
}

#[test]
fn detect_takes_a_config_file_and_names_a_bad_key() {
    let (cfg, weights, names) = model();
    let dir = temp_dir("config");
    let run = |config: &std::path::Path, extra: &[&str]| {
        example("detect")
            .arg("--cfg")
            .arg(&cfg)
            .arg("--weights")
            .arg(&weights)
            .arg("--names")
            .arg(&names)
            .arg("--config")
            .arg(config)
            .args(extra)
            .arg(support::shared("images/dog.png"))
            .output()
            .unwrap()
    };
    let count = |stdout: &str| {
        stdout
            .lines()
            .next()
            .and_then(|l| l.split(": ").nth(1))
            .and_then(|l| l.split(' ').next())
            .and_then(|n| n.parse::<usize>().ok())
            .unwrap_or_else(|| panic!("no detection count in {stdout}"))
    };
    // The shipped example file is the default: the same detections as without it.
    let shipped = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("cfg/pipeline.toml");
    let all = count(&ok(run(&shipped, &[])));
    assert!(all >= 2, "dog.png holds several objects");
    // A stricter threshold from the file keeps fewer; the flag overrides the file.
    let strict = dir.join("strict.toml");
    std::fs::write(&strict, "[detect]\nthresh = 0.9\n").unwrap();
    assert!(count(&ok(run(&strict, &[]))) < all);
    assert_eq!(count(&ok(run(&strict, &["--thresh", "0.25"]))), all);
    // A misspelled key and an impossible value are errors naming the key.
    let typo = dir.join("typo.toml");
    std::fs::write(&typo, "[ranging.camera]\nfov_dg = 90.0\n").unwrap();
    fails(run(&typo, &[]), "fov_dg");
    let range = dir.join("range.json");
    std::fs::write(&range, "{\"ranging\": {\"camera\": {\"fov_deg\": 200}}}").unwrap();
    fails(run(&range, &[]), "fov_deg");
}

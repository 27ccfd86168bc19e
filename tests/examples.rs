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

/// A fresh directory for one test, removed when the test passes (kept for inspection when
/// it fails).
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

fn temp_dir(name: &str) -> TempDir {
    let dir = std::env::temp_dir().join(format!("lifebuoy-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    TempDir(dir)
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
    let (cfg, weights, _) = model();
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
    let out = rescue(
        &[
            os("--speed"),
            os("1.5"),
            os("--fps"),
            os("5"),
            dir.as_os_str(),
        ],
        None,
    );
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
    let empty = temp_dir("rescue-empty");
    let out = example("rescue")
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg(empty.as_os_str())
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

/// Runs `rescue` on the shared model with `args`, returning the process output.
fn rescue(args: &[&std::ffi::OsStr], stdin: Option<Vec<u8>>) -> Output {
    use std::io::Write as _;
    let (cfg, weights, names) = model();
    let mut command = example("rescue");
    command
        .arg("--cfg")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg("--names")
        .arg(&names)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    command.stdin(if stdin.is_some() {
        std::process::Stdio::piped()
    } else {
        std::process::Stdio::null()
    });
    let mut child = command.spawn().unwrap();
    if let Some(bytes) = stdin {
        let mut pipe = child.stdin.take().unwrap();
        // Written from a thread: the child reads while it writes its records.
        std::thread::spawn(move || {
            let _ = pipe.write_all(&bytes);
        });
    }
    child.wait_with_output().unwrap()
}

fn records(jsonl: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(jsonl)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn ffmpeg(args: &[&str]) {
    let out = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y"])
        .args(args)
        .output()
        .expect("ffmpeg (Debian package `ffmpeg`) is needed by this test");
    assert!(
        out.status.success(),
        "ffmpeg {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Five 640x480 PNG frames made from the shared images (a person, other scenes, the person).
fn same_size_frames(name: &str) -> TempDir {
    let dir = temp_dir(name);
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for (i, image) in ["person", "dog", "horses", "eagle", "person"]
        .iter()
        .enumerate()
    {
        let src = support::shared(&format!("images/{image}.png"));
        let dst = frames.join(format!("frame_{:03}.png", i + 1));
        ffmpeg(&[
            "-i",
            src.to_str().unwrap(),
            "-vf",
            "scale=640:480,format=rgb24",
            dst.to_str().unwrap(),
        ]);
    }
    dir
}

fn os(s: &str) -> &std::ffi::OsStr {
    std::ffi::OsStr::new(s)
}

#[test]
fn rescue_keeps_going_through_bad_frames_and_writes_one_record_per_frame() {
    let dir = temp_dir("rescue-bad-frames");
    let good = support::shared("images/person.png");
    std::fs::copy(&good, dir.join("f1.png")).unwrap();
    let jpeg = std::fs::read(support::shared("images/person.jpg")).unwrap();
    std::fs::write(dir.join("f2.jpg"), &jpeg[..5000]).unwrap(); // truncated
    std::fs::write(dir.join("f3.jpg"), b"").unwrap(); // zero bytes
    std::fs::write(dir.join("f4.jpg"), b"not an image\n").unwrap(); // text named .jpg
    std::fs::copy(&good, dir.join("f5.png")).unwrap();
    let jsonl = dir.join("run.jsonl");
    let out = rescue(
        &[
            os("--speed"),
            os("1.0"),
            os("--jsonl"),
            jsonl.as_os_str(),
            dir.as_os_str(),
        ],
        None,
    );
    let stdout = ok(out);
    let records = records(&jsonl);
    assert_eq!(records.len(), 5, "{stdout}");
    for (i, r) in records.iter().enumerate() {
        assert_eq!(r["frame"], i as u64);
        assert_eq!(r["schema"], 2);
        let bad = (1..=3).contains(&i);
        assert_eq!(r["error"].is_string(), bad, "{r}");
        assert_eq!(r["identified"], !bad, "{r}");
        // The same person in f0 and f5: one track, the target, kept through the bad frames.
        assert_eq!(r["target"], 1, "{r}");
        let persons = r["persons"].as_array().unwrap();
        assert_eq!(persons.len(), 1, "{r}");
        assert_eq!(persons[0]["id"], 1, "{r}");
        assert_eq!(
            persons[0]["parts"].as_array().unwrap().is_empty(),
            bad,
            "{r}"
        );
        assert!(r["level"].is_string() && r["speed_mps"].is_number(), "{r}");
    }
    assert!(records[1]["error"].as_str().unwrap().contains("f2.jpg"));
    // Faults advance the filter by prediction: 1 m/s over 0.1 s per frame.
    let d0 = records[0]["distance_filtered_m"].as_f64().unwrap();
    let d3 = records[3]["distance_filtered_m"].as_f64().unwrap();
    assert!((d0 - 0.3 - d3).abs() < 1e-9, "{d0} {d3}");
    assert!(stdout.contains("2 frames processed, 3 failed"), "{stdout}");
}

#[test]
fn a_lossless_video_gives_the_folders_detections_and_h264_comes_close() {
    let dir = same_size_frames("rescue-video");
    let frames = dir.join("frames");
    let pattern = frames.join("frame_%03d.png");
    let mkv = dir.join("frames.mkv");
    let mp4 = dir.join("frames.mp4");
    let pattern = pattern.to_str().unwrap();
    ffmpeg(&[
        "-framerate",
        "5",
        "-i",
        pattern,
        "-c:v",
        "ffv1",
        "-pix_fmt",
        "bgr0",
        mkv.to_str().unwrap(),
    ]);
    ffmpeg(&[
        "-framerate",
        "5",
        "-i",
        pattern,
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-crf",
        "18",
        mp4.to_str().unwrap(),
    ]);
    let run = |source: &std::path::Path, name: &str| {
        let jsonl = dir.join(name);
        ok(rescue(
            &[
                os("--fps"),
                os("5"),
                os("--jsonl"),
                jsonl.as_os_str(),
                source.as_os_str(),
            ],
            None,
        ));
        records(&jsonl)
    };
    let folder = run(&frames, "folder.jsonl");
    let video = run(&mkv, "mkv.jsonl");
    let h264 = run(&mp4, "mp4.jsonl");
    assert_eq!(folder.len(), 5);
    assert_eq!(video.len(), 5);
    assert_eq!(h264.len(), 5);
    for ((f, v), h) in folder.iter().zip(&video).zip(&h264) {
        // FFV1 is lossless in RGB: the same pixels, the same detections, to the last bit.
        assert_eq!(f["detections"], v["detections"], "frame {}", f["frame"]);
        // The stream's own timestamps (5 fps) equal the folder's 1/fps.
        assert_eq!(f["t_s"], v["t_s"]);
        assert_eq!(f["t_s"], h["t_s"]);
        // H.264 (crf 18, 4:2:0) changes pixels: every folder detection above 0.5 has one of
        // the same class with IoU >= 0.85 and |dconf| <= 0.1 (measured on these frames with
        // Debian's ffmpeg 5.1 / libx264: min IoU 0.905, max |dconf| 0.061).
        assert_eq!(f["identified"], h["identified"]);
        for d in f["detections"].as_array().unwrap() {
            if d["confidence"].as_f64().unwrap() <= 0.5 {
                continue;
            }
            let close = h["detections"].as_array().unwrap().iter().any(|e| {
                e["class_id"] == d["class_id"]
                    && iou(&d["bbox"], &e["bbox"]) >= 0.85
                    && (e["confidence"].as_f64().unwrap() - d["confidence"].as_f64().unwrap()).abs()
                        <= 0.1
            });
            assert!(
                close,
                "frame {}: {d} not in {}",
                f["frame"], h["detections"]
            );
        }
    }
}

fn iou(a: &serde_json::Value, b: &serde_json::Value) -> f64 {
    let v = |x: &serde_json::Value| -> lifebuoy::BBox<f64> {
        let c: Vec<f64> = x
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        lifebuoy::BBox::new(c[0], c[1], c[2], c[3])
    };
    v(a).iou(&v(b))
}

#[test]
fn raw_frames_on_stdin_give_the_files_detections_and_a_cut_stream_ends_cleanly() {
    let dir = same_size_frames("rescue-raw");
    let frames = dir.join("frames");
    let raw_of = |pix_fmt: &str| {
        let path = dir.join(format!("frames.{pix_fmt}"));
        let pattern = frames.join("frame_%03d.png");
        ffmpeg(&[
            "-i",
            pattern.to_str().unwrap(),
            "-f",
            "rawvideo",
            "-pix_fmt",
            pix_fmt,
            path.to_str().unwrap(),
        ]);
        std::fs::read(path).unwrap()
    };
    let folder_jsonl = dir.join("folder.jsonl");
    ok(rescue(
        &[os("--jsonl"), folder_jsonl.as_os_str(), frames.as_os_str()],
        None,
    ));
    let folder = records(&folder_jsonl);
    // --no-drop: every frame of the piped stream, in order (a live run may drop frames while
    // the detector is busy; the last test case runs that way).
    for (pix_fmt, cut, no_drop) in [
        ("rgb24", false, true),
        ("yuv420p", false, true),
        ("rgb24", true, true),
        ("rgb24", false, false),
    ] {
        let mut bytes = raw_of(pix_fmt);
        if cut {
            // Four frames and half of the fifth.
            bytes.truncate(640 * 480 * 3 * 4 + 1000);
        }
        let jsonl = dir.join(format!("{pix_fmt}-{cut}-{no_drop}.jsonl"));
        let out = rescue(
            &[
                os(if no_drop { "--no-drop" } else { "--realtime" }),
                os("--raw"),
                os(pix_fmt),
                os("--size"),
                os("640x480"),
                os("--jsonl"),
                jsonl.as_os_str(),
                os("-"),
            ],
            Some(bytes),
        );
        ok(out);
        let raw = records(&jsonl);
        // Real time: a frame may be dropped while the detector is busy, never reordered.
        assert!(
            raw.windows(2)
                .all(|w| w[0]["frame"].as_u64() < w[1]["frame"].as_u64())
        );
        assert_eq!(raw.last().unwrap()["frame"], 4);
        if no_drop {
            assert_eq!(raw.len(), 5);
        }
        for r in &raw {
            let i = r["frame"].as_u64().unwrap() as usize;
            if cut && i == 4 {
                assert!(
                    r["error"]
                        .as_str()
                        .unwrap()
                        .contains("ended inside frame 4"),
                    "{r}"
                );
                continue;
            }
            let f = &folder[i];
            if pix_fmt == "rgb24" {
                assert_eq!(r["detections"], f["detections"], "frame {i}");
            } else {
                // yuv420p halves the chroma resolution: same identification, boxes IoU >= 0.9
                // (measured: min IoU 0.933, max |dconf| 0.022 over the detections above 0.5).
                assert_eq!(r["identified"], f["identified"], "frame {i}");
                for d in f["detections"].as_array().unwrap() {
                    if d["confidence"].as_f64().unwrap() > 0.5 {
                        assert!(
                            r["detections"]
                                .as_array()
                                .unwrap()
                                .iter()
                                .any(|e| e["class_id"] == d["class_id"]
                                    && iou(&d["bbox"], &e["bbox"]) >= 0.9)
                        );
                    }
                }
            }
        }
    }
}

/// A folder of good and bad frames, run with --speed 1 into `dir/run.jsonl`.
fn recorded_run(name: &str) -> (TempDir, PathBuf) {
    let dir = temp_dir(name);
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for (i, image) in ["person.png", "eagle.png", "", "person.jpg", "person.png"]
        .iter()
        .enumerate()
    {
        let dst = frames.join(format!(
            "f{i}.{}",
            if image.is_empty() {
                "jpg"
            } else {
                &image[image.len() - 3..]
            }
        ));
        if image.is_empty() {
            std::fs::write(dst, b"").unwrap();
        } else {
            std::fs::copy(support::shared(&format!("images/{image}")), dst).unwrap();
        }
    }
    let jsonl = dir.join("run.jsonl");
    ok(rescue(
        &[
            os("--speed"),
            os("1.0"),
            os("--fps"),
            os("2"),
            os("--jsonl"),
            jsonl.as_os_str(),
            frames.as_os_str(),
        ],
        None,
    ));
    (dir, jsonl)
}

#[test]
fn the_speed_log_sets_the_own_speed_by_frame_or_over_time() {
    let dir = temp_dir("speed-log");
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for name in ["f0.png", "f1.png", "f2.png"] {
        std::fs::copy(support::shared("images/person.png"), frames.join(name)).unwrap();
    }
    // At 10 frames/s the frames are at t = 0, 0.1 and 0.2 s.
    let speeds = |log: &str| -> Vec<f64> {
        let (csv, jsonl) = (dir.join("speeds.csv"), dir.join("run.jsonl"));
        std::fs::write(&csv, log).unwrap();
        let args = [
            os("--speed"),
            os("2.0"),
            os("--speed-log"),
            csv.as_os_str(),
            os("--jsonl"),
            jsonl.as_os_str(),
            frames.as_os_str(),
        ];
        ok(rescue(&args, None));
        records(&jsonl)
            .iter()
            .map(|r| r["own_speed_mps"].as_f64().unwrap())
            .collect()
    };
    assert_eq!(
        speeds("t_s,own_speed_mps\n0.05,3.5\n0.15,1.25\n"),
        [2.0, 3.5, 1.25]
    );
    assert_eq!(speeds("frame,own_speed_mps\nf1.png,4.0\n"), [2.0, 4.0, 4.0]);
    let csv = dir.join("bad.csv");
    std::fs::write(&csv, "t_s,own_speed_mps\n0.5,1.0\n0.2,1.0\n").unwrap();
    fails(
        rescue(
            &[os("--speed-log"), csv.as_os_str(), frames.as_os_str()],
            None,
        ),
        "bad.csv:3: times must not decrease",
    );
}

#[test]
fn a_simulated_mission_replays_to_the_same_persons_targets_and_commands() {
    let dir = temp_dir("simulate");
    let (mission, records_path) = (dir.join("mission.jsonl"), dir.join("records.jsonl"));
    let config = dir.join("sim.toml");
    let stdout = ok(example("simulate")
        .arg("two_far_apart")
        .arg("--out")
        .arg(&mission)
        .arg("--jsonl")
        .arg(&records_path)
        .arg("--config-out")
        .arg(&config)
        .output()
        .unwrap());
    assert!(stdout.contains("person 1: closest approach 0."), "{stdout}");
    let replayed = dir.join("replayed.jsonl");
    ok(example("rescue")
        .arg("--replay")
        .arg(&mission)
        .arg("--config")
        .arg(&config)
        .arg("--jsonl")
        .arg(&replayed)
        .output()
        .unwrap());
    let (a, b) = (records(&records_path), records(&replayed));
    assert_eq!(a.len(), 200);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        for key in [
            "persons",
            "target",
            "bearing_deg",
            "distance_filtered_m",
            "level",
            "heading_deg",
        ] {
            assert_eq!(x[key], y[key], "frame {} key {key}", x["frame"]);
        }
    }
    // Both people are tracked apart from the first frame, and the nearer one is the target.
    let first = &a[0];
    assert_eq!(first["target"], 1);
    let persons = first["persons"].as_array().unwrap();
    let ids: Vec<_> = persons.iter().map(|p| p["id"].as_u64()).collect();
    assert_eq!(ids, [Some(1), Some(2)], "{first}");
    for p in persons {
        for key in [
            "identified",
            "confidence_sum",
            "bearing_deg",
            "distance_m",
            "distance_filtered_m",
            "parts",
        ] {
            assert!(p.get(key).is_some(), "{key}: {p}");
        }
    }
    fails(
        example("simulate")
            .arg("no_such_scenario")
            .output()
            .unwrap(),
        "unknown scenario `no_such_scenario`",
    );
}

#[test]
fn replaying_a_run_gives_its_commands_without_a_model() {
    let (dir, run) = recorded_run("rescue-replay");
    let replayed = dir.join("replay.jsonl");
    let out = example("rescue")
        .arg("--replay")
        .arg(&run)
        .arg("--jsonl")
        .arg(&replayed)
        .output()
        .unwrap();
    ok(out);
    let (a, b) = (records(&run), records(&replayed));
    assert_eq!(a.len(), 5);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        for key in [
            "frame",
            "source",
            "t_s",
            "own_speed_mps",
            "width",
            "height",
            "detections",
            "identified",
            "confidence_sum",
            "bearing_deg",
            "distance_m",
            "distance_filtered_m",
            "level",
            "speed_mps",
            "heading_deg",
            "lost",
            "error",
            "persons",
            "target",
        ] {
            assert_eq!(x[key], y[key], "frame {} key {key}", x["frame"]);
        }
    }
    assert!(a[2]["error"].is_string());
    // A hand-written file: only t_s, width, height, own_speed_mps, detections; a bad line is
    // a record naming it, and the loop goes on.
    let person = &a[0]["detections"];
    let hand = dir.join("hand.jsonl");
    std::fs::write(
        &hand,
        format!(
            "{{\"t_s\": 0.0, \"width\": 640, \"height\": 424, \"own_speed_mps\": 1.0, \"detections\": {person}}}\n\
             {{\"t_s\": 0.5, \"width\": 640}}\n\
             {{\"t_s\": 1.0, \"width\": 640, \"height\": 424, \"detections\": []}}\n"
        ),
    )
    .unwrap();
    let out_path = dir.join("hand-out.jsonl");
    ok(example("rescue")
        .arg("--replay")
        .arg(&hand)
        .arg("--jsonl")
        .arg(&out_path)
        .output()
        .unwrap());
    let h = records(&out_path);
    assert_eq!(h.len(), 3);
    assert_eq!(h[0]["identified"], true);
    assert_eq!(h[0]["bearing_deg"], a[0]["bearing_deg"]);
    assert!(
        h[1]["error"].as_str().unwrap().starts_with("line 2:"),
        "{}",
        h[1]
    );
    assert_eq!(
        (h[2]["identified"].clone(), h[2]["frame"].clone()),
        (false.into(), 2.into())
    );
}

/// A UDP socket on an ephemeral localhost port that waits up to 20 s per datagram, and its
/// address.
fn udp_listener() -> (std::net::UdpSocket, String) {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(std::time::Duration::from_secs(20)))
        .unwrap();
    let addr = socket.local_addr().unwrap().to_string();
    (socket, addr)
}

#[test]
fn records_go_out_as_udp_datagrams() {
    let (socket, addr) = udp_listener();
    let (autopilot, autopilot_addr) = udp_listener();
    let (dir, run) = recorded_run("rescue-udp");
    let jsonl = dir.join("udp.jsonl");
    ok(rescue(
        &[
            os("--speed"),
            os("1.0"),
            os("--fps"),
            os("2"),
            os("--udp"),
            os(&addr),
            os("--mavlink"),
            os(&autopilot_addr),
            os("--jsonl"),
            jsonl.as_os_str(),
            dir.join("frames").as_os_str(),
        ],
        None,
    ));
    let lines = std::fs::read_to_string(&jsonl).unwrap();
    let mut buf = vec![0u8; 65536];
    for line in lines.lines() {
        let n = socket.recv(&mut buf).unwrap();
        let datagram: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
        let expected: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(datagram, expected);
    }
    assert_eq!(records(&run).len(), lines.lines().count());
    // MAVLink: a heartbeat first (message id 0), then one SET_POSITION_TARGET_LOCAL_NED (#84)
    // per record, each carrying the record's commanded speed; more heartbeats (1 Hz) may come
    // between them when the run takes over a second (e.g. under qemu).
    let first = autopilot.recv(&mut buf).unwrap();
    assert_eq!((buf[0], buf[7]), (0xfd, 0), "{:02x?}", &buf[..first]);
    for line in lines.lines() {
        let record: serde_json::Value = serde_json::from_str(line).unwrap();
        let n = loop {
            let n = autopilot.recv(&mut buf).unwrap();
            if buf[7] != 0 {
                break n;
            }
        };
        assert_eq!((buf[0], buf[7]), (0xfd, 84), "{:02x?}", &buf[..n]);
        // vx is the f32 at payload offset 16 (after time_boot_ms and x, y, z).
        let vx = f32::from_le_bytes(buf[10 + 16..10 + 20].try_into().unwrap());
        assert_eq!(
            f64::from(vx),
            record["speed_mps"].as_f64().unwrap(),
            "{n} bytes"
        );
    }
}

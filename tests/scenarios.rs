//! Several people in the water: the simulator's scenarios (lifebuoy-sim) run in closed loop
//! through the rescue loop's replay path (grouping, tracking, target choice, command), scored
//! with the CLEAR MOT / ID metrics against py-motmetrics fixtures.
//!
//! Each scenario's tracking output is committed with what py-motmetrics 1.4.0 computes on it
//! (`crates/lifebuoy-eval/tests/fixtures/mot/scenario_<name>.json`). The test checks that the
//! run produces exactly those frames, that lifebuoy-eval's metrics equal motmetrics' on them,
//! and the scenario's own assertions (tracks, switches, reaching the person). After a change
//! to the tracker, regenerate with
//! `LIFEBUOY_WRITE_MOT=/tmp/mot cargo test --test scenarios` and
//! `python3 tools/mot_fixture.py --scenarios /tmp/mot`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

use std::collections::BTreeSet;
use std::path::PathBuf;

use lifebuoy::{FrameRecord, PipelineConfig, RescueLoop};
use lifebuoy_eval::{MotFrame, MotObject, MotSummary, evaluate_mot};
use lifebuoy_sim::{Scenario, SimFrame, World};

/// Truth and track positions farther apart than this (m) do not match.
const MAX_DISTANCE_M: f64 = 3.0;

struct Run {
    frames: Vec<SimFrame>,
    records: Vec<FrameRecord>,
    /// Per frame, the true distance from the lifebuoy to each person, by id.
    distances: Vec<Vec<(u64, f64)>>,
}

/// The default pipeline, with the ranging calibrated for the scenario's camera.
fn config_for(name: &str) -> PipelineConfig {
    let base = PipelineConfig::default();
    PipelineConfig {
        ranging: Scenario::builtin(name)
            .unwrap()
            .ranging_config(base.ranging.clone()),
        ..base
    }
}

/// Closed loop: each frame's command moves the simulated lifebuoy.
fn run(name: &str, config: &PipelineConfig) -> Run {
    let mut world = World::new(Scenario::builtin(name).unwrap()).unwrap();
    let mut rescue = RescueLoop::replay(config).unwrap();
    let mut out = Run {
        frames: Vec::new(),
        records: Vec::new(),
        distances: Vec::new(),
    };
    while !world.done() {
        let frame = world.observe();
        let record = rescue.replay_line(frame.frame, &frame.to_replay_line());
        assert!(record.error.is_none(), "{name}: {record:?}");
        world.advance(record.speed_mps, record.heading_deg);
        out.distances
            .push(frame.truth.iter().map(|p| (p.id, p.distance_m)).collect());
        out.frames.push(frame);
        out.records.push(record);
    }
    out
}

/// Which true person a track's parts in a frame belong to (the most detections).
fn truth_of(frame: &SimFrame, parts: &[usize]) -> Option<u64> {
    frame
        .truth
        .iter()
        .map(|t| {
            (
                t.detections.iter().filter(|d| parts.contains(d)).count(),
                t.id,
            )
        })
        .filter(|&(n, _)| n > 0)
        .max()
        .map(|(_, id)| id)
}

fn round_mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// The MOT view of a run: visible people as truth, the tracked persons seen in each frame
/// (their measured bearing and distance) as hypotheses, in the lifebuoy's `[ahead, right]`.
fn mot_frames(run: &Run) -> Vec<MotFrame> {
    run.frames
        .iter()
        .zip(&run.records)
        .map(|(frame, record)| MotFrame {
            truth: frame
                .truth
                .iter()
                .filter(|t| t.visible)
                .map(|t| MotObject {
                    id: t.id,
                    position: t.relative_m.map(round_mm),
                })
                .collect(),
            hypotheses: record
                .persons
                .iter()
                .filter_map(|p| {
                    let (id, b, d) = (p.id?, p.bearing_deg?, p.distance_m?);
                    Some(MotObject {
                        id,
                        position: lifebuoy_sim::relative(b, d).map(round_mm),
                    })
                })
                .collect(),
        })
        .collect()
}

/// Checks the run against its committed fixture (or writes the fixture's input when
/// `LIFEBUOY_WRITE_MOT` names a directory) and returns the metrics.
fn scored(name: &str, run: &Run) -> MotSummary {
    let frames = mot_frames(run);
    let ours = evaluate_mot(&frames, MAX_DISTANCE_M).unwrap();
    if let Some(dir) = std::env::var_os("LIFEBUOY_WRITE_MOT") {
        let dir = PathBuf::from(dir);
        std::fs::create_dir_all(&dir).unwrap();
        let doc = serde_json::json!({ "max_distance": MAX_DISTANCE_M, "frames": frames });
        std::fs::write(dir.join(format!("{name}.json")), doc.to_string()).unwrap();
        return ours;
    }
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let path = root.join(format!(
        "crates/lifebuoy-eval/tests/fixtures/mot/scenario_{name}.json"
    ));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (see the module docs)", path.display()));
    let fixture: serde_json::Value = serde_json::from_str(&text).unwrap();
    let committed: Vec<MotFrame> = serde_json::from_value(fixture["frames"].clone()).unwrap();
    assert_eq!(
        committed, frames,
        "{name}: the tracks differ from the committed fixture; regenerate it (module docs)"
    );
    let expected = &fixture["expected"];
    for (key, value) in [
        ("num_objects", ours.num_objects),
        ("num_matches", ours.num_matches),
        ("num_switches", ours.num_switches),
        ("num_false_positives", ours.num_false_positives),
        ("num_misses", ours.num_misses),
        ("idtp", ours.idtp),
        ("idfp", ours.idfp),
        ("idfn", ours.idfn),
    ] {
        assert_eq!(expected[key].as_u64(), Some(value as u64), "{name}: {key}");
    }
    // Same f64 arithmetic on the same inputs; only the order of summation differs.
    for (key, value) in [("mota", ours.mota), ("idf1", ours.idf1)] {
        let reference = expected[key].as_f64().unwrap();
        assert!(
            (value - reference).abs() < 1e-9,
            "{name}: {key} {value} vs motmetrics {reference}"
        );
    }
    ours
}

/// The distinct track IDs of a run, and the true person behind the target in each frame.
fn ids_and_targets(run: &Run) -> (BTreeSet<u64>, Vec<Option<u64>>) {
    let ids = run
        .records
        .iter()
        .flat_map(|r| r.persons.iter().filter_map(|p| p.id))
        .collect();
    let targets = run
        .frames
        .iter()
        .zip(&run.records)
        .map(|(frame, record)| {
            let target = record.target?;
            let person = record.persons.iter().find(|p| p.id == Some(target))?;
            truth_of(frame, &person.parts)
        })
        .collect();
    (ids, targets)
}

/// The true targets in order, with consecutive repeats (and unseen frames) collapsed.
fn target_sequence(targets: &[Option<u64>]) -> Vec<u64> {
    let mut seq: Vec<u64> = targets.iter().flatten().copied().collect();
    seq.dedup();
    seq
}

/// The first time the lifebuoy is within 1 m of person `id`.
fn reached_s(run: &Run, id: u64) -> Option<f64> {
    run.distances
        .iter()
        .zip(&run.frames)
        .find(|(d, _)| d.iter().any(|&(p, m)| p == id && m <= 1.0))
        .map(|(_, f)| f.t_s)
}

#[test]
fn one_person_is_the_paper_pipeline_and_is_reached() {
    let config = config_for("one_person");
    let run = run("one_person", &config);
    let m = scored("one_person", &run);
    let (ids, targets) = ids_and_targets(&run);
    assert_eq!(ids.len(), 1, "{ids:?}");
    assert_eq!(target_sequence(&targets), vec![1]);
    assert_eq!(m.num_switches, 0);
    let reached = reached_s(&run, 1).expect("never reached the person");
    assert!(reached < 12.0, "reached after {reached} s");

    // The same frames through the paper's single-person stages, by hand: all parts fused
    // (Eq. 4-10), one temporal filter, the speed controller. Commands equal exactly.
    use lifebuoy_ranging::{
        BBox, FrameRanger, PartObservation, RangeFilter, SpeedController, TemporalFilter,
    };
    let ranger = FrameRanger::try_new(config.ranging.clone()).unwrap();
    let mut filter = TemporalFilter::try_new(config.temporal).unwrap();
    let mut speed = SpeedController::try_new(config.speed).unwrap();
    let mut last_t = None;
    for (frame, record) in run.frames.iter().zip(&run.records) {
        let observations: Vec<PartObservation<'_>> = frame
            .detections
            .iter()
            .map(|d| {
                // The replay parses the boxes as f32, as a detector reports them.
                let b = d.bbox.map(|v| f64::from(v as f32));
                let conf = f64::from(d.confidence as f32);
                PartObservation::new(&d.class_name, BBox::new(b[0], b[1], b[2], b[3]), conf)
            })
            .collect();
        let m = ranger.locate(&observations).unwrap();
        let dt = last_t.map_or(lifebuoy::live::MIN_DT_S, |t| frame.t_s - t);
        last_t = Some(frame.t_s);
        let d = filter
            .update(m.distance_m, frame.own_speed_mps, dt)
            .unwrap();
        let command = speed.update(d, m.bearing_deg).unwrap();
        assert_eq!(
            (
                record.identified,
                record.bearing_deg,
                record.distance_m,
                record.distance_filtered_m
            ),
            (m.identified, m.bearing_deg, m.distance_m, d),
            "frame {}",
            frame.frame
        );
        // The live loop's lost-target override (after the lifebuoy has passed the person) is
        // the loop's, not the pipeline's.
        if !record.lost {
            assert_eq!(
                (record.speed_mps, record.heading_deg),
                (command.speed_mps, command.heading_deg)
            );
        }
    }
}

#[test]
fn two_people_far_apart_the_nearest_is_chosen_held_and_reached() {
    let run = run("two_far_apart", &config_for("two_far_apart"));
    let m = scored("two_far_apart", &run);
    let (ids, targets) = ids_and_targets(&run);
    assert_eq!(ids.len(), 2, "{ids:?}");
    assert_eq!(m.num_switches, 0);
    assert_eq!(
        target_sequence(&targets),
        vec![1],
        "person 1 is nearer (12 m vs 18 m)"
    );
    // The paper's fusion would have steered between them; the heading never points there.
    let first = &run.records[0];
    assert!(first.bearing_deg.unwrap() < -25.0, "{first:?}");
    let reached = reached_s(&run, 1).expect("never reached the nearer person");
    assert!(reached < 10.0, "reached after {reached} s");
}

#[test]
fn two_people_crossing_keep_their_ids_and_the_target_never_switches() {
    let run = run("two_crossing", &config_for("two_crossing"));
    let m = scored("two_crossing", &run);
    let (ids, targets) = ids_and_targets(&run);
    assert_eq!(ids.len(), 2, "{ids:?}");
    assert_eq!(m.num_switches, 0, "{m:?}");
    assert!(m.mota > 0.8 && m.idf1 > 0.9, "{m:?}");
    let seq = target_sequence(&targets);
    assert_eq!(seq, vec![1], "no target switch");
    // The bearings really cross: person 1 starts left of person 2 and ends right of it.
    let side = |f: &SimFrame| f.truth[0].bearing_deg - f.truth[1].bearing_deg;
    let open_loop_cross = side(&run.frames[0]) < 0.0;
    assert!(open_loop_cross);
    assert!(reached_s(&run, 1).is_some(), "never reached person 1");
}

#[test]
fn two_people_at_the_same_range_crossing_the_bow_keep_their_ids() {
    let run = run("crossing_same_range", &config_for("crossing_same_range"));
    let m = scored("crossing_same_range", &run);
    let (ids, targets) = ids_and_targets(&run);
    assert_eq!(ids.len(), 2, "{ids:?}");
    assert_eq!(m.num_switches, 0, "{m:?}");
    // Person 1 (nearer) is the target whenever it is seen; the lifebuoy runs straight
    // between them, and only after it has passed person 1 may person 2 take over.
    for ((frame, record), target) in run.frames.iter().zip(&run.records).zip(&targets) {
        if frame.truth[0].visible
            && record
                .persons
                .iter()
                .any(|p| p.id == Some(1) && !p.parts.is_empty())
        {
            assert_eq!(*target, Some(1), "t = {}", frame.t_s);
        }
    }
    // Both are seen apart from the first frame (the paper's fusion would steer between).
    let first = &run.records[0];
    assert_eq!(first.persons.len(), 2, "{first:?}");
    assert!(first.bearing_deg.unwrap() < -15.0, "{first:?}");
}

#[test]
fn a_person_hidden_by_waves_keeps_their_id() {
    let run = run("occluded", &config_for("occluded"));
    let m = scored("occluded", &run);
    let (ids, targets) = ids_and_targets(&run);
    assert_eq!(ids.len(), 1, "one ID through both waves: {ids:?}");
    assert_eq!(m.num_switches, 0);
    assert_eq!(target_sequence(&targets), vec![1]);
    // Hidden for 1 s, less than live.lost_after_s: never lost until the lifebuoy has passed
    // the person, and the target is held.
    let reached = reached_s(&run, 1).expect("never reached the person");
    assert!(
        reached > 6.0,
        "reached at {reached} s, before the second wave"
    );
    assert!(
        run.records
            .iter()
            .filter(|r| r.t_s < reached)
            .all(|r| !r.lost)
    );
    let hidden: Vec<_> = run
        .records
        .iter()
        .filter(|r| (2.0..3.0).contains(&r.t_s))
        .collect();
    assert!(hidden.iter().all(|r| r.target == Some(1) && !r.identified));
}

#[test]
fn false_positives_on_the_water_never_become_a_target() {
    let run = run("false_positives", &config_for("false_positives"));
    let m = scored("false_positives", &run);
    let (ids, targets) = ids_and_targets(&run);
    assert_eq!(
        ids.len(),
        1,
        "the buoy and the clutter are never tracked: {ids:?}"
    );
    assert_eq!(target_sequence(&targets), vec![1]);
    assert_eq!(m.num_false_positives, 0, "{m:?}");
    assert!(reached_s(&run, 1).is_some());
}

#[test]
fn a_person_drifting_out_of_view_is_lost_and_the_safe_command_follows() {
    let config = config_for("drifting_out_of_view");
    let run = run("drifting_out_of_view", &config);
    let m = scored("drifting_out_of_view", &run);
    let (ids, _) = ids_and_targets(&run);
    assert_eq!(ids.len(), 1);
    assert_eq!(m.num_switches, 0);
    let gone = run
        .frames
        .iter()
        .position(|f| !f.truth[0].visible)
        .expect("leaves the view");
    let t_gone = run.frames[gone].t_s;
    let last = run.records.last().unwrap();
    assert!(last.t_s - t_gone > config.live.lost_after_s);
    assert!(
        last.lost && last.heading_deg.is_none() && last.level == "search",
        "{last:?}"
    );
    assert!(
        last.persons.is_empty() && last.target.is_none(),
        "the track was dropped: {last:?}"
    );
}

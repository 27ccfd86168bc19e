#!/usr/bin/env python3
"""Reference fixtures for lifebuoy-eval's multi-object-tracking metrics (src/mot.rs).

    pip install motmetrics==1.4.0 numpy scipy pandas
    python3 tools/mot_fixture.py
    LIFEBUOY_WRITE_MOT=/tmp/mot cargo test --test scenarios && python3 tools/mot_fixture.py --scenarios /tmp/mot

writes crates/lifebuoy-eval/tests/fixtures/mot/<name>.json (deterministic: fixed seeds). The Rust
test (crates/lifebuoy-eval/tests/motmetrics.rs) only reads the committed files; it never runs
Python.

Each file is `{"motmetrics_version", "max_distance", "frames": [{"truth": [{"id", "position"}],
"hypotheses": [...]}], "expected": {...}}`. `expected` holds what motmetrics computes with
`MOTAccumulator(auto_id=True)` fed, per frame, with `mm.distances.norm2squared_matrix(truth,
hypotheses, max_d2=max_distance * max_distance)` (SQUARED euclidean distances: MOTP is the mean
squared distance of the matches), and `mm.metrics.create().compute(...)`: num_frames,
num_objects, num_matches, num_switches, num_false_positives, num_misses, mota, motp, idtp, idfp,
idfn, idf1, num_unique_objects. Non-finite values (MOTA of a sequence without truth, MOTP without
matches, ...) are written as the strings "nan", "inf", "-inf" so that the files are plain JSON.

Sequences:
- `random_0` ... `random_7`: 2-6 truth objects on straight lines (with process noise) that enter
  and leave; hypotheses are truth + measurement noise, with misses, occasional outliers beyond
  the gate, false positives (single and short spurious tracks), id swaps between two tracks,
  track fragmentation (a new id for the same object), and a tracker that loses an object and
  comes back with a new id. Positions are rounded to 3 decimals before they are fed to
  motmetrics, so Rust reads the same float64s (serde_json parses such short decimals exactly).
  Each frame is checked to have no two equal gated squared distances and none within 1e-6 of the
  gate (the outcome of exact ties is solver-defined: SciPy here, a Hungarian in Rust); a frame
  that fails is nudged by 1 mm and checked again.
- `hand_swap`: two objects whose hypothesis ids swap mid-sequence (2 switches).
- `hand_edges`: empty frames, frames with only truths or only hypotheses, an object that leaves
  and comes back under another id (a switch), a previous match kept over a closer hypothesis, a
  hypothesis that was the last match of two truths (step 1 takes the earlier truth of the frame),
  and an assignment where greedy nearest matching would give fewer matches.
- `hand_false_positives`: hypotheses but no truth (MOTA -inf, MOTP nan, IDF1 0).
- `hand_empty`: no frames at all (MOTA, MOTP, IDF1 nan).
"""

import glob
import json
import math
import os
import sys
import warnings

import numpy as np

import motmetrics as mm

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "crates", "lifebuoy-eval",
                   "tests", "fixtures", "mot")
METRICS = ["num_frames", "num_objects", "num_matches", "num_switches", "num_false_positives",
           "num_misses", "mota", "motp", "idtp", "idfp", "idfn", "idf1", "num_unique_objects"]
COUNTS = [m for m in METRICS if m not in ("mota", "motp", "idf1")]


def r3(x):
    return float(round(float(x), 3))


def matrix(truth, hyps, max_distance):
    gt = np.array([p for _, p in truth], dtype=float).reshape(-1, 2)
    hy = np.array([p for _, p in hyps], dtype=float).reshape(-1, 2)
    return mm.distances.norm2squared_matrix(gt, hy, max_d2=max_distance * max_distance)


def frame_is_unambiguous(truth, hyps, max_distance):
    d = matrix(truth, hyps, max_distance)
    if d.size == 0:
        return True
    max_d2 = max_distance * max_distance
    full = np.sum((np.array([p for _, p in truth])[:, None] - np.array([p for _, p in hyps])[None]) ** 2, -1)
    if np.any(np.abs(full - max_d2) < 1e-6):
        return False
    vals = np.sort(d[np.isfinite(d)])
    return not np.any(np.diff(vals) < 1e-9)


def evaluate(frames, max_distance):
    acc = mm.MOTAccumulator(auto_id=True)
    for truth, hyps in frames:
        acc.update([i for i, _ in truth], [i for i, _ in hyps], matrix(truth, hyps, max_distance))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = mm.metrics.create().compute(acc, metrics=METRICS, name="seq")
    out = {}
    for m in METRICS:
        v = float(s[m].iloc[0])
        if m in COUNTS:
            assert v == int(v), (m, v)
            out[m] = int(v)
        elif math.isnan(v):
            out[m] = "nan"
        elif math.isinf(v):
            out[m] = "inf" if v > 0 else "-inf"
        else:
            out[m] = v
    return out


def random_sequence(seed):
    rng = np.random.RandomState(seed)
    n_frames = int(rng.randint(20, 61))
    n_obj = int(rng.randint(2, 7))
    max_distance = float(rng.choice([1.0, 1.5, 2.0]))
    sigma = float(rng.uniform(0.1, 0.35)) * max_distance
    objects = []
    for o in range(n_obj):
        start = int(rng.randint(0, n_frames // 3)) if rng.rand() < 0.6 else 0
        end = int(rng.randint(2 * n_frames // 3, n_frames + 1)) if rng.rand() < 0.6 else n_frames
        objects.append({
            "id": 1 + o,
            "start": start,
            "end": max(end, start + 5),
            "pos": rng.uniform(-6, 6, size=2),
            "vel": rng.uniform(-0.4, 0.4, size=2),
        })
    # Tracker ids: each object starts with its own id; events change the mapping.
    next_hid = [100]

    def new_hid():
        next_hid[0] += 1
        return next_hid[0]

    track = {o["id"]: new_hid() for o in objects}
    p_miss = float(rng.uniform(0.03, 0.15))
    p_fp = float(rng.uniform(0.05, 0.3))
    spurious = []  # [hid, pos, vel, frames_left]
    frames = []
    for t in range(n_frames):
        alive = [o for o in objects if o["start"] <= t < o["end"]]
        # Events on the tracker's id mapping.
        if len(alive) >= 2 and rng.rand() < 0.04:  # id swap
            a, b = rng.choice(len(alive), 2, replace=False)
            ia, ib = alive[a]["id"], alive[b]["id"]
            track[ia], track[ib] = track[ib], track[ia]
        if alive and rng.rand() < 0.04:  # fragmentation: new id for the same object
            track[alive[int(rng.randint(len(alive)))]["id"]] = new_hid()
        truth, hyps = [], []
        for o in alive:
            o["pos"] = o["pos"] + o["vel"] + rng.normal(0, 0.05, size=2)
            truth.append((o["id"], [r3(o["pos"][0]), r3(o["pos"][1])]))
            if rng.rand() < p_miss:
                continue
            noise = rng.normal(0, sigma, size=2)
            if rng.rand() < 0.04:  # outlier, usually beyond the gate
                noise = noise + rng.uniform(1.0, 2.5) * max_distance * np.sign(rng.normal(size=2))
            hp = o["pos"] + noise
            hyps.append((track[o["id"]], [r3(hp[0]), r3(hp[1])]))
        if rng.rand() < p_fp:  # single-frame false positive
            hp = rng.uniform(-8, 8, size=2)
            hyps.append((new_hid(), [r3(hp[0]), r3(hp[1])]))
        if rng.rand() < 0.05:  # spurious track
            spurious.append([new_hid(), rng.uniform(-8, 8, size=2), rng.uniform(-0.3, 0.3, size=2),
                             int(rng.randint(2, 8))])
        for s in spurious:
            if s[3] > 0:
                s[1] = s[1] + s[2]
                hyps.append((s[0], [r3(s[1][0]), r3(s[1][1])]))
                s[3] -= 1
        truth = [truth[i] for i in rng.permutation(len(truth))]
        hyps = [hyps[i] for i in rng.permutation(len(hyps))]
        tries = 0
        while not frame_is_unambiguous(truth, hyps, max_distance):
            tries += 1
            assert tries < 100, "could not break a tie"
            hyps = [(h, [r3(p[0] + 0.001 * rng.randint(-1, 2)), r3(p[1] + 0.001 * rng.randint(-1, 2))])
                    for h, p in hyps]
        frames.append((truth, hyps))
    return frames, max_distance


def hand_swap():
    frames = []
    for t in range(8):
        a, b = (10, 20) if t < 4 else (20, 10)
        x = float(t)
        frames.append(([(1, [x, 0.0]), (2, [x, 5.0])], [(a, [x + 0.1, 0.0]), (b, [x, 5.2])]))
    return frames, 1.0


def hand_edges():
    f = []
    f.append(([], []))
    f.append(([(1, [0.0, 0.0]), (2, [3.0, 0.0])], [(10, [0.1, 0.0]), (20, [3.0, 0.2])]))
    f.append(([(1, [0.1, 0.0]), (2, [3.1, 0.0])], []))  # only truths
    f.append(([], [(30, [9.0, 9.0])]))  # only a hypothesis
    # previous match 10 kept although 11 is closer
    f.append(([(1, [0.2, 0.0]), (2, [3.2, 0.0])], [(11, [0.25, 0.0]), (10, [0.9, 0.0]), (20, [3.3, 0.1])]))
    # truth 2 leaves; truth 1 is taken over by 20 (switch); 20 was truth 2's last match
    f.append(([(1, [0.3, 0.0])], [(20, [0.35, 0.05])]))
    # truth 2 returns: its last match 20 is present and in the gate of both truths; truth 2
    # comes first in this frame, so it takes 20 back in step 1, and truth 1 gets 10 in step 2
    # (a switch, its last match was 20)
    f.append(([(2, [0.6, 0.0]), (1, [0.4, 0.0])], [(20, [0.5, 0.0]), (10, [0.45, 0.3])]))
    # truth 3 appears under a new hypothesis; truth 2 comes back under 21 (switch)
    f.append(([(1, [0.5, 0.0]), (2, [3.4, 0.0]), (3, [6.0, 6.0])], [(10, [0.5, 0.1]), (21, [3.5, 0.0]), (40, [6.3, 6.1])]))
    # new truths 5 and 6: greedy nearest would pair 5-51 and leave 6 unmatched; the
    # assignment pairs 5-50 and 6-51
    f.append(([(5, [6.0, -6.0]), (6, [7.0, -6.0])], [(50, [5.2, -6.0]), (51, [6.1, -6.0])]))
    f.append(([], []))
    f.append(([(1, [0.6, 0.0])], [(10, [5.0, 5.0])]))  # out of the gate: miss + FP
    return f, 1.0


def hand_false_positives():
    return [([], [(5, [0.0, 0.0]), (6, [1.0, 1.0])]), ([], [(5, [0.1, 0.0])]), ([], [])], 1.0


def hand_empty():
    return [], 1.0


def write(name, frames, max_distance):
    expected = evaluate(frames, max_distance)
    lines = []
    for truth, hyps in frames:
        obj = {"truth": [{"id": i, "position": p} for i, p in truth],
               "hypotheses": [{"id": i, "position": p} for i, p in hyps]}
        lines.append(json.dumps(obj, separators=(",", ":"), allow_nan=False))
    text = ('{\n"motmetrics_version": %s,\n"max_distance": %s,\n"expected": %s,\n"frames": [\n%s\n]\n}\n'
            % (json.dumps(mm.__version__), json.dumps(max_distance),
               json.dumps(expected, allow_nan=False), ",\n".join(lines)))
    if not frames:
        text = text.replace('"frames": [\n\n]', '"frames": []')
    json.loads(text)
    path = os.path.join(OUT, name + ".json")
    with open(path, "w") as fh:
        fh.write(text)
    print("%-22s %3d frames  %s" % (name, len(frames), json.dumps(expected)))


def scenarios(directory):
    """The simulator's scenarios, as tests/scenarios.rs writes them with
    LIFEBUOY_WRITE_MOT=DIR: one `<name>.json` per scenario, `{"max_distance", "frames"}` with the
    ground truth and the rescue loop's person tracks. Each becomes the fixture
    `scenario_<name>.json`, which tests/scenarios.rs compares its own run and metrics with."""
    for path in sorted(glob.glob(os.path.join(directory, "*.json"))):
        with open(path) as fh:
            doc = json.load(fh)
        frames = [([(o["id"], o["position"]) for o in f["truth"]],
                   [(o["id"], o["position"]) for o in f["hypotheses"]]) for f in doc["frames"]]
        ambiguous = sum(not frame_is_unambiguous(t, h, doc["max_distance"]) for t, h in frames if t and h)
        if ambiguous:
            print("warning: %s has %d frames with tied distances" % (path, ambiguous), file=sys.stderr)
        name = os.path.splitext(os.path.basename(path))[0]
        write("scenario_" + name, frames, doc["max_distance"])


def main():
    print("motmetrics", mm.__version__, "numpy", np.__version__, file=sys.stderr)
    os.makedirs(OUT, exist_ok=True)
    if len(sys.argv) == 3 and sys.argv[1] == "--scenarios":
        scenarios(sys.argv[2])
        return
    for k in range(8):
        frames, md = random_sequence(1000 + k)
        write("random_%d" % k, frames, md)
    write("hand_swap", *hand_swap())
    write("hand_edges", *hand_edges())
    write("hand_false_positives", *hand_false_positives())
    write("hand_empty", *hand_empty())


if __name__ == "__main__":
    main()

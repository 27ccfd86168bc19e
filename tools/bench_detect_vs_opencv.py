#!/usr/bin/env python3
"""Whole-process detection on a folder of JPEGs: lifebuoy's `detect` example against OpenCV.

Each run starts a fresh process that loads yolo-fastest-1.1 (cfg + weights from ../shared),
then for each of `--images` JPEG paths (the shared JPEGs, cycled) decodes the file, resizes it to
the network, runs the forward pass and keeps the detections above 0.25 after NMS:

- lifebuoy: `target/release/examples/detect --cfg C --weights W --names N <paths>` (stretch
  resize, darknet's NMS, ranging and a summary per image, as a user runs it);
- OpenCV: `python3 -c ...`: `cv2.dnn.readNetFromDarknet`, then per image `cv2.imread`,
  `blobFromImage(1/255, 320x320, swapRB)`, `forward` of the `[yolo]` outputs and
  `cv2.dnn.NMSBoxes` over the boxes above 0.25 (OpenCV's region layer decodes the heads).

Both processes run alternately, `--runs` times each; the wall time of the whole process
(start, model load, every image) is compared. Tooling only: nothing here is a dependency of the
Rust build or tests.

    pip install "opencv-python-headless<5" numpy
    cargo build --release --example detect
    python3 tools/bench_detect_vs_opencv.py [--images 40] [--runs 5] [--threads 2]
"""
import argparse
import glob
import os
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.environ.get("LIFEBUOY_SHARED", os.path.join(ROOT, "..", "shared"))
DETECT = os.environ.get("LIFEBUOY_DETECT",
                        os.path.join(ROOT, "target", "release", "examples", "detect"))
MODEL = os.path.join(SHARED, "models", "yolo-fastest-1.1")

OPENCV = r"""
import sys
import cv2
import numpy as np
cfg, weights, threads = sys.argv[1], sys.argv[2], int(sys.argv[3])
cv2.setNumThreads(threads)
net = cv2.dnn.readNetFromDarknet(cfg, weights)
names = net.getUnconnectedOutLayersNames()
kept = 0
for path in sys.argv[4:]:
    img = cv2.imread(path)
    h, w = img.shape[:2]
    net.setInput(cv2.dnn.blobFromImage(img, 1 / 255.0, (320, 320), swapRB=True, crop=False))
    boxes, scores, classes = [], [], []
    for out in net.forward(names):
        for row in out:
            c = int(np.argmax(row[5:]))
            s = float(row[5 + c])
            if s > 0.25:
                cx, cy, bw, bh = row[0] * w, row[1] * h, row[2] * w, row[3] * h
                boxes.append([cx - bw / 2, cy - bh / 2, bw, bh])
                scores.append(s)
                classes.append(c)
    kept += len(cv2.dnn.NMSBoxes(boxes, scores, 0.25, 0.45)) if boxes else 0
print(kept)
"""


def timed(cmd, env):
    started = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - started


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=40)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    if not os.path.exists(DETECT):
        sys.exit("build it first: cargo build --release --example detect")
    jpegs = sorted(glob.glob(os.path.join(SHARED, "images", "*.jpg")))
    if not jpegs:
        sys.exit(f"no JPEGs in {os.path.join(SHARED, 'images')}")
    paths = [jpegs[i % len(jpegs)] for i in range(a.images)]
    cfg = os.path.join(MODEL, "yolo-fastest-1.1.cfg")
    weights = os.path.join(MODEL, "yolo-fastest-1.1.weights")
    names = os.path.join(MODEL, "coco.names")
    env = dict(os.environ, RAYON_NUM_THREADS=str(a.threads), OMP_NUM_THREADS=str(a.threads))
    ours = [DETECT, "--cfg", cfg, "--weights", weights, "--names", names, *paths]
    theirs = [sys.executable, "-c", OPENCV, cfg, weights, str(a.threads), *paths]
    times = {"lifebuoy": [], "opencv": []}
    timed(ours, env)  # warm the page cache for both
    timed(theirs, env)
    for _ in range(a.runs):
        times["lifebuoy"].append(timed(ours, env))
        times["opencv"].append(timed(theirs, env))
    m = {k: statistics.median(v) for k, v in times.items()}
    print(f"{a.images} JPEGs ({len(jpegs)} distinct), yolo-fastest-1.1 at 320, {a.threads} threads, "
          f"median of {a.runs} alternating whole-process runs")
    for k, v in times.items():
        print(f"{k}: median {m[k]:.3f} s, runs " + " ".join(f"{t:.3f}" for t in v))
    print(f"lifebuoy / OpenCV: {m['lifebuoy'] / m['opencv']:.2f}")


if __name__ == "__main__":
    main()

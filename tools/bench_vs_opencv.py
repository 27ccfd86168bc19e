#!/usr/bin/env python3
"""Side-by-side CPU forward-pass timing: lifebuoy (Burn flex) vs OpenCV's DNN module.

For each model, in one run on one machine: lifebuoy's `forward_timer` example writes
deterministic random weights for the cfg (timing does not depend on the values; real weights
are used where ../shared has them), both load the same cfg + weights, and after warm-up runs
the two alternate, one forward pass each, on the same random input. Prints the medians, the
ratio lifebuoy/OpenCV, and lifebuoy's effective GFLOP/s against the measured GEMM peak.

    pip install "opencv-python-headless<5" numpy
    cargo build --release --example forward_timer
    python3 tools/bench_vs_opencv.py [--runs 7] [--threads 2] [--only yolov4-416,...]

OpenCV: cv2.dnn.readNetFromDarknet, setNumThreads(threads), default backend and target.
lifebuoy uses rayon's default thread count (all cores); run on a machine with `threads` cores
for a fair comparison, or set RAYON_NUM_THREADS.
"""
import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.environ.get("LIFEBUOY_SHARED", os.path.join(ROOT, "..", "shared"))
TIMER = os.path.join(ROOT, "target", "release", "examples", "forward_timer")

MODELS = [
    # (name, cfg, size, weights or None for random)
    ("yolov4-416", os.path.join(SHARED, "cfg", "yolov4.cfg"), 416, None),
    ("yolov4-608", os.path.join(SHARED, "cfg", "yolov4.cfg"), 608, None),
    ("lifebuoy-4head-416", os.path.join(ROOT, "cfg", "yolov4-lifebuoy.cfg"), 416, None),
    ("lifebuoy-4head-608", os.path.join(ROOT, "cfg", "yolov4-lifebuoy.cfg"), 608, None),
    ("yolov4-tiny-416", os.path.join(SHARED, "cfg", "yolov4-tiny.cfg"), 416, None),
    ("yolo-fastest-1.1-320", os.path.join(SHARED, "models", "yolo-fastest-1.1", "yolo-fastest-1.1.cfg"), 320,
     os.path.join(SHARED, "models", "yolo-fastest-1.1", "yolo-fastest-1.1.weights")),
]


def sized_cfg(path, size, tmp):
    text = open(path).read()
    text = re.sub(r"(?m)^width\s*=.*$", f"width={size}", text, count=1)
    text = re.sub(r"(?m)^height\s*=.*$", f"height={size}", text, count=1)
    out = os.path.join(tmp, os.path.basename(path))
    open(out, "w").write(text)
    return out


class Timer:
    def __init__(self, cfg, size, weights, random_out, bf16=False):
        args = [TIMER, "--cfg", cfg, "--size", str(size)]
        args += ["--weights", weights] if weights else ["--write-random-weights", random_out]
        args += ["--bf16"] if bf16 else []
        self.p = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        line = self.p.stdout.readline().split()
        if not line or line[0] != "ready":
            sys.exit(f"forward_timer failed to start for {cfg}")
        self.bflops = float(line[1])

    def ask(self, cmd):
        self.p.stdin.write(cmd + "\n")
        self.p.stdin.flush()
        return self.p.stdout.readline().split()

    def run(self):
        return float(self.ask("run")[1])

    def close(self):
        self.ask("quit")
        self.p.wait()


def common_arguments():
    """The options every side-by-side script takes (this one and bench_vs_openvino.py)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated model names")
    return ap


def prepare(a, timer):
    """Checks that the timer is built, sets OpenCV's threads; returns the --only set."""
    if not os.path.exists(timer):
        sys.exit("build it first: cargo build --release --example forward_timer")
    cv2.setNumThreads(a.threads)
    return set(filter(None, a.only.split(",")))


def selected(only, tmp):
    """(name, cfg sized for the model, size, weights or None, weights file to use) for each model
    in MODELS that `--only` selects."""
    for name, cfg_path, size, weights in MODELS:
        if only and name not in only:
            continue
        yield name, sized_cfg(cfg_path, size, tmp), size, weights, weights or os.path.join(tmp, name + ".weights")


def main():
    ap = common_arguments()
    ap.add_argument("--bf16", action="store_true",
                    help="time lifebuoy with the opt-in bf16 convolutions")
    a = ap.parse_args()
    only = prepare(a, TIMER)
    rows = []
    peak = None
    with tempfile.TemporaryDirectory() as tmp:
        for name, cfg, size, weights, wfile in selected(only, tmp):
            ours = Timer(cfg, size, weights, wfile, a.bf16)
            if peak is None:
                peak = float(ours.ask("peak")[1])
            net = cv2.dnn.readNetFromDarknet(cfg, wfile)
            x = np.random.default_rng(2).random((1, 3, size, size), dtype=np.float32)
            outs = net.getUnconnectedOutLayersNames()

            def opencv():
                t = time.perf_counter()
                net.setInput(x)
                net.forward(outs)
                return time.perf_counter() - t

            for _ in range(a.warmup):
                opencv()
                ours.run()
            t_cv, t_us = [], []
            for _ in range(a.runs):
                t_cv.append(opencv())
                t_us.append(ours.run())
            ours.close()
            m_cv, m_us = statistics.median(t_cv), statistics.median(t_us)
            rows.append((name, ours.bflops, m_us, m_cv, m_us / m_cv, ours.bflops / m_us))
            print(f"{name:22} {ours.bflops:7.2f} BFLOP  lifebuoy {m_us:7.3f} s  opencv {m_cv:7.3f} s  "
                  f"ratio {m_us / m_cv:5.2f}  {ours.bflops / m_us:6.1f} GFLOP/s", flush=True)
    print(("\nlifebuoy in bf16. " if a.bf16 else "\n") + f"GEMM peak (2048^3 f32, lifebuoy's backend): {peak:.1f} GFLOP/s; OpenCV {cv2.__version__}, "
          f"{a.threads} threads, median of {a.runs} alternating runs after {a.warmup} warm-up")
    print("| model | BFLOP | lifebuoy (s) | OpenCV (s) | ratio | lifebuoy GFLOP/s | % of GEMM peak |")
    print("|---|---|---|---|---|---|---|")
    for name, bf, us, cv, ratio, gf in rows:
        print(f"| {name} | {bf:.1f} | {us:.3f} | {cv:.3f} | {ratio:.2f} | {gf:.0f} | {100 * gf / peak:.0f}% |")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Side-by-side CPU forward-pass timing: lifebuoy (Burn flex) against OpenCV's DNN module, ONNX
Runtime and OpenVINO, in f32 and in each engine's reduced precision.

For each model, on one machine, in one run: lifebuoy's `forward_timer` example writes
deterministic random weights for the cfg (timing does not depend on the values; real weights
are used where ../shared has them); OpenCV reads the same cfg + weights bytes; ONNX Runtime and
OpenVINO read an ONNX file converted from them by ../shared/tools/darknet2onnx.py (the
project's converter, onnx.helper only, independent of every engine). Before timing, OpenVINO
f32's raw heads (the conv outputs feeding each [yolo] layer) are compared with OpenCV's at the
tolerance of lifebuoy-core's OpenCV parity test, |a - b| <= 1e-4 * max(1, max|head|) + 1e-4, so
that both are known to run the same network (the ONNX file folds batch norm with OpenCV's
epsilon, 1e-6, for this check). Then, after warm-up, the engines alternate one forward pass
each on the same random input, each pass after `--gap-ms` idle (20 ms: thread pools that spin
after a pass, as ONNX Runtime's does unless told not to, would otherwise take the cores from the
next engine; measured: lifebuoy's yolo-fastest-1.1 pass took 41 ms right after a spinning ONNX
Runtime pass and 12 ms without it); a model's figure is the median of `--repeats` medians of
`--runs` passes.

    python3 -m venv venv && venv/bin/pip install openvino onnxruntime onnx "opencv-python-headless<5" numpy
    cargo build --release --example forward_timer
    venv/bin/python tools/bench_vs_openvino.py [--runs 7] [--repeats 3] [--threads 2] [--only yolov4-416,...]

Settings: OpenCV `setNumThreads(threads)`, default backend; ONNX Runtime CPU provider,
`intra_op_num_threads = threads`, all graph optimisations; OpenVINO CPU,
`INFERENCE_NUM_THREADS = threads`, `PERFORMANCE_HINT = LATENCY`, once with
`INFERENCE_PRECISION_HINT = f32` and once with its default precision (bf16 on CPUs with AMX or
AVX-512 BF16, else f32: the table says which); lifebuoy with `RAYON_NUM_THREADS = threads`, f32,
and bf16 (`forward_timer --bf16`) where the CPU has AMX or AVX-512 BF16. GEMM peak: a 2048^3
f32 product in lifebuoy's backend (`forward_timer`'s `peak`). Tooling only: nothing here is a dependency of the
Rust build or tests.
"""
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np
import onnxruntime as ort
import openvino as ov

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_vs_opencv import ROOT, SHARED, Timer, common_arguments, prepare, selected  # noqa: E402

sys.path.insert(0, os.path.join(SHARED, "tools"))
from darknet2onnx import convert  # noqa: E402
from darknet_cfg import infer, parse_cfg, yolo_info  # noqa: E402

TIMER = os.environ.get("LIFEBUOY_FORWARD_TIMER",
                       os.path.join(ROOT, "target", "release", "examples", "forward_timer"))


def yolo_layers(cfg, size):
    net, layers = parse_cfg(cfg)
    infer(layers, int(net.get("channels", 3)), size, size)
    return [y["index"] for y in yolo_info(layers)]


def heads_agree(name, cfg, weights, size, x, threads, tmp):
    """OpenVINO f32 against OpenCV on the raw heads; exits if they differ."""
    onnx_path = os.path.join(tmp, name + "-opencv-eps.onnx")
    convert(cfg, weights, onnx_path, size, eps_mode="opencv")
    net = cv2.dnn.readNetFromDarknet(cfg, weights)
    indices = yolo_layers(cfg, size)
    net.setInput(x)
    theirs = net.forward(["conv_%d" % (i - 1) for i in indices])
    compiled = ov.Core().compile_model(onnx_path, "CPU", {
        "INFERENCE_NUM_THREADS": threads, "INFERENCE_PRECISION_HINT": "f32"})
    result = compiled(x)
    worst = []
    for i, cv_head in zip(indices, theirs):
        ov_head = result[compiled.output("raw_%d" % i)]
        scale = max(1.0, float(np.abs(cv_head).max()))
        diff = float(np.abs(ov_head.reshape(cv_head.shape) - cv_head).max())
        tolerance = 1e-4 * scale + 1e-4
        worst.append(diff / tolerance)
        if diff > tolerance:
            sys.exit(f"{name}: OpenVINO head {i} differs from OpenCV's by {diff:.2e} > {tolerance:.2e}")
    return max(worst)


class Engines:
    """Every engine's one-pass callable for one model."""

    def __init__(self, name, cfg, size, weights, wfile, x, threads, tmp, with_bf16):
        env_threads = {"RAYON_NUM_THREADS": str(threads)}
        os.environ.update(env_threads)
        self.ours = Timer(cfg, size, weights, wfile)
        self.bflops = self.ours.bflops
        self.ours_bf16 = None
        if with_bf16:
            try:
                self.ours_bf16 = Timer(cfg, size, wfile, wfile, bf16=True)
            except SystemExit:
                # No AMX or AVX-512 BF16: forward_timer --bf16 refuses to start.
                self.ours_bf16 = None
        self.agreement = heads_agree(name, cfg, wfile, size, x, threads, tmp)
        onnx_path = os.path.join(tmp, name + ".onnx")
        convert(cfg, wfile, onnx_path, size)
        self.cv = cv2.dnn.readNetFromDarknet(cfg, wfile)
        self.cv_outs = self.cv.getUnconnectedOutLayersNames()
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        # Its pool would otherwise spin after each pass, on the cores the next engine runs on.
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.ort = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
        core = ov.Core()
        base = {"INFERENCE_NUM_THREADS": threads, "PERFORMANCE_HINT": "LATENCY"}
        self.ov32 = core.compile_model(onnx_path, "CPU", {**base, "INFERENCE_PRECISION_HINT": "f32"})
        self.ovdef = core.compile_model(onnx_path, "CPU", base)
        precision = self.ovdef.get_property("INFERENCE_PRECISION_HINT")
        self.ov_default_precision = getattr(precision, "get_type_name", lambda: str(precision))()
        self.x = x

    def timed(self, f):
        t = time.perf_counter()
        f()
        return time.perf_counter() - t

    def passes(self):
        """(column, callable returning seconds) in the table's order."""
        cols = [
            ("opencv", lambda: self.timed(lambda: (self.cv.setInput(self.x), self.cv.forward(self.cv_outs)))),
            ("ort", lambda: self.timed(lambda: self.ort.run(None, {"data": self.x}))),
            ("ov_f32", lambda: self.timed(lambda: self.ov32(self.x))),
            ("ov_default", lambda: self.timed(lambda: self.ovdef(self.x))),
            ("lifebuoy_f32", self.ours.run),
        ]
        if self.ours_bf16 is not None:
            cols.append(("lifebuoy_bf16", self.ours_bf16.run))
        return cols

    def close(self):
        self.ours.close()
        if self.ours_bf16 is not None:
            self.ours_bf16.close()


def main():
    ap = common_arguments()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gap-ms", type=float, default=20.0,
                    help="idle time before each pass, so that no engine's spinning pool "
                         "competes with the next engine for the cores")
    ap.add_argument("--no-bf16", action="store_true", help="skip lifebuoy's bf16 timer")
    a = ap.parse_args()
    only = prepare(a, TIMER)
    import bench_vs_opencv
    bench_vs_opencv.TIMER = TIMER
    rows, peak = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for name, cfg, size, weights, wfile in selected(only, tmp):
            x = np.random.default_rng(2).random((1, 3, size, size), dtype=np.float32)
            e = Engines(name, cfg, size, weights, wfile, x, a.threads, tmp, not a.no_bf16)
            if peak is None:
                # A peak is a maximum: the best of three (one reading on a busy VM read lower
                # than the convolutions themselves reached).
                peak = max(float(e.ours.ask("peak")[1]) for _ in range(3))
            cols = e.passes()
            for _ in range(a.warmup):
                for _, f in cols:
                    f()
            medians = {c: [] for c, _ in cols}
            for _ in range(a.repeats):
                times = {c: [] for c, _ in cols}
                for _ in range(a.runs):
                    for c, f in cols:
                        time.sleep(a.gap_ms / 1e3)
                        times[c].append(f())
                for c in times:
                    medians[c].append(statistics.median(times[c]))
            m = {c: statistics.median(v) for c, v in medians.items()}
            # The VM's state at the end of the model's runs, to tell its phases apart: how far
            # apart its two vCPUs are (a cache line's round trip between two pinned workers; 28-370
            # ns within one evening on the Zen 4 VM, not in step with the slow runs), and what the
            # neighbours leave of the memory system (`forward_timer`'s baseline x86-64 loop:
            # compare it with itself). lifebuoy's passes slowed down with the bandwidth there,
            # OpenVINO's less (yolov4-tiny at 19-20 ms in seconds where one thread read 16 MiB at
            # 56-63 GB/s with 512-bit loads, 22-23 ms where it read 44-54).
            reply = e.ours.ask("pingpong")
            machine = f"{float(reply[1]):.0f} ns" if reply[:1] == ["pingpong"] else "n/a"
            reply = e.ours.ask("bandwidth")
            if reply[:1] == ["bandwidth"]:
                machine += f", read bandwidth 16 MiB / 128 MiB {reply[1]} / {reply[2]} GB/s"
            e.close()
            rows.append((name, e.bflops, m, e.ov_default_precision, e.agreement))
            print(name, f"{e.bflops:.2f} BFLOP", " ".join(f"{c} {v:.4f}s" for c, v in m.items()),
                  f"OV default precision {e.ov_default_precision}, heads within {e.agreement:.2f} of the tolerance,",
                  f"core-to-core round trip {machine}", flush=True)
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(f"\n{cpu}, {a.threads} threads, {a.gap_ms:g} ms idle before each pass; OpenCV {cv2.__version__}, ONNX Runtime {ort.__version__}, "
          f"OpenVINO {ov.get_version()}; median of {a.repeats} medians of {a.runs} alternating passes "
          f"after {a.warmup} warm-up; GEMM peak (2048^3 f32, lifebuoy's backend) {peak:.1f} GFLOP/s")
    print("| model | OpenCV | ORT | OpenVINO f32 | OpenVINO default | lifebuoy f32 | lifebuoy bf16 "
          "| lb f32 / OV f32 | lb bf16 / OV default | lifebuoy f32 GFLOP/s (% of peak) | OV f32 GFLOP/s (% of peak) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, bf, m, prec, _ in rows:
        bf16 = m.get("lifebuoy_bf16")
        fmt = lambda v: f"{v:.4f}" if v is not None else "n/a"
        gf = lambda v: f"{bf / v:.0f} ({100 * bf / v / peak:.0f}%)"
        print(f"| {name} | {fmt(m['opencv'])} | {fmt(m['ort'])} | {fmt(m['ov_f32'])} | {fmt(m['ov_default'])} ({prec}) "
              f"| {fmt(m['lifebuoy_f32'])} | {fmt(bf16)} | {m['lifebuoy_f32'] / m['ov_f32']:.2f} "
              f"| {fmt(bf16 / m['ov_default'] if bf16 else None)} | {gf(m['lifebuoy_f32'])} | {gf(m['ov_f32'])} |")


if __name__ == "__main__":
    main()

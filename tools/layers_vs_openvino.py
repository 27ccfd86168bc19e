#!/usr/bin/env python3
"""Per-layer CPU times: lifebuoy's forward pass against OpenVINO's on the same network, to see
which layers the gap between the two is made of.

For each selected model (the names of tools/bench_vs_opencv.py), on the same random weights
(the real ones where ../shared has them): lifebuoy's `forward_timer` times each layer of one
pass (`layers 1`, the pass run as a normal pass runs), and OpenVINO f32 (ONNX from
../shared/tools/darknet2onnx.py, as in tools/bench_vs_openvino.py) runs one pass with
`PERF_COUNT` on, each executed node's `real_time` summed per darknet layer (the converter names
a layer's tensors `l<index>_...`; OpenVINO fuses the activation, the folded batch norm and most
elementwise adds into the convolution and reports a fused node under one of its names). The two
alternate `--passes` times (a lifebuoy pass timed per layer, one timed whole, an OpenVINO pass:
this VM's speed changes from one second to the next, so both engines' figures come from the
same seconds), and each figure is the median over the passes.

OpenVINO's node times overlap: their sum exceeds its pass's wall time (measured on the Zen 3 VM:
by 3% on yolov4 at 416, 7% on yolov4-tiny, 16% on yolo-fastest-1.1; `PERF_COUNT` itself does
not slow its passes), so read the per-layer ratios against the whole-pass ratio printed last,
not as exact shares.

    venv/bin/python tools/layers_vs_openvino.py --only yolo-fastest-1.1-320 [--passes 50] [--threads 2] [--all] [--bf16]

With `--bf16` both engines run their reduced precision: lifebuoy's `forward_timer --bf16`
(AMX or AVX-512 BF16) and OpenVINO with `INFERENCE_PRECISION_HINT = bf16`.

Prints per layer kind, convolutions by kernel, stride and depthwise (and, with `--all`, per
layer): lifebuoy ms, OpenVINO ms, their ratio; the last line compares the sums of the layers
with the whole-pass medians. Tooling only.
"""
import collections
import os
import re
import statistics
import sys
import tempfile
import time

import numpy as np
import openvino as ov

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_vs_opencv  # noqa: E402
from bench_vs_opencv import SHARED, Timer, common_arguments, prepare, selected  # noqa: E402

sys.path.insert(0, os.path.join(SHARED, "tools"))
from darknet2onnx import convert  # noqa: E402
from darknet_cfg import infer, parse_cfg  # noqa: E402

TIMER = os.environ.get("LIFEBUOY_FORWARD_TIMER", bench_vs_opencv.TIMER)
LAYER = re.compile(r"(?:^|[^0-9a-z])l(\d+)_")


def ours_pass(timer):
    """{layer: (kind, shape, ms)} of one forward_timer pass (`layers 1`)."""
    timer.p.stdin.write("layers 1\n")
    timer.p.stdin.flush()
    out = {}
    while True:
        f = timer.p.stdout.readline().split()
        if not f or f[0] == "ok":
            return out
        out[int(f[1])] = (f[2], f[3], float(f[4]))


def conv_kinds(cfg, size):
    """{layer: "Conv KxK/S" (+ " dw" for grouped)} from the cfg."""
    net, layers = parse_cfg(cfg)
    infer(layers, int(net.get("channels", 3)), size, size)
    return {i: f"Conv {L['_k']}x{L['_k']}/{L['_s']}" + (" dw" if L.get("_g", 1) > 1 else "")
            for i, L in enumerate(layers) if L["type"] == "convolutional"}


def ov_pass(request, x):
    """({layer: ms}, whole-pass ms, {unattributed node names}) of one OpenVINO pass."""
    t = time.perf_counter()
    request.infer({0: x})
    wall = (time.perf_counter() - t) * 1e3
    sums, unknown = collections.Counter(), set()
    for info in request.get_profiling_info():
        if info.status != info.Status.EXECUTED:
            continue
        m = LAYER.search(info.node_name)
        ms = info.real_time.total_seconds() * 1e3
        if m:
            sums[int(m.group(1))] += ms
        else:
            sums[-1] += ms
            unknown.add(f"{info.node_name} ({info.node_type})")
    return sums, wall, unknown


def main():
    ap = common_arguments()
    ap.add_argument("--passes", type=int, default=30)
    ap.add_argument("--all", action="store_true", help="print every layer")
    ap.add_argument("--bf16", action="store_true",
                    help="both engines in bf16: forward_timer --bf16, OpenVINO's precision hint bf16")
    a = ap.parse_args()
    only = prepare(a, TIMER)
    bench_vs_opencv.TIMER = TIMER
    os.environ["RAYON_NUM_THREADS"] = str(a.threads)
    with tempfile.TemporaryDirectory() as tmp:
        for name, cfg, size, weights, wfile in selected(only, tmp):
            x = np.random.default_rng(2).random((1, 3, size, size), dtype=np.float32)
            ours = Timer(cfg, size, weights, wfile, bf16=a.bf16)
            onnx_path = os.path.join(tmp, name + ".onnx")
            convert(cfg, wfile, onnx_path, size)
            compiled = ov.Core().compile_model(onnx_path, "CPU", {
                "INFERENCE_NUM_THREADS": a.threads, "PERFORMANCE_HINT": "LATENCY",
                "INFERENCE_PRECISION_HINT": "bf16" if a.bf16 else "f32", "PERF_COUNT": True})
            request = compiled.create_infer_request()
            for _ in range(3):
                ours.run()
                request.infer({0: x})
            info, lb_times, ov_times = {}, collections.defaultdict(list), collections.defaultdict(list)
            lb_pass, ov_pass_ms, unknown = [], [], set()
            for _ in range(a.passes):
                layers_of_pass = ours_pass(ours)
                for i, (k, shape, ms) in layers_of_pass.items():
                    info[i] = (k, shape)
                    lb_times[i].append(ms)
                lb_pass.append(ours.run() * 1e3)
                sums, wall, names = ov_pass(request, x)
                for i in list(info) + [-1]:
                    ov_times[i].append(sums.get(i, 0.0))
                ov_pass_ms.append(wall)
                unknown |= names
            ours.close()
            unknown = sorted(unknown)
            layers = sorted(info)
            lb = {i: statistics.median(lb_times[i]) for i in layers}
            ovm = {i: statistics.median(ov_times[i]) for i in layers + [-1]}
            precision = "bf16" if a.bf16 else "f32"
            print(f"== {name} ({precision}): {a.threads} threads, medians of {a.passes} alternating passes")
            if a.all:
                print(f"{'layer':>5} {'kind':10} {'output':>14} {'lifebuoy ms':>11} {'OV ms':>8} {'ratio':>6}")
                for i in layers:
                    k, shape = info[i]
                    r = f"{lb[i] / ovm[i]:6.2f}" if ovm[i] > 0 else "     -"
                    print(f"{i:5d} {k:10} {shape:>14} {lb[i]:11.3f} {ovm[i]:8.3f} {r}")
            kinds = conv_kinds(cfg, size)
            groups = collections.defaultdict(lambda: [0, 0.0, 0.0])
            for i in layers:
                g = groups[kinds.get(i, info[i][0])]
                g[0] += 1
                g[1] += lb[i]
                g[2] += ovm[i]
            print(f"{'kind':16} {'layers':>6} {'lifebuoy ms':>11} {'OV ms':>8} {'ratio':>6}")
            for k, (n, t_lb, t_ov) in sorted(groups.items(), key=lambda kv: -kv[1][1]):
                r = f"{t_lb / t_ov:6.2f}" if t_ov > 0 else "     -"
                print(f"{k:16} {n:6d} {t_lb:11.3f} {t_ov:8.3f} {r}")
            print(f"{'(no layer)':16} {'':6} {'':11} {ovm[-1]:8.3f}  {', '.join(unknown[:6])}")
            s_lb, s_ov = sum(lb.values()), sum(ovm.values())
            print(f"sum of layers: lifebuoy {s_lb:.3f} ms, OpenVINO {s_ov:.3f} ms (ratio {s_lb / s_ov:.2f}); "
                  f"whole passes: lifebuoy {statistics.median(lb_pass):.3f} ms, OpenVINO {statistics.median(ov_pass_ms):.3f} ms "
                  f"(ratio {statistics.median(lb_pass) / statistics.median(ov_pass_ms):.2f})", flush=True)


if __name__ == "__main__":
    main()

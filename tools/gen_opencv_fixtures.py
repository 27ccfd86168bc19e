#!/usr/bin/env python3
"""Reference raw YOLO head outputs from OpenCV's Darknet importer, for lifebuoy-core's tests.

For each cfg, at a small non-square input size:
  1. draws the deterministic random weights of `lifebuoy_core::darknet::random` (SplitMix64
     stream, data-free batch-norm calibration; see that module's docs, mirrored here),
  2. writes the .weights file to a temporary directory (yolov4's is 257 MB: never committed),
  3. runs cv2.dnn.readNetFromDarknet on the cfg (width/height replaced) and weights with a
     deterministic random input, and
  4. writes the raw output of the conv feeding every [yolo] layer (OpenCV layer `conv_<i-1>`),
     plus the weights' SHA-256, to crates/lifebuoy-core/tests/fixtures/opencv/.

The Rust test regenerates the same weights bytes, checks the SHA-256, runs its own network and
compares the heads. Needs `pip install "opencv-python-headless<5" numpy`. Run from the repository
root with ../shared beside it:  python3 tools/gen_opencv_fixtures.py [fixture names]
"""
import hashlib
import json
import os
import re
import sys
import tempfile

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.environ.get("LIFEBUOY_SHARED", os.path.join(ROOT, "..", "shared"))
OUT = os.path.join(ROOT, "crates", "lifebuoy-core", "tests", "fixtures", "opencv")

MODELS = [
    # (fixture name, cfg path, width, height, weights seed, input seed)
    ("yolov4", os.path.join(SHARED, "cfg", "yolov4.cfg"), 128, 96, 4, 104),
    ("yolov4-tiny", os.path.join(SHARED, "cfg", "yolov4-tiny.cfg"), 128, 96, 5, 105),
    ("yolov4-lifebuoy", os.path.join(ROOT, "cfg", "yolov4-lifebuoy.cfg"), 128, 96, 6, 106),
    # Large enough for the Winograd 3x3 path on most layers (stride-16 maps of 20 x 16 = 80
    # tiles; the tiny 128x96 maps leave it the stride-2 and stride-4 layers only).
    ("yolov4-tiny-320x256", os.path.join(SHARED, "cfg", "yolov4-tiny.cfg"), 320, 256, 7, 107),
]

GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def uniform(seed, start, n):
    """Draws start..start+n of SplitMix64 stream `seed`, as f64 in [0, 1) with 24 bits."""
    with np.errstate(over="ignore"):
        k = np.arange(start, start + n, dtype=np.uint64)
        z = np.uint64(seed) + (k + np.uint64(1)) * GOLDEN
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(40)).astype(np.float64) / 16777216.0


def parse_cfg(text):
    sections = []
    for raw in text.splitlines():
        line = re.sub(r"\s", "", raw)
        if not line or line[0] in "#;":
            continue
        if line.startswith("["):
            sections.append((line[1:-1], {}))
        else:
            key, value = line.split("=", 1)
            sections[-1][1].setdefault(key, value)
    return sections


def layers_of(sections):
    """Just enough darknet shape inference for the cfgs above: (kind, options, in_c, out_c, refs)."""
    net = sections[0][1]
    channels = int(net["channels"])
    out = []
    for i, (name, o) in enumerate(sections[1:]):
        prev_c = out[i - 1]["out_c"] if i > 0 else channels
        rel = lambda v: int(v) + i if int(v) < 0 else int(v)
        entry = {"kind": name, "o": o, "in_c": prev_c, "refs": []}
        if name == "convolutional":
            entry["out_c"] = int(o["filters"])
        elif name == "route":
            refs = [rel(v) for v in o["layers"].split(",")]
            groups = int(o.get("groups", 1))
            entry["refs"] = refs
            entry["out_c"] = sum(out[r]["out_c"] // groups for r in refs)
        elif name == "shortcut":
            entry["refs"] = [rel(v) for v in o["from"].split(",")]
            entry["out_c"] = prev_c
        elif name in ("maxpool", "upsample", "yolo", "dropout"):
            entry["out_c"] = prev_c
        else:
            sys.exit(f"unsupported section [{name}] in this generator")
        out.append(entry)
    return out


GAIN = {"leaky": 1.41, "relu": 1.41, "mish": 1.49}


def random_weights(layers, seed):
    """Mirrors lifebuoy_core::darknet::random::random_conv_weights, byte for byte."""
    k = 0
    chunks = [np.array([0, 2, 5], dtype="<i4").tobytes(), np.array([0], dtype="<u8").tobytes()]
    ms = []

    def draw(n):
        nonlocal k
        u = uniform(seed, k, n)
        k += n
        return u

    for i, l in enumerate(layers):
        input_ms = 1.0 if i == 0 else ms[i - 1]
        o = l["o"]
        bn = l["kind"] == "convolutional" and o.get("batch_normalize", "0") == "1"
        if bn:
            m = 1.0
        elif l["kind"] == "shortcut":
            m = input_ms
            for j in l["refs"]:
                m = m + ms[j]
        elif l["kind"] == "route":
            s, c = 0.0, 0.0
            for j in l["refs"]:
                cj = float(layers[j]["out_c"])
                s, c = s + cj * ms[j], c + cj
            m = s / c
        elif l["kind"] == "upsample":
            sc = float(np.float32(float(o.get("scale", "1"))))
            m = input_ms * sc * sc
        else:
            m = input_ms
        ms.append(m)
        if l["kind"] != "convolutional":
            continue
        n = int(o["filters"])
        size = int(o.get("size", 1))
        groups = int(o.get("groups", 1))
        act = o.get("activation", "logistic")
        biases = 0.1 * (2.0 * draw(n) - 1.0)
        parts = [biases]
        if bn:
            g = draw(n)
            mean = 0.1 * (2.0 * draw(n) - 1.0)
            var = 100.0 + 100.0 * draw(n)
            norm = GAIN.get(act, 1.0) / np.sqrt(input_ms)
            scales = np.sqrt(var) * norm * (0.9 + 0.2 * g)
            parts += [scales, mean, var]
        fan_in = float(l["in_c"] // groups * size * size)
        bound = np.sqrt(3.0 / fan_in)
        parts.append((2.0 * draw(n * (l["in_c"] // groups) * size * size) - 1.0) * bound)
        chunks += [p.astype("<f4").tobytes() for p in parts]
    return b"".join(chunks)


def main():
    os.makedirs(OUT, exist_ok=True)
    only = set(sys.argv[1:])  # fixture names to (re)generate; all when none are given
    for name, cfg_path, width, height, wseed, iseed in MODELS:
        if only and name not in only:
            continue
        text = open(cfg_path).read()
        sized = re.sub(r"(?m)^width\s*=.*$", f"width={width}", text, count=1)
        sized = re.sub(r"(?m)^height\s*=.*$", f"height={height}", sized, count=1)
        layers = layers_of(parse_cfg(sized))
        weights = random_weights(layers, wseed)
        x = uniform(iseed, 0, 3 * height * width).astype(np.float32).reshape(1, 3, height, width)
        with tempfile.TemporaryDirectory() as tmp:
            cfg_file = os.path.join(tmp, "model.cfg")
            weights_file = os.path.join(tmp, "model.weights")
            open(cfg_file, "w").write(sized)
            open(weights_file, "wb").write(weights)
            net = cv2.dnn.readNetFromDarknet(cfg_file, weights_file)
            yolo = [i for i, l in enumerate(layers) if l["kind"] == "yolo"]
            names = [f"conv_{i - 1}" for i in yolo]
            net.setInput(x)
            outs = net.forward(names)
        heads = []
        for i, o in zip(yolo, outs):
            file = f"{name}.head_{i}.npy"
            np.save(os.path.join(OUT, file), np.ascontiguousarray(o, dtype=np.float32))
            heads.append({"yolo_layer": i, "shape": list(o.shape), "file": file,
                          "max_abs": float(np.abs(o).max()), "rms": float(np.sqrt((o.astype(np.float64) ** 2).mean()))})
        meta = {
            "cfg": os.path.relpath(cfg_path, ROOT).replace(os.sep, "/"),
            "width": width, "height": height, "weights_seed": wseed, "input_seed": iseed,
            "weights_bytes": len(weights), "weights_sha256": hashlib.sha256(weights).hexdigest(),
            "opencv": cv2.__version__, "heads": heads,
        }
        json.dump(meta, open(os.path.join(OUT, f"{name}.json"), "w"), indent=1)
        print(name, len(weights), "bytes,", [h["shape"] for h in heads], "max", [round(h["max_abs"], 3) for h in heads])


if __name__ == "__main__":
    main()

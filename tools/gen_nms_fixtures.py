#!/usr/bin/env python3
"""Reference fixtures for lifebuoy-postprocess's NMS tests.

    pip install ensemble-boxes==1.0.9 numpy
    python3 tools/gen_nms_fixtures.py

writes crates/lifebuoy-postprocess/tests/fixtures/*.txt (deterministic: fixed seeds). The Rust
tests only read the committed files; they never run Python.

Sources of truth:
- ensemble_nms.txt, ensemble_soft.txt: the PyPI package ensemble-boxes (`nms`, `soft_nms`
  methods 1 = linear, 2 = gaussian), an independent implementation.
- torchvision_batched.txt: a numpy transcription of torchvision's `batched_nms` (the coordinate
  offset trick of torchvision/ops/boxes.py `_batched_nms_coordinate_trick`) over the CPU `nms`
  kernel (sort by score, suppress later boxes with IoU > threshold), and of plain `nms` for the
  class-agnostic case. torchvision itself is not installed here; the transcription is ~20 lines.
- darknet.txt: a transcription of AlexeyAB darknet's src/box.c (`box_iou`, `box_diou`,
  `box_diounms`, `do_nms_sort`, `diounms_sort`) in float32 arithmetic as the C code (`pow` in
  double), fed darknet-style detections (relative x, y, w, h and per-class probabilities
  thresholded as `get_yolo_detections` does in src/yolo_layer.c).

Making the comparison apples to apples:
- Every input value is a float32 (the Rust side is f32); ensemble-boxes then computes in float64
  on those exact values. Sets are resampled until no decision is within 1e-5 of its threshold,
  so f32-vs-f64 rounding cannot flip one, and scores are distinct (no ties to break).
- ensemble-boxes clips boxes to [0, 1] and drops zero-area boxes (`prepare_boxes`): the sets are
  generated inside (0, 1) with positive area, so nothing is changed or dropped and indices map 1:1.
- ensemble-boxes `nms` has no score threshold: the Rust side uses score_threshold = 0 (all
  scores are > 0). `soft_nms` keeps `scores > thresh`, strict as the Rust side.
- ensemble-boxes `soft_nms` returns the *original* scores of the kept boxes; the decayed scores
  are read from the array `cpu_soft_nms_float` decays in place (its `scores = sc` is not a copy,
  and `keep = dets[:, 4][scores > thresh]` aligns them with the kept indices). The fixture stores
  decayed scores, which is what the Rust soft-NMS returns; the script asserts that the kept set
  from the public `soft_nms` equals the one from `cpu_soft_nms_float`.
- ensemble-boxes groups its output by label; expected lists are sorted as the Rust output
  (score descending, index ascending).

Fixture format (one record per line, whitespace separated):
    case NAME
    config key=value ...      method iou score sigma beta agnostic ref (WxH or none)
    cand x0 y0 x1 y1 score class            candidate, pixel xyxy
    det x0 y0 x1 y1 p0 p1 ...               darknet detection (pixel xyxy, raw class probs)
    expect index score                      kept candidate, in output order
    expect_ml det class prob                darknet survivor (det index, class, prob)
    end
"""

import math
import os
import sys

import numpy as np
from ensemble_boxes import nms as eb_nms
from ensemble_boxes import soft_nms as eb_soft_nms
from ensemble_boxes.ensemble_boxes_nms import cpu_soft_nms_float

OUT = os.path.join(
    os.path.dirname(os.path.abspath(__file__)),
    "..",
    "crates",
    "lifebuoy-postprocess",
    "tests",
    "fixtures",
)
f32 = np.float32
MARGIN = 1e-5


def fmt(v):
    """Shortest text that round-trips the float32 (or a float64 printed at 17 digits)."""
    if isinstance(v, np.float32):
        return np.format_float_positional(v, unique=True, trim="-")
    return repr(float(v))


def iou64(a, b):
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union


def clustered_set(rng, n_objects, per_object, n_noise, n_classes, scale=(1.0, 1.0)):
    """YOLO-like candidates in (0, 1)^2 (times `scale`): jittered copies of a few objects plus
    isolated noise boxes; float32, distinct scores."""
    rows = []
    for _ in range(n_objects):
        cx, cy = rng.uniform(0.15, 0.85, 2)
        w, h = rng.uniform(0.05, 0.3, 2)
        cls = int(rng.integers(n_classes))
        for _ in range(per_object):
            jx, jy = rng.normal(0, 0.08, 2) * (w, h)
            sw, sh = np.exp(rng.normal(0, 0.12, 2))
            rows.append((cx + jx, cy + jy, w * sw, h * sh, rng.uniform(0.05, 1.0), cls))
    for _ in range(n_noise):
        cx, cy = rng.uniform(0.05, 0.95, 2)
        w, h = rng.uniform(0.01, 0.08, 2)
        rows.append((cx, cy, w, h, rng.uniform(0.05, 1.0), int(rng.integers(n_classes))))
    order = rng.permutation(len(rows))
    boxes, scores, labels = [], [], []
    for i in order:
        cx, cy, w, h, s, c = rows[i]
        x0 = min(max(cx - w / 2, 0.002), 0.99)
        y0 = min(max(cy - h / 2, 0.002), 0.99)
        x1 = max(min(cx + w / 2, 0.998), x0 + 0.005)
        y1 = max(min(cy + h / 2, 0.998), y0 + 0.005)
        boxes.append([x0 * scale[0], y0 * scale[1], x1 * scale[0], y1 * scale[1]])
        scores.append(s)
        labels.append(c)
    boxes = np.array(boxes, dtype=f32)
    scores = np.array(scores, dtype=f32)
    labels = np.array(labels, dtype=np.int64)
    assert len(set(scores.tolist())) == len(scores), "tied scores"
    assert np.all(boxes[:, 2] > boxes[:, 0]) and np.all(boxes[:, 3] > boxes[:, 1])
    return boxes, scores, labels


def iou_margin_ok(boxes, labels, thr, agnostic=False):
    b = boxes.astype(np.float64)
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            if agnostic or labels[i] == labels[j]:
                if abs(iou64(b[i], b[j]) - thr) < MARGIN:
                    return False
    return True


class Writer:
    def __init__(self, name):
        self.path = os.path.join(OUT, name)
        self.lines = []
        self.cases = 0

    def case(self, name, config, boxes=None, scores=None, labels=None):
        self.cases += 1
        self.lines.append(f"case {name}")
        self.lines.append("config " + " ".join(f"{k}={v}" for k, v in config.items()))
        if boxes is not None:
            for b, s, c in zip(boxes, scores, labels):
                self.lines.append("cand " + " ".join(fmt(v) for v in b) + f" {fmt(s)} {int(c)}")

    def line(self, text):
        self.lines.append(text)

    def expect(self, pairs):
        for i, s in sorted(pairs, key=lambda p: (-p[1], p[0])):
            self.lines.append(f"expect {int(i)} {fmt(s)}")

    def close(self, header):
        with open(self.path, "w") as f:
            for h in header:
                f.write(f"# {h}\n")
            for line in self.lines:
                f.write(line + "\n")
        print(f"{self.path}: {self.cases} cases", file=sys.stderr)


def end(w):
    w.line("end")


def index_of(boxes, scores, labels):
    """Map an output row (box, score, label) of ensemble-boxes back to its input index."""
    table = {}
    for i, (b, s, c) in enumerate(zip(boxes.astype(np.float64), scores.astype(np.float64), labels)):
        table[(tuple(b.tolist()), float(s), int(c))] = i
    return lambda b, s, c: table[(tuple(np.asarray(b, np.float64).tolist()), float(s), int(c))]


# ----------------------------------------------------------------------------- ensemble-boxes


def ensemble_nms_cases():
    w = Writer("ensemble_nms.txt")
    seed = 100
    for name, (objs, per, noise, classes, thr) in {
        "small_one_class_t50": (3, 5, 4, 1, 0.5),
        "medium_three_classes_t50": (8, 8, 20, 3, 0.5),
        "medium_three_classes_t30": (8, 8, 20, 3, 0.3),
        "dense_two_classes_t70": (6, 25, 10, 2, 0.7),
        "large_five_classes_t45": (25, 12, 60, 5, 0.45),
    }.items():
        while True:
            rng = np.random.default_rng(seed)
            seed += 1
            boxes, scores, labels = clustered_set(rng, objs, per, noise, classes)
            if iou_margin_ok(boxes, labels, thr):
                break
        ob, os_, ol = eb_nms([boxes.astype(np.float64)], [scores.astype(np.float64)], [labels], iou_thr=thr)
        find = index_of(boxes, scores, labels)
        kept = [(find(b, s, c), s) for b, s, c in zip(ob, os_, ol)]
        # ensemble-boxes returns the input scores; expect them as float32 values.
        kept = [(i, scores[i]) for i, _ in kept]
        cfg = dict(method="greedy", iou=thr, score=0, agnostic=0, ref="none")
        w.case(name, cfg, boxes, scores, labels)
        w.expect(kept)
        end(w)
    w.close(["ensemble-boxes 1.0.9 `nms` (method 3), per label; see tools/gen_nms_fixtures.py"])


def ensemble_soft_cases():
    w = Writer("ensemble_soft.txt")
    seed = 200
    specs = [
        ("linear_t30_th001", 1, 0.3, 0.5, 0.001, (6, 6, 10, 2)),
        ("linear_t50_th10", 1, 0.5, 0.5, 0.1, (8, 8, 20, 3)),
        ("linear_t20_th25", 1, 0.2, 0.5, 0.25, (10, 10, 30, 3)),
        ("gaussian_s50_th001", 2, 0.5, 0.5, 0.001, (6, 6, 10, 2)),
        ("gaussian_s30_th05", 2, 0.5, 0.3, 0.05, (8, 8, 20, 3)),
        ("gaussian_s80_th20", 2, 0.5, 0.8, 0.2, (12, 10, 30, 4)),
    ]
    for name, method, thr, sigma, thresh, (objs, per, noise, classes) in specs:
        while True:
            rng = np.random.default_rng(seed)
            seed += 1
            boxes, scores, labels = clustered_set(rng, objs, per, noise, classes)
            if method == 1 and not iou_margin_ok(boxes, labels, thr):
                continue
            expected, ok = [], True
            for lab in np.unique(labels):
                idx = np.where(labels == lab)[0]
                sc = scores[idx].astype(np.float64).copy()
                keep = cpu_soft_nms_float(
                    boxes[idx].astype(np.float64).copy(), sc, Nt=thr, sigma=sigma, thresh=thresh, method=method
                )
                # `sc` now holds every box's final score in pick order; none may sit at the threshold.
                if np.any(np.abs(sc - thresh) < MARGIN):
                    ok = False
                decayed = sc[sc > thresh]
                assert len(decayed) == len(keep)
                expected += [(idx[k], d) for k, d in zip(keep, decayed)]
            if ok:
                break
        # The public API must agree on the kept set (it returns original scores).
        ob, os_, ol = eb_soft_nms(
            [boxes.astype(np.float64)],
            [scores.astype(np.float64)],
            [labels],
            method=method,
            iou_thr=thr,
            sigma=sigma,
            thresh=thresh,
        )
        find = index_of(boxes, scores, labels)
        public = sorted(find(b, s, c) for b, s, c in zip(ob, os_, ol))
        assert public == sorted(int(i) for i, _ in expected), name
        cfg = dict(
            method="soft-linear" if method == 1 else "soft-gaussian",
            iou=thr,
            score=thresh,
            sigma=sigma,
            agnostic=0,
            ref="none",
        )
        w.case(name, cfg, boxes, scores, labels)
        w.expect(expected)
        end(w)
    w.close(
        [
            "ensemble-boxes 1.0.9 `soft_nms` / `cpu_soft_nms_float`, per label; scores are the decayed",
            "scores (see tools/gen_nms_fixtures.py)",
        ]
    )


# -------------------------------------------------------------------------- torchvision-style


def tv_nms(boxes, scores, thr):
    """torchvision.ops.nms (CPU kernel): sort by score descending, keep, suppress IoU > thr."""
    order = np.argsort(-scores.astype(np.float64), kind="stable")
    suppressed = np.zeros(len(boxes), bool)
    keep = []
    for a, i in enumerate(order):
        if suppressed[i]:
            continue
        keep.append(int(i))
        for j in order[a + 1 :]:
            if not suppressed[j] and iou64(boxes[i], boxes[j]) > thr:
                suppressed[j] = True
    return keep


def tv_batched_nms(boxes, scores, idxs, thr):
    """torchvision.ops.batched_nms via `_batched_nms_coordinate_trick`."""
    b = boxes.astype(np.float64)
    max_coordinate = b.max()
    offsets = idxs.astype(np.float64) * (max_coordinate + 1)
    return tv_nms(b + offsets[:, None], scores, thr)


def torchvision_cases():
    w = Writer("torchvision_batched.txt")
    seed = 300
    for name, (objs, per, noise, classes, thr, agnostic) in {
        "batched_four_classes_t50": (10, 8, 25, 4, 0.5, False),
        "batched_two_classes_t45": (8, 10, 15, 2, 0.45, False),
        "batched_many_classes_t60": (20, 6, 40, 12, 0.6, False),
        "agnostic_three_classes_t50": (10, 8, 25, 3, 0.5, True),
    }.items():
        while True:
            rng = np.random.default_rng(seed)
            seed += 1
            boxes, scores, labels = clustered_set(rng, objs, per, noise, classes, scale=(640.0, 480.0))
            if iou_margin_ok(boxes, labels, thr, agnostic):
                break
        keep = tv_nms(boxes.astype(np.float64), scores, thr) if agnostic else tv_batched_nms(boxes, scores, labels, thr)
        cfg = dict(method="greedy", iou=thr, score=0, agnostic=int(agnostic), ref="none")
        w.case(name, cfg, boxes, scores, labels)
        # Already in torchvision's output order (score descending): keep it, do not re-sort.
        for i in keep:
            w.line(f"expect {i} {fmt(scores[i])}")
        end(w)
    w.close(["numpy transcription of torchvision batched_nms / nms; see tools/gen_nms_fixtures.py"])


# ----------------------------------------------------------------------------------- darknet


class Box:
    """darknet's `box`: x, y, w, h as float32."""

    def __init__(self, x, y, w, h):
        self.x, self.y, self.w, self.h = f32(x), f32(y), f32(w), f32(h)


TWO = f32(2)


def overlap(x1, w1, x2, w2):
    l1 = x1 - w1 / TWO
    l2 = x2 - w2 / TWO
    left = l1 if l1 > l2 else l2
    r1 = x1 + w1 / TWO
    r2 = x2 + w2 / TWO
    right = r1 if r1 < r2 else r2
    return f32(right - left)


def box_intersection(a, b):
    w = overlap(a.x, a.w, b.x, b.w)
    h = overlap(a.y, a.h, b.y, b.h)
    if w < 0 or h < 0:
        return f32(0)
    return f32(w * h)


def box_union(a, b):
    i = box_intersection(a, b)
    return f32(a.w * a.h + b.w * b.h - i)


def box_iou(a, b):
    i = box_intersection(a, b)
    u = box_union(a, b)
    if i == 0 or u == 0:
        return f32(0)
    return f32(i / u)


def box_c(a, b):
    top = min(a.y - a.h / TWO, b.y - b.h / TWO)
    bot = max(a.y + a.h / TWO, b.y + b.h / TWO)
    left = min(a.x - a.w / TWO, b.x - b.w / TWO)
    right = max(a.x + a.w / TWO, b.x + b.w / TWO)
    return f32(left), f32(right), f32(top), f32(bot)


def box_diou_exp(a, b, exponent):
    """box_diou (exponent 0.6, a double literal) / box_diounms (beta1 float promoted)."""
    left, right, top, bot = box_c(a, b)
    w = f32(right - left)
    h = f32(bot - top)
    c = f32(w * w + h * h)
    iou = box_iou(a, b)
    if c == 0:
        return iou
    d = f32((a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y))
    u = f32(math.pow(float(f32(d / c)), exponent))
    return f32(iou - u)


DEFAULT, GREEDY, DIOU, CORNERS = "default", "greedynms", "diounms", "cornersnms"


def criterion(kind, beta):
    if kind in (DEFAULT, CORNERS):
        return box_iou
    if kind == GREEDY:
        return lambda a, b: box_diou_exp(a, b, 0.6)
    return lambda a, b: box_diou_exp(a, b, float(f32(beta)))


def darknet_nms(boxes, probs, thresh, kind, beta):
    """do_nms_sort (DEFAULT) / diounms_sort (others) on a copy of `probs`; ties by index."""
    probs = probs.copy()
    crit = criterion(kind, beta)
    for k in range(probs.shape[1]):
        order = sorted(range(len(boxes)), key=lambda i: (-float(probs[i, k]), i))
        for a_pos, i in enumerate(order):
            if probs[i, k] == 0:
                continue
            for j in order[a_pos + 1 :]:
                if crit(boxes[i], boxes[j]) > thresh:
                    probs[j, k] = 0
    return probs


def darknet_margin_ok(boxes, probs, thresh, kind, beta):
    crit = criterion(kind, beta)
    for k in range(probs.shape[1]):
        live = [i for i in range(len(boxes)) if probs[i, k] > 0]
        for a in live:
            for b in live:
                if a < b and abs(float(crit(boxes[a], boxes[b])) - float(thresh)) < 1e-4:
                    return False
    return True


def darknet_dets(rng, n_objects, per_object, classes, image):
    """Relative boxes and raw per-class probabilities; a few boxes carry two classes."""
    boxes, raw = [], []
    W, H = image
    for _ in range(n_objects):
        cx, cy = rng.uniform(0.2, 0.8, 2)
        w, h = rng.uniform(0.08, 0.35, 2)
        main = int(rng.integers(classes))
        second = int(rng.integers(classes))
        for _ in range(per_object):
            jx, jy = rng.normal(0, 0.1, 2) * (w, h)
            sw, sh = np.exp(rng.normal(0, 0.1, 2))
            p = np.zeros(classes, dtype=f32)
            p[main] = f32(rng.uniform(0.1, 1.0))
            if rng.uniform() < 0.4:
                p[second] = max(p[second], f32(rng.uniform(0.1, 0.7)))
            boxes.append(Box(cx + jx, cy + jy, w * sw, h * sh))
            raw.append(p)
    raw = np.array(raw, dtype=f32)
    # One probability exactly at the threshold: darknet's `prob > thresh` drops it.
    raw[0, (int(np.argmax(raw[0])) + 1) % classes] = f32(0.25)
    return boxes, raw


def pixel_xyxy(b, image):
    W, H = f32(image[0]), f32(image[1])
    return [
        f32((b.x - b.w / TWO) * W),
        f32((b.y - b.h / TWO) * H),
        f32((b.x + b.w / TWO) * W),
        f32((b.y + b.h / TWO) * H),
    ]


def to_darknet_box(xyxy, image):
    """What the Rust side computes from the pixel box: corners / image size, then centre/size."""
    W, H = f32(image[0]), f32(image[1])
    x0, y0, x1, y1 = xyxy[0] / W, xyxy[1] / H, xyxy[2] / W, xyxy[3] / H
    return Box((x0 + x1) / TWO, (y0 + y1) / TWO, x1 - x0, y1 - y0)


def write_darknet_case(w, name, kind, beta, image, pix, raw, thresh, nms_thresh, relative):
    probs = np.where(raw > thresh, raw, f32(0))  # get_yolo_detections, src/yolo_layer.c
    if relative:
        boxes = [to_darknet_box(p, image) for p in pix]
    else:
        # darknet's arithmetic applied to the pixel boxes themselves (no reference size).
        boxes = [to_darknet_box(p, (1.0, 1.0)) for p in pix]
    out = darknet_nms(boxes, probs, f32(nms_thresh), kind, beta)
    method = {DEFAULT: "greedy", CORNERS: "greedy", GREEDY: "darknet-greedy", DIOU: "diou"}[kind]
    ref = f"{image[0]}x{image[1]}" if relative else "none"
    w.case(name, dict(method=method, iou=nms_thresh, score=thresh, beta=beta, agnostic=0, ref=ref, kind=kind))
    for p, r in zip(pix, raw):
        w.line("det " + " ".join(fmt(v) for v in p) + " " + " ".join(fmt(v) for v in r))
    for i in range(out.shape[0]):
        for k in range(out.shape[1]):
            if out[i, k] > 0:
                w.line(f"expect_ml {i} {k} {fmt(out[i, k])}")
    end(w)
    return out


def darknet_cases():
    w = Writer("darknet.txt")
    seed = 400
    thresh, nms_thresh = f32(0.25), 0.45
    for name, kind, beta, image, (objs, per, classes) in [
        ("greedynms_square_multilabel", GREEDY, 0.6, (608, 608), (5, 6, 4)),
        ("greedynms_wide_multilabel", GREEDY, 0.6, (1280, 720), (6, 6, 4)),
        ("diounms_beta06_wide", DIOU, 0.6, (1280, 720), (6, 6, 3)),
        ("diounms_beta10_tall", DIOU, 1.0, (480, 800), (6, 6, 3)),
        ("diounms_beta03_wide", DIOU, 0.3, (1920, 1080), (6, 6, 3)),
        ("default_iou_wide", DEFAULT, 0.6, (1280, 720), (6, 6, 3)),
    ]:
        while True:
            rng = np.random.default_rng(seed)
            seed += 1
            rel, raw = darknet_dets(rng, objs, per, classes, image)
            pix = [pixel_xyxy(b, image) for b in rel]
            boxes = [to_darknet_box(p, image) for p in pix]
            probs = np.where(raw > thresh, raw, f32(0))
            if darknet_margin_ok(boxes, probs, f32(nms_thresh), kind, beta) and len(
                set(probs[probs > 0].tolist())
            ) == int(np.count_nonzero(probs)):
                break
        write_darknet_case(w, name, kind, beta, image, pix, raw, thresh, nms_thresh, True)

    # The relative-coordinate effect: for a non-square image, darknet's DIoU (relative 0-1
    # coordinates) and the same formula on pixels disagree. Search for a pair where they do,
    # in each direction, and record both answers.
    image = (1280, 720)
    found = {True: None, False: None}
    rng = np.random.default_rng(500)
    while found[True] is None or found[False] is None:
        cx, cy = rng.uniform(0.3, 0.7, 2)
        bw, bh = rng.uniform(0.1, 0.3, 2)
        a = Box(cx, cy, bw, bh)
        dx, dy = rng.normal(0, 0.06, 2)
        b = Box(cx + dx, cy + dy, bw * np.exp(rng.normal(0, 0.1)), bh * np.exp(rng.normal(0, 0.1)))
        pix = [pixel_xyxy(a, image), pixel_xyxy(b, image)]
        rel_box = [to_darknet_box(p, image) for p in pix]
        pix_box = [to_darknet_box(p, (1.0, 1.0)) for p in pix]
        r = float(box_diou_exp(rel_box[0], rel_box[1], 0.6))
        p = float(box_diou_exp(pix_box[0], pix_box[1], 0.6))
        if min(abs(r - 0.45), abs(p - 0.45)) < 1e-3 or float(box_iou(rel_box[0], rel_box[1])) <= 0.45:
            continue
        if (r > 0.45) != (p > 0.45):
            key = r > 0.45  # True: relative suppresses, pixels keep
            if found[key] is None:
                found[key] = (pix, r, p)
    for key, (pix, r, p) in found.items():
        raw = np.array([[f32(0.9)], [f32(0.8)]], dtype=f32)
        tag = "relative_suppresses" if key else "relative_keeps"
        w.line(f"# box_diou relative = {r:.6f}, on pixels = {p:.6f}, threshold 0.45")
        for relative in (True, False):
            write_darknet_case(
                w, f"nonsquare_{tag}_{'rel' if relative else 'pix'}", GREEDY, 0.6, image, pix, raw, thresh, 0.45, relative
            )
    w.close(
        [
            "transcription of AlexeyAB darknet src/box.c (float32, pow in double) over darknet-style",
            "detections; see tools/gen_nms_fixtures.py",
        ]
    )


def main():
    os.makedirs(OUT, exist_ok=True)
    ensemble_nms_cases()
    ensemble_soft_cases()
    torchvision_cases()
    darknet_cases()


if __name__ == "__main__":
    main()

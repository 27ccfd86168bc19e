#!/usr/bin/env python3
"""Reference fixtures for lifebuoy-eval's COCO and VOC AP tests.

    pip install pycocotools==2.0.11 numpy
    python3 tools/gen_eval_fixtures.py

writes crates/lifebuoy-eval/tests/fixtures/{coco_main,coco_difficult}.json (deterministic: fixed
seeds). The Rust tests only read the committed files; they never run Python.

Each file holds a generated evaluation set and the expected results:
- `coco`: pycocotools' COCOeval (iouType='bbox', default params: maxDets [1, 10, 100], area
  'all' used, useCats=1): stats[0] (mAP@[.5:.95]), stats[1] (mAP@.5), stats[2] (mAP@.75), and
  per class the mean of eval['precision'][t, :, k, 0, 2] over all t, at t=0 (IoU .5) and at
  t=5 (IoU .75), for the classes whose precision is not -1 (classes with ground truth).
- `voc`: VOC all-point AP per class at IoU 0.5 and its mean, from `voc_ap_all_point` below, a
  transcription of py-faster-rcnn's `voc_eval.py` (use_07_metric=False) adapted to continuous
  coordinates as the Rust side documents: no `+1` in the IoU, `ovmax >= 0.5` (as the VOC devkit
  `VOCevaldet.m`), and a stable sort by descending confidence in image order then input order
  (voc_eval's `np.argsort` is unstable on ties).

The set (coco_main): several classes, boxes in pixels as [xmin, ymin, xmax, ymax] with values on
a 1/16 px grid and scores with 4 decimals (so that every JSON number parses to the same float64
in Python and in serde_json, whose fast path is exact for such short decimals), detections that
are perturbed copies of ground truths (some near-exact, some poor), duplicates of matched objects,
low-score false positives, scores rounded to 2 decimals on part of the set (ties within and across
images), a crowded image with more than 100 detections of one class (maxDets truncation), images
with neither ground truth nor detections, with only detections, with only ground truth, a class
with detections but no ground truth (excluded from the mean) and a class with ground truth but no
detections (AP 0), and a hand-made image where a detection overlaps two ground truths with exactly
equal IoU (pycocotools lets the later one win).

coco_difficult: another draw with ~15% of the ground truths flagged `difficult`. Stock
pycocotools has no such flag (its `ignore` is overwritten from `iscrowd`), so the reference is
COCOeval with `_prepare` extended to set `ignore = difficult` afterwards: an ignored, non-crowd
ground truth, which is how the Rust side maps VOC `difficult`.

Conversion to COCO: bbox = [x1, y1, x2 - x1, y2 - y1] (float64 subtraction, as the Rust side),
gt area = w * h, iscrowd 0, image ids 1..n in set order, category id = class id + 1, annotation
ids from 1.
"""
import contextlib
import io
import json
import os
import sys

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "crates", "lifebuoy-eval",
                   "tests", "fixtures")
W, H = 640, 480


def q16(v):
    return float(np.round(v * 16.0) / 16.0)


def rand_box(rng, min_side=6.0, max_side=220.0):
    w = rng.uniform(min_side, max_side)
    h = rng.uniform(min_side, max_side)
    x = rng.uniform(0, W - w)
    y = rng.uniform(0, H - h)
    return [q16(x), q16(y), q16(x + w), q16(y + h)]


def perturb(rng, box, rel):
    x1, y1, x2, y2 = box
    w, h = x2 - x1, y2 - y1
    while True:
        b = [q16(x1 + rng.normal(0, rel * w)), q16(y1 + rng.normal(0, rel * h)),
             q16(x2 + rng.normal(0, rel * w)), q16(y2 + rng.normal(0, rel * h))]
        if b[2] - b[0] >= 1 and b[3] - b[1] >= 1:
            return b


def score(rng, lo, hi, tie):
    s = rng.uniform(lo, hi)
    return round(s, 2) if tie else round(s, 4)


def make_set(seed, difficult_rate):
    rng = np.random.default_rng(seed)
    classes_with_gt = [0, 1, 2, 3, 4, 6]  # 6: ground truth only, never detected
    images = []
    for i in range(70):
        gt, dt = [], []
        kind = i % 10
        tie = i % 3 == 0  # 2-decimal scores: ties within and across images
        if kind == 9 and i < 20:
            pass  # empty image: neither ground truth nor detections
        elif kind == 9:
            for _ in range(rng.integers(1, 5)):  # detections only
                dt.append([int(rng.integers(0, 5)), score(rng, 0.01, 0.9, tie), rand_box(rng)])
        elif kind == 8:
            for _ in range(rng.integers(1, 4)):  # ground truth only
                gt.append([int(rng.choice(classes_with_gt)), rand_box(rng), False])
        else:
            for _ in range(rng.integers(1, 8)):
                c = int(rng.choice(classes_with_gt, p=[0.3, 0.25, 0.2, 0.12, 0.08, 0.05]))
                gt.append([c, rand_box(rng), bool(rng.random() < difficult_rate)])
            for c, box, _ in gt:
                if c == 6:
                    continue
                r = rng.random()
                if r < 0.75:  # detected, quality varies
                    rel = rng.choice([0.005, 0.03, 0.08, 0.15])
                    dt.append([c, score(rng, 0.3, 1.0, tie), perturb(rng, box, rel)])
                    if rng.random() < 0.25:  # duplicate
                        dt.append([c, score(rng, 0.05, 0.8, tie), perturb(rng, box, 0.05)])
                    if rng.random() < 0.1:  # right box, wrong class
                        dt.append([(c + 1) % 5, score(rng, 0.05, 0.6, tie), perturb(rng, box, 0.02)])
            for _ in range(rng.integers(0, 4)):  # low-score false positives
                dt.append([int(rng.integers(0, 5)), score(rng, 0.001, 0.08, tie), rand_box(rng)])
            if rng.random() < 0.3:  # class 5: detections, never ground truth
                dt.append([5, score(rng, 0.1, 0.95, tie), rand_box(rng)])
        rng.shuffle(dt)
        images.append({"gt": gt, "dt": dt})

    # Crowded: 45 objects of class 0, 3 detections each (135 > maxDets = 100).
    gt = [[0, rand_box(rng, 8, 60), bool(rng.random() < difficult_rate)] for _ in range(45)]
    dt = []
    for _, box, _ in gt:
        for rel in (0.01, 0.06, 0.2):
            dt.append([0, score(rng, 0.02, 1.0, False), perturb(rng, box, rel)])
    rng.shuffle(dt)
    images.insert(35, {"gt": gt, "dt": dt})

    # Equal IoU with two ground truths (90 / 110 each): pycocotools takes the later, B; the
    # second detection (exactly B) then only gets A at IoU 80/120 = 0.667.
    images.insert(12, {
        "gt": [[1, [100.0, 100.0, 110.0, 110.0], False], [1, [102.0, 100.0, 112.0, 110.0], False]],
        "dt": [[1, 0.9, [101.0, 100.0, 111.0, 110.0]], [1, 0.8, [102.0, 100.0, 112.0, 110.0]]],
    })
    return images


class DifficultAsIgnore(COCOeval):
    """COCOeval with `ignore` taken from the annotation's `difficult` flag (no crowd)."""

    def _prepare(self):
        super()._prepare()
        for anns in self._gts.values():
            for g in anns:
                g["ignore"] = int(g.get("difficult", 0))


def coco_reference(images, evaluator):
    cats = sorted({c for im in images for c, _, _ in im["gt"]} |
                  {c for im in images for c, _, _ in im["dt"]})
    gt = {"images": [], "annotations": [], "categories": [{"id": c + 1, "name": str(c)} for c in cats]}
    dts = []
    ann_id = 1
    for i, im in enumerate(images):
        gt["images"].append({"id": i + 1, "width": W, "height": H})
        for c, b, difficult in im["gt"]:
            w, h = b[2] - b[0], b[3] - b[1]
            gt["annotations"].append({"id": ann_id, "image_id": i + 1, "category_id": c + 1,
                                      "bbox": [b[0], b[1], w, h], "area": w * h, "iscrowd": 0,
                                      "difficult": int(difficult)})
            ann_id += 1
        for c, s, b in im["dt"]:
            dts.append({"image_id": i + 1, "category_id": c + 1, "score": s,
                        "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]]})
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = COCO()
        coco_gt.dataset = gt
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(dts)
        e = evaluator(coco_gt, coco_dt, "bbox")
        e.evaluate()
        e.accumulate()
        e.summarize()
    prec = e.eval["precision"]  # [T, R, K, A, M]
    per_class = {}
    for k, cat in enumerate(e.params.catIds):
        p = prec[:, :, k, 0, 2]
        if (p > -1).any():
            per_class[str(cat - 1)] = {"ap": float(np.mean(p)), "ap50": float(np.mean(p[0])),
                                       "ap75": float(np.mean(p[5]))}
    return {"map": float(e.stats[0]), "map50": float(e.stats[1]), "map75": float(e.stats[2]),
            "per_class": per_class}


def iou_continuous(b, g):
    iw = min(b[2], g[2]) - max(b[0], g[0])
    ih = min(b[3], g[3]) - max(b[1], g[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    return inter / ((b[2] - b[0]) * (b[3] - b[1]) + (g[2] - g[0]) * (g[3] - g[1]) - inter)


def voc_ap_all_point(rec, prec):
    mrec = np.concatenate(([0.0], rec, [1.0]))
    mpre = np.concatenate(([0.0], prec, [0.0]))
    for i in range(mpre.size - 1, 0, -1):
        mpre[i - 1] = np.maximum(mpre[i - 1], mpre[i])
    i = np.where(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def voc_reference(images, ovthresh=0.5):
    cats = sorted({c for im in images for c, _, _ in im["gt"]} |
                  {c for im in images for c, _, _ in im["dt"]})
    per_class = {}
    for cls in cats:
        npos = sum(1 for im in images for c, _, d in im["gt"] if c == cls and not d)
        if npos == 0:
            continue
        dets = [(i, s, b) for i, im in enumerate(images) for c, s, b in im["dt"] if c == cls]
        order = np.argsort([-s for _, s, _ in dets], kind="stable")
        taken = [[False] * len(im["gt"]) for im in images]
        tp = np.zeros(len(dets))
        fp = np.zeros(len(dets))
        for d, j in enumerate(order):
            i, _, b = dets[j]
            ovmax, jmax = -np.inf, -1
            for k, (c, g, _) in enumerate(images[i]["gt"]):
                if c != cls:
                    continue
                o = iou_continuous(b, g)
                if o > ovmax:
                    ovmax, jmax = o, k
            if ovmax >= ovthresh:
                if not images[i]["gt"][jmax][2]:
                    if not taken[i][jmax]:
                        tp[d] = 1.0
                        taken[i][jmax] = True
                    else:
                        fp[d] = 1.0
            else:
                fp[d] = 1.0
        fp = np.cumsum(fp)
        tp = np.cumsum(tp)
        rec = tp / float(npos)
        prec = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
        per_class[str(cls)] = voc_ap_all_point(rec, prec)
    return {"map": float(np.mean(list(per_class.values()))), "per_class": per_class}


def main():
    os.makedirs(OUT, exist_ok=True)
    for name, seed, rate, evaluator in [("coco_main", 20240808, 0.0, COCOeval),
                                        ("coco_difficult", 8, 0.15, DifficultAsIgnore)]:
        images = make_set(seed, rate)
        doc = {
            "generator": "tools/gen_eval_fixtures.py",
            "pycocotools": "2.0.11",
            "numpy": np.__version__,
            "images": [{"gt": [[c, *b, int(d)] for c, b, d in im["gt"]],
                        "dt": [[c, s, *b] for c, s, b in im["dt"]]} for im in images],
            "coco": coco_reference(images, evaluator),
            "voc": voc_reference(images),
        }
        path = os.path.join(OUT, name + ".json")
        with open(path, "w") as f:
            json.dump(doc, f, separators=(",", ":"))
            f.write("\n")
        n_gt = sum(len(im["gt"]) for im in images)
        n_dt = sum(len(im["dt"]) for im in images)
        print(f"{path}: {len(images)} images, {n_gt} gt, {n_dt} dt, "
              f"mAP {doc['coco']['map']:.4f} mAP50 {doc['coco']['map50']:.4f} "
              f"VOC mAP50 {doc['voc']['map']:.4f}", file=sys.stderr)


if __name__ == "__main__":
    main()

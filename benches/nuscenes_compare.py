#!/usr/bin/env python3
"""nuscenes-devkit's detection metrics on a KITTI-format label folder and
result folder, for the side-by-side check of `kitti-prep eval --metric
nuscenes` (docs/eval.md). Needs nuscenes-devkit from PyPI (its `algo`
functions run without the dataset):

    python -m venv /tmp/nusc && /tmp/nusc/bin/pip install nuscenes-devkit==1.2.0
    /tmp/nusc/bin/python benches/nuscenes_compare.py GT_DIR PRED_DIR [--split FILE] [--time]

Prints the devkit's `metrics_summary.json` figures (label_aps,
label_tp_errors, mean_ap, tp_errors, nd_score) as JSON. The boxes are
built as kitti-prep reads the files: the class is the type in lower case
(the ten detection names; other types are left out), the translation is
the box centre on the camera's ground plane (x, z; the bottom centre
raised by h/2 for the height), distances for the class ranges from the
camera, size (w, l, h), yaw rotation_y, no velocity (NaN) and no
attribute, as KITTI-format files have none. The devkit's loaders are not
used (they need the nuScenes database): the class-range filter is applied
here as `filter_eval_boxes` applies it; its lidar-point and bike-rack
filters need the database and are not.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
from pyquaternion import Quaternion

from nuscenes.eval.common.config import config_factory
from nuscenes.eval.common.data_classes import EvalBoxes
from nuscenes.eval.common.utils import center_distance
from nuscenes.eval.detection.algo import accumulate, calc_ap, calc_tp
from nuscenes.eval.detection.constants import TP_METRICS
from nuscenes.eval.detection.data_classes import DetectionBox, DetectionMetrics


def boxes(folder, ids, results, cfg):
    out = EvalBoxes()
    for fid in ids:
        path = os.path.join(folder, fid + ".txt")
        found = []
        if os.path.exists(path):
            with open(path) as f:
                for line in f:
                    t = line.split()
                    if len(t) < 15:
                        continue
                    name = t[0].lower()
                    if name not in cfg.class_names:
                        continue
                    v = [float(x) for x in t[1:16]]
                    h, w, l, x, y, z, ry = v[7], v[8], v[9], v[10], v[11], v[12], v[13]
                    if results and not (w > 0 and l > 0 and h > 0):
                        continue
                    score = v[14] if results and len(v) > 14 else -1.0
                    translation = (x, z, -(y - h / 2))
                    box = DetectionBox(
                        sample_token=fid,
                        translation=translation,
                        size=(w, l, h),
                        rotation=tuple(Quaternion(axis=[0, 0, 1], angle=ry).elements),
                        velocity=(math.nan, math.nan),
                        ego_translation=translation,
                        detection_name=name,
                        detection_score=score,
                        attribute_name="",
                    )
                    # The class range, as the devkit's filter_eval_boxes.
                    if box.ego_dist < cfg.class_range[name]:
                        found.append(box)
        out.add_boxes(fid, found)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("gt")
    ap.add_argument("pred")
    ap.add_argument("--split")
    ap.add_argument("--time", action="store_true", help="print the metric's time on stderr")
    a = ap.parse_args()
    if a.split:
        ids = [l.strip() for l in open(a.split) if l.strip()]
    else:
        ids = sorted(f[:-4] for f in os.listdir(a.gt) if f.endswith(".txt"))
    cfg = config_factory("detection_cvpr_2019")
    gt = boxes(a.gt, ids, False, cfg)
    pred = boxes(a.pred, ids, True, cfg)
    t0 = time.perf_counter()
    metrics = DetectionMetrics(cfg)
    for name in cfg.class_names:
        mds = {th: accumulate(gt, pred, name, center_distance, th) for th in cfg.dist_ths}
        for th in cfg.dist_ths:
            metrics.add_label_ap(name, th, calc_ap(mds[th], cfg.min_recall, cfg.min_precision))
        for metric in TP_METRICS:
            md = mds[cfg.dist_th_tp]
            if name in ["traffic_cone"] and metric in ["attr_err", "vel_err", "orient_err"]:
                tp = np.nan
            elif name in ["barrier"] and metric in ["attr_err", "vel_err"]:
                tp = np.nan
            else:
                tp = calc_tp(md, cfg.min_recall, metric)
            metrics.add_label_tp(name, metric, tp)
    s = metrics.serialize()
    elapsed = time.perf_counter() - t0
    if a.time:
        print(f"devkit accumulate + calc_ap + calc_tp: {elapsed:.3f} s", file=sys.stderr)
    keep = {k: s[k] for k in ("label_aps", "label_tp_errors", "mean_ap", "tp_errors", "nd_score")}
    # The devkit's keys of thresholds are floats; JSON writes them "0.5".
    keep["label_aps"] = {c: {f"{float(th):.1f}": v for th, v in d.items()} for c, d in keep["label_aps"].items()}
    json.dump(keep, sys.stdout, indent=1, default=lambda x: None)
    print()


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Waymo's official camera-only LET-3D-AP on a KITTI-format label folder and
result folder: the peer for the side-by-side check of kitti-prep's own
implementation (src/eval/waymo_let.rs). Needs the waymo-open-dataset wheel
(it brings TensorFlow), e.g. a venv with waymo-open-dataset-tf-2-12-0 1.6.7:

    /tmp/wod-venv/bin/python benches/waymo_let_compare.py GT_DIR PRED_DIR \
        [--split FILE] [--profile kitti|waymo] [--time]

It calls `py_metrics_ops.detection_metrics` (the TensorFlow op over the C++
library) once on all frames and prints JSON
`{"<breakdown name>": {"let_map": AP, "let_mapl": APL, "let_maph": APH}}`
for the VEHICLE, PEDESTRIAN and CYCLIST breakdowns. AP, APH and APL are the
op's outputs 0, 1 and 2 (average_precision, average_precision_ha_weighted,
average_precision_longitudinal_affinity_weighted). --time prints the
seconds the op took to stderr.

How KITTI-format files become Waymo objects (kitti-prep follows the same
rules):

- Frames: every `<id>.txt` of the split (ids one per line; without --split
  every .txt in GT_DIR), sorted; the frame id is the index in that sorted
  list. A frame without a result file has no predictions.
- Lines: `type trunc occ alpha x1 y1 x2 y2 h w l x y z ry [16th]`; in GT_DIR
  the 16th field is the lidar points in the box (profile waymo), in PRED_DIR
  the score. Types, exact spelling: Car -> TYPE_VEHICLE (1), Pedestrian ->
  TYPE_PEDESTRIAN (2), Cyclist -> TYPE_CYCLIST (4); every other type (Van,
  Sign, DontCare, ...) is left out of ground truth and predictions alike.
- Box: (x, y, z) is the bottom centre in the camera frame (x right, y down,
  z forward). Waymo box [cx, cy, cz, length, width, height, heading] =
  [z, -x, -(y - h/2), l, w, h, -ry - pi/2] (the inverse of DEVIANT's
  `rotation_y = -heading - pi/2`), computed in float64, passed as float32.
- LET sensor location: the origin (0, 0, 0): the boxes are relative to the
  camera, and KITTI-format files have no vehicle frame.
- Ground-truth difficulty: profile waymo: points <= 0 drops the object (as
  compute_detection_let_metrics_main.cc drops num_top_lidar_points_in_box
  <= 0), points <= 5 is LEVEL_2, else LEVEL_1. Profile kitti (no 16th
  field): LEVEL_1 when KITTI-moderate (y2 - y1 > 25 px, occluded <= 1,
  truncated <= 0.3), else LEVEL_2 (kitti-prep's documented variant).
- Config: GetConfig() of compute_detection_let_metrics_main.cc (Hungarian
  matcher; IoU thresholds 0.0/0.5/0.3/0.3/0.3 by type; TYPE_3D boxes; score
  cutoffs i*0.01, i in 0..99, and 1.0; LET on, TYPE_RANGE_ALIGNED,
  longitudinal tolerance 10 %, at least 0.5 m) except: sensor location
  (0, 0, 0), breakdowns OBJECT_TYPE and RANGE only (no CAMERA), each with
  difficulties [LEVEL_1, LEVEL_2]. Other fields keep the proto defaults.
- prediction_overlap_nlz is False everywhere; no speeds (zeros).
"""

import argparse
import json
import math
import os
import sys
import time

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402
from waymo_open_dataset import label_pb2  # noqa: E402
from waymo_open_dataset.metrics.ops import py_metrics_ops  # noqa: E402
from waymo_open_dataset.metrics.python import config_util_py  # noqa: E402
from waymo_open_dataset.protos import breakdown_pb2, metrics_pb2  # noqa: E402

TYPES = {"Car": label_pb2.Label.TYPE_VEHICLE,
         "Pedestrian": label_pb2.Label.TYPE_PEDESTRIAN,
         "Cyclist": label_pb2.Label.TYPE_CYCLIST}
KEPT = ("TYPE_VEHICLE", "TYPE_PEDESTRIAN", "TYPE_CYCLIST")


def make_config() -> metrics_pb2.Config:
    """GetConfig() of compute_detection_let_metrics_main.cc, with the
    changes stated in the module docstring."""
    c = metrics_pb2.Config()
    for gen in (breakdown_pb2.Breakdown.OBJECT_TYPE, breakdown_pb2.Breakdown.RANGE):
        c.breakdown_generator_ids.append(gen)
        c.difficulties.add().levels.extend(
            [label_pb2.Label.LEVEL_1, label_pb2.Label.LEVEL_2])
    c.matcher_type = metrics_pb2.MatcherProto.TYPE_HUNGARIAN
    c.iou_thresholds.extend([0.0, 0.5, 0.3, 0.3, 0.3])
    c.box_type = label_pb2.Label.Box.TYPE_3D
    c.score_cutoffs.extend([i * 0.01 for i in range(100)] + [1.0])
    let = c.let_metric_config
    let.enabled = True
    let.align_type = metrics_pb2.Config.LongitudinalErrorTolerantConfig.TYPE_RANGE_ALIGNED
    let.longitudinal_tolerance_percentage = 0.1
    let.min_longitudinal_tolerance_meter = 0.5
    let.sensor_location.x = 0.0
    let.sensor_location.y = 0.0
    let.sensor_location.z = 0.0
    return c


def frame_ids(gt_dir: str, split: str | None) -> list[str]:
    if split is None:
        return sorted(f[:-4] for f in os.listdir(gt_dir) if f.endswith(".txt"))
    with open(split) as f:
        return sorted({line.strip() for line in f if line.strip()})


def waymo_box(v: list[float]) -> list[float]:
    """KITTI h w l x y z ry (camera frame, bottom centre) -> Waymo box."""
    h, w, l, x, y, z, ry = v
    return [z, -x, -(y - h / 2), l, w, h, -ry - math.pi / 2]


def gt_difficulty(t: list[str], profile: str, where: str) -> int | None:
    """LEVEL_1 / LEVEL_2 of a ground-truth line, None to drop it."""
    if profile == "waymo":
        if len(t) < 16:
            sys.exit(f"{where}: profile waymo needs the lidar points as 16th field")
        points = float(t[15])
        if points <= 0:
            return None
        return label_pb2.Label.LEVEL_2 if points <= 5 else label_pb2.Label.LEVEL_1
    trunc, occ, height = float(t[1]), int(float(t[2])), float(t[7]) - float(t[5])
    moderate = height > 25 and occ <= 1 and trunc <= 0.3
    return label_pb2.Label.LEVEL_1 if moderate else label_pb2.Label.LEVEL_2


def read_objects(path: str, is_gt: bool, profile: str):
    """(type, box, score or difficulty) of the kept lines of one file, in
    file order; [] for a missing result file."""
    if not is_gt and not os.path.exists(path):
        return []
    out = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            t = line.split()
            if not t or t[0] not in TYPES:
                continue
            where = f"{path}:{n}"
            if len(t) < 15 or (not is_gt and len(t) < 16):
                sys.exit(f"{where}: expected {15 if is_gt else 16} fields, got {len(t)}")
            box = waymo_box([float(s) for s in t[8:15]])
            extra = gt_difficulty(t, profile, where) if is_gt else float(t[15])
            if extra is not None:
                out.append((TYPES[t[0]], box, extra))
    return out


def build_inputs(gt_dir: str, pred_dir: str, ids: list[str], profile: str) -> dict:
    """The tensors of py_metrics_ops.detection_metrics (less config)."""
    cols = {k: [] for k in ("pb", "pt", "ps", "pf", "gb", "gt", "gf", "gd")}
    for fid, name in enumerate(ids):
        for typ, box, score in read_objects(os.path.join(pred_dir, name + ".txt"), False, profile):
            cols["pb"].append(box); cols["pt"].append(typ)
            cols["ps"].append(score); cols["pf"].append(fid)
        gt_path = os.path.join(gt_dir, name + ".txt")
        if not os.path.exists(gt_path):
            sys.exit(f"{gt_path}: ground truth of split id {name} is missing")
        for typ, box, level in read_objects(gt_path, True, profile):
            cols["gb"].append(box); cols["gt"].append(typ)
            cols["gf"].append(fid); cols["gd"].append(level)
    boxes = lambda b: tf.constant(np.array(b, np.float32).reshape(-1, 7))  # noqa: E731
    return dict(
        prediction_bbox=boxes(cols["pb"]),
        prediction_type=tf.constant(np.array(cols["pt"], np.uint8)),
        prediction_score=tf.constant(np.array(cols["ps"], np.float32)),
        prediction_frame_id=tf.constant(np.array(cols["pf"], np.int64)),
        prediction_overlap_nlz=tf.constant(np.zeros(len(cols["pt"]), bool)),
        ground_truth_bbox=boxes(cols["gb"]),
        ground_truth_type=tf.constant(np.array(cols["gt"], np.uint8)),
        ground_truth_frame_id=tf.constant(np.array(cols["gf"], np.int64)),
        ground_truth_difficulty=tf.constant(np.array(cols["gd"], np.uint8)),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("gt_dir")
    ap.add_argument("pred_dir")
    ap.add_argument("--split", help="file of frame ids, one per line")
    ap.add_argument("--profile", choices=("kitti", "waymo"), default="kitti")
    ap.add_argument("--time", action="store_true", help="print the op's seconds to stderr")
    args = ap.parse_args()

    ids = frame_ids(args.gt_dir, args.split)
    inputs = build_inputs(args.gt_dir, args.pred_dir, ids, args.profile)
    config = make_config()
    start = time.perf_counter()
    out = py_metrics_ops.detection_metrics(config=config.SerializeToString(), **inputs)
    ap_, aph, apl = (o.numpy() for o in out[:3])
    if args.time:
        print(f"detection_metrics: {time.perf_counter() - start:.3f} s "
              f"({len(ids)} frames, {inputs['prediction_type'].shape[0]} predictions, "
              f"{inputs['ground_truth_type'].shape[0]} ground truths)", file=sys.stderr)
    names = config_util_py.get_breakdown_names_from_config(config)
    assert len(names) == len(ap_), (len(names), len(ap_))
    result = {name: {"let_map": float(ap_[i]), "let_mapl": float(apl[i]),
                     "let_maph": float(aph[i])}
              for i, name in enumerate(names) if any(k in name for k in KEPT)}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

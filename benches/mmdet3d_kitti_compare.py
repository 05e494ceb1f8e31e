#!/usr/bin/env python3
"""mmdetection3d 0.17.1's KITTI evaluation (the one DAIR-V2X's single-view
configs use, `dataset_type = "KittiDataset"`) on a KITTI-format label folder
and result folder: the peer for checking kitti-prep's AP at DAIR-V2X-I's
IoU thresholds (Car 0.5, Pedestrian 0.25, Cyclist 0.25).

Nothing of mmdet3d is copied here: the script imports its
`mmdet3d/core/evaluation/kitti_utils/{eval,rotate_iou}.py` from an unpacked
mmdet3d 0.17.1 sdist outside this repository (pure Python + numba; torch
and mmcv are not needed, as the `kitti_utils` folder is put on sys.path and
imported as a top-level package):

    pip download mmdet3d==0.17.1 --no-deps --no-clean   # unpack the sdist, e.g. to /tmp/mmdet3d-0.17.1
    python3 -m venv /tmp/mmdet3d-venv && /tmp/mmdet3d-venv/bin/pip install 'numpy<2' numba==0.60.0
    NUMBA_ENABLE_CUDASIM=1 /tmp/mmdet3d-venv/bin/python benches/mmdet3d_kitti_compare.py \
        GT_DIR PRED_DIR [--split FILE] [--classes Car,Pedestrian,Cyclist] \
        [--mmdet3d /tmp/mmdet3d-0.17.1] [--no-kitti-eval] [--time]

`rotate_iou_gpu_eval` (BEV and 3D overlaps) is a numba.cuda kernel: without
a GPU set NUMBA_ENABLE_CUDASIM=1 (numba's CUDA simulator, slow: keep to a
few hundred frames). The script says on stderr which one ran.

What it builds (as mmdet3d does for KittiDataset):

- Frames: the ids of --split (one per line, blank lines skipped, order
  kept), else every `*.txt` of GT_DIR sorted. A frame without a result
  file has no detections.
- gt_annos / dt_annos: one dict per frame, read from the label files the
  way `get_label_anno` of mmdet3d's tools/data_converter/kitti_data_utils.py
  reads them (the infos' 'annos' that KittiDataset.evaluate passes on;
  result folders read alike): name, truncated, occluded (int), alpha, bbox
  (x1 y1 x2 y2), dimensions reordered from the file's h w l to l h w
  (`[:, [2, 0, 1]]`, mmdet3d's camera order, the one eval.py indexes:
  BEV takes dims[:, [0, 2]] = l, w with location[:, [0, 2]] = x, z), location
  (x y z, bottom centre), rotation_y, score (16th field; 0 for labels).
  DontCare lines are kept (eval.py's clean_data uses them). Differences in
  reading only: fields split on any whitespace (get_label_anno splits on
  single spaces) and blank lines skipped (it would fail on them).
- Evaluation, two calls into eval.py:
  1. `kitti_eval(gt_annos, dt_annos, classes, eval_types=['bbox', 'bev',
     '3d'])`, unchanged: its hard-coded overlaps are overlap_0_7 (every
     metric 0.7 / 0.5 / 0.5 for Car / Pedestrian / Cyclist) and overlap_0_5
     (bbox 0.7 / 0.5 / 0.5; bev and 3d 0.5 / 0.25 / 0.25: DAIR-V2X's
     thresholds). It reports AP11 only (`get_mAP`: precision at sample
     points 0, 4, ..., 40 of 41, / 11). Skipped with --no-kitti-eval.
  2. `eval_class(gt_annos, dt_annos, classes, [0, 1, 2], metric,
     min_overlaps)` for metric 0 (bbox, with compute_aos under kitti_eval's
     alpha test), 1 (bev) and 2 (3d), with min_overlaps of shape
     [3, 3, n_classes]: kitti_eval's two rows as above, plus a third row
     with DAIR's thresholds for bbox too (0.5 / 0.25 / 0.25 on every
     metric), so that 2D and AOS can be compared with kitti-prep at the
     same IoU. From its 41-point precision (and orientation) arrays:
     ap11 = `get_mAP` of eval.py (same numbers as call 1, checked: the
     largest difference is printed on stderr), ap40 = mean of points
     1..40 x 100 (what mmdet3d >= 1.0's get_mAP40 computes; 0.17.1 has no
     AP40).

Output, JSON on stdout, kitti-prep's layout with mmdet3d's metric names:

    {"Car": {"bbox": {"0.7": {"ap11": [e, m, h], "ap40": [e, m, h]}, "0.5": ...},
             "bev": {"0.7": ..., "0.5": ...}, "3d": {...}, "aos": {...}},
     "Pedestrian": {... "0.5", "0.25" ...}, ...,
     "_meta": {"frames": N, "mmdet3d": "0.17.1", "cudasim": true,
               "kitti_eval_ap11": {<kitti_eval's ret_dict>}, ...}}

IoU keys are the threshold of that metric (for aos: the bbox threshold it
is matched at); values in percent. --time prints the seconds of each call
to stderr.
"""

import argparse
import json
import os
import sys
import time

import numpy as np

CLASSES = ["Car", "Pedestrian", "Cyclist"]
CLASS_INDEX = {"Car": 0, "Pedestrian": 1, "Cyclist": 2}  # eval.py's class_to_name
# The thresholds of kitti_eval's two rows (eval.py lines 663-668), by metric
# (bbox, bev, 3d) and class (Car, Pedestrian, Cyclist), and DAIR-V2X's.
STRICT = [[0.7, 0.5, 0.5], [0.7, 0.5, 0.5], [0.7, 0.5, 0.5]]
LOOSE = [[0.7, 0.5, 0.5], [0.5, 0.25, 0.25], [0.5, 0.25, 0.25]]
DAIR = [[0.5, 0.25, 0.25], [0.5, 0.25, 0.25], [0.5, 0.25, 0.25]]
METRICS = ["bbox", "bev", "3d"]


def read_anno(path: str) -> dict:
    """One frame's annotation dict, as get_label_anno builds it."""
    rows = []
    if os.path.exists(path):
        with open(path) as f:
            rows = [ln.split() for ln in f if ln.strip()]
    n = len(rows)
    anno = {
        "name": np.array([r[0] for r in rows]),
        "truncated": np.array([float(r[1]) for r in rows]),
        "occluded": np.array([int(float(r[2])) for r in rows]),
        "alpha": np.array([float(r[3]) for r in rows]),
        "bbox": np.array([[float(v) for v in r[4:8]] for r in rows]).reshape(-1, 4),
        # h w l in the file -> l h w, mmdet3d's camera order
        "dimensions": np.array([[float(v) for v in r[8:11]] for r in rows]).reshape(-1, 3)[:, [2, 0, 1]],
        "location": np.array([[float(v) for v in r[11:14]] for r in rows]).reshape(-1, 3),
        "rotation_y": np.array([float(r[14]) for r in rows]).reshape(-1),
    }
    if n and all(len(r) >= 16 for r in rows):
        anno["score"] = np.array([float(r[15]) for r in rows])
    else:
        anno["score"] = np.zeros((n,))
    return anno


def frame_ids(gt_dir: str, split: str | None) -> list[str]:
    if split:
        with open(split) as f:
            return [s.strip() for s in f if s.strip()]
    return sorted(n[:-4] for n in os.listdir(gt_dir) if n.endswith(".txt"))


def ap40(prec: np.ndarray) -> np.ndarray:
    return prec[..., 1:41].sum(-1) / 40 * 100


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("gt_dir")
    ap.add_argument("pred_dir")
    ap.add_argument("--split")
    ap.add_argument("--classes", default=",".join(CLASSES))
    ap.add_argument("--mmdet3d", default="/tmp/mmdet3d-0.17.1",
                    help="an unpacked mmdet3d 0.17.1 source tree (outside this repository)")
    ap.add_argument("--no-kitti-eval", action="store_true",
                    help="skip the unchanged kitti_eval call (half the time)")
    ap.add_argument("--time", action="store_true")
    args = ap.parse_args()

    sys.path.insert(0, os.path.join(args.mmdet3d, "mmdet3d", "core", "evaluation"))
    from kitti_utils import eval as mm  # mmdet3d's eval.py, rotate_iou.py beside it

    cudasim = os.environ.get("NUMBA_ENABLE_CUDASIM") == "1"
    print(f"mmdet3d eval.py from {mm.__file__}; numba.cuda {'simulator' if cudasim else 'GPU'}",
          file=sys.stderr)

    classes = [c.strip() for c in args.classes.split(",") if c.strip()]
    for c in classes:
        if c not in CLASS_INDEX:
            sys.exit(f"unknown class {c!r}: one of {', '.join(CLASSES)}")
    cls_idx = [CLASS_INDEX[c] for c in classes]

    ids = frame_ids(args.gt_dir, args.split)
    t0 = time.perf_counter()
    gt_annos = [read_anno(os.path.join(args.gt_dir, i + ".txt")) for i in ids]
    dt_annos = [read_anno(os.path.join(args.pred_dir, i + ".txt")) for i in ids]
    t_read = time.perf_counter() - t0

    meta = {"frames": len(ids), "mmdet3d": "0.17.1", "eval_py": mm.__file__, "cudasim": cudasim,
            "rows": {"strict": "kitti_eval overlap_0_7", "loose": "kitti_eval overlap_0_5",
                     "dair": "DAIR-V2X thresholds on every metric (eval_class)"}}

    # 1. kitti_eval, unchanged (AP11 only).
    t_ke = None
    if not args.no_kitti_eval:
        t0 = time.perf_counter()
        result_str, ret = mm.kitti_eval(gt_annos, dt_annos, classes, eval_types=["bbox", "bev", "3d"])
        t_ke = time.perf_counter() - t0
        meta["kitti_eval_ap11"] = {k: float(v) for k, v in ret.items()}
        print(result_str, file=sys.stderr)

    # 2. eval_class with kitti_eval's rows plus DAIR's for every metric.
    rows = np.array([STRICT, LOOSE, DAIR])[:, :, cls_idx]  # [3, metric, class]
    # kitti_eval's AOS condition (eval.py lines 690-702)
    pred_alpha = any((a["alpha"] != -10).any() for a in dt_annos)
    valid_alpha_gt = next((a["alpha"][0] != -10 for a in gt_annos if len(a["alpha"])), False)
    compute_aos = bool(pred_alpha and valid_alpha_gt)
    out = {c: {} for c in classes}
    t0 = time.perf_counter()
    for metric, mname in enumerate(METRICS):
        r = mm.eval_class(gt_annos, dt_annos, cls_idx, [0, 1, 2], metric, rows,
                          compute_aos=(metric == 0 and compute_aos))
        kinds = [(mname, r["precision"])]
        if metric == 0:
            kinds.append(("aos", r["orientation"] if compute_aos else None))
        for kname, arr in kinds:
            for j, c in enumerate(classes):
                d = out[c].setdefault(kname, {} if arr is not None else None)
                if arr is None:
                    continue
                for k in range(rows.shape[0]):
                    key = f"{rows[k, metric, j]:g}"
                    # arr: [class, difficulty, row, 41]
                    d[key] = {"ap11": [float(v) for v in mm.get_mAP(arr[j, :, k])],
                              "ap40": [float(v) for v in ap40(arr[j, :, k])]}
    t_ec = time.perf_counter() - t0

    # Our AP11 against kitti_eval's own figures.
    if "kitti_eval_ap11" in meta:
        names = {"bbox": "2D", "bev": "BEV", "3d": "3D"}
        worst = 0.0
        for c in classes:
            for m in METRICS:
                for k, row in (("strict", STRICT), ("loose", LOOSE)):
                    iou = f"{row[METRICS.index(m)][CLASS_INDEX[c]]:g}"
                    for di, dn in enumerate(["easy", "moderate", "hard"]):
                        ref = meta["kitti_eval_ap11"][f"KITTI/{c}_{names[m]}_{dn}_{k}"]
                        worst = max(worst, abs(ref - out[c][m][iou]["ap11"][di]))
        meta["ap11_vs_kitti_eval_max_abs_diff"] = worst
        print(f"eval_class AP11 vs kitti_eval: largest difference {worst:.3g}", file=sys.stderr)
    meta["aos_computed"] = compute_aos
    meta["seconds"] = {"read": t_read, "kitti_eval": t_ke, "eval_class_3_metrics": t_ec}
    if args.time:
        print(f"read {t_read:.2f} s; kitti_eval {t_ke if t_ke is None else round(t_ke, 2)} s; "
              f"eval_class (bbox+aos, bev, 3d; 3 rows) {t_ec:.2f} s", file=sys.stderr)
    out["_meta"] = meta
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()

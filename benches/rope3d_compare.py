#!/usr/bin/env python3
"""Rope3D's own eval_tools, unmodified, on a KITTI-format ground-truth
folder and result folder: the peer for the side-by-side check of
kitti-prep's implementation (src/eval/rope3d.rs). The toolkit is
liyingying0113/rope3d-dataset-tools (eval_tools/, commit 8885982); copy its
eval_tools/ folder anywhere outside this repository and name it with
--toolkit. It needs numpy 1.x (numpy 2 breaks it), matplotlib, pillow,
protobuf and opencv (roi_filter.py imports cv2), e.g. a venv with
numpy==1.26.4 matplotlib pillow protobuf opencv-python-headless.

    python benches/rope3d_compare.py run --toolkit EVAL_TOOLS --work DIR \\
        --gt GT_DIR --pred PRED_DIR --calib CALIB_DIR --denorm DENORM_DIR \\
        [--masks MASK_DIR] [--ids FILE] [--iou 0.5] [--json OUT] [--time]
    python benches/rope3d_compare.py diff TOOLKIT_JSON OURS_JSON \\
        [--log TOOLKIT_LOG --table OURS_TABLE] [--tol 1e-4]
    python benches/rope3d_compare.py mask-check --masks MASK_DIR --decoded DIR

`run` runs the README's five steps in one Python process, each as the
toolkit's own function or script (none of its files is edited), in --work:

1. convert_FineclsToCoarse.convert_fine2coarse on the ground truth and on
   the results. The toolkit compares types as written and coarsens ground
   truth only; here both folders are coarsened (kitti-prep reads results
   through the same mapping), after their first token is lower-cased
   (KITTI writes `Car`, `Van`; the eval itself lower-cases, eval:219). The
   converter imports `config_util`, which the repository lacks: an empty
   module stands in (only its `update`, under `__main__`, uses it).
2-3. with --masks, roi_filter.py (run as a script, argv set, cwd the work
   folder with `mask` linked to MASK_DIR, as it globs `./mask/`) on both.
4. convert_Pedestrian_ry2GT_4cls.convert_ry2gt.
5. run_eval_distance_v2x_ground_4categories.evaluate_SurveillanceCamera
   once per class, car, big_vehicle, cyclist, pedestrian, as its __main__
   does; its log file is kept as --work/result.txt (the table `diff
   --log` compares with kitti-prep's render byte for byte).

Frames: the ids of --ids (one a line) or every `.txt` of PRED_DIR, those
with a result file and a ground-truth file (the toolkit lists the result
folder and skips frames without ground truth).

The table prints 3 decimals, so the full-precision figures are taken
afterwards from the toolkit's own functions on the files step 4 wrote: the
eval's per-file loop (eval:478-498) calling its
calc_relative_error_of_files_Surver_ground, then its compute_similarity,
then the row arithmetic of evaluate_SurveillanceCamera (eval:504-623)
restated here in numpy as it is written there. They are printed (or
written to --json) as JSON in the field names of kitti-prep's
Rope3dScores: {"iou_thresh", "classes": [{"class", "matched", "all": row
or null, "ranges": [row, ...]}]}, a row being {"range", "total", "acs",
"aos", "aas", "ags", "added", "agd4_mean", "agd4_q90", "agd4_q99",
"mean_m", "q99_m"}. NaN is written null.

--time prints to stderr the seconds of steps 1-5 and of step 5 alone.

`diff` compares two such JSON files (every number within --tol; the same
classes, rows and counts; OURS_JSON may be the output of `kitti-prep eval
--metric rope3d --format json`) and, with --log and --table, the toolkit's
log file with kitti-prep's rendered table (the text output of `kitti-prep
eval --metric rope3d`), byte for byte. Exit 1 on any difference.

`mask-check` compares PIL's decoding of every mask `*.jpg` with the raw RGB
that kitti-prep's image crate decoded (DIR/<name>.rgb, written by the
ignored test `eval::rope3d::tests::decode_masks`): pixels that differ in
any channel, the largest channel difference, and pixels where being
exactly (255, 255, 255), the ROI rule, differs.
"""

import argparse
import contextlib
import glob
import json
import math
import os
import runpy
import shutil
import sys
import time
import types

import numpy

CLASSES = ["car", "big_vehicle", "cyclist", "pedestrian"]


def frame_ids(args):
    if args.ids:
        with open(args.ids) as f:
            ids = [line.strip() for line in f if line.strip()]
    else:
        ids = [n[:-4] for n in os.listdir(args.pred) if n.endswith(".txt")]
    return sorted(i for i in ids
                  if os.path.exists(os.path.join(args.pred, i + ".txt"))
                  and os.path.exists(os.path.join(args.gt, i + ".txt")))


def lower_types(src_dir, dst_dir, ids):
    """Copies each file with its lines' first token lower-cased; every other
    byte as written (the toolkit's converter splits lines on single
    spaces)."""
    os.makedirs(dst_dir)
    for i in ids:
        with open(os.path.join(src_dir, i + ".txt")) as f:
            lines = f.readlines()
        out = []
        for line in lines:
            head, sep, rest = line.partition(" ")
            out.append(head.lower() + sep + rest)
        with open(os.path.join(dst_dir, i + ".txt"), "w") as f:
            f.writelines(out)


def to_json_number(v):
    v = float(v)
    return None if math.isnan(v) else v


def row(range_name, total, acs, aos, aas, ags, added, agd4_mean, q90, q99,
        mean_m, q99_m):
    return {"range": range_name, "total": int(total),
            "acs": to_json_number(acs), "aos": to_json_number(aos),
            "aas": to_json_number(aas), "ags": to_json_number(ags),
            "added": to_json_number(added),
            "agd4_mean": to_json_number(agd4_mean),
            "agd4_q90": to_json_number(q90), "agd4_q99": to_json_number(q99),
            "mean_m": None if mean_m is None else to_json_number(mean_m),
            "q99_m": None if q99_m is None else to_json_number(q99_m)}


def full_precision(ev, config, res_dir, gt_dir, iou, set_type,
                   range_min=0, range_max=120, range_step=30):
    """evaluate_SurveillanceCamera's figures for one class before they are
    printed: its loop over the result folder (eval:469-498) with the
    toolkit's functions, then its arithmetic (eval:504-623)."""
    names = sorted(os.listdir(res_dir))
    detail_file = os.path.join(config.debug_dir, "detail.txt")
    list_rerr_dist, list_similarity = [], []
    for name in names:
        key = name.strip().split("/")[-1].split(".")[0]
        intrinsic = ev.read_kitti_cal(os.path.join(config.intrinsic_dir, key + ".txt"))
        intrinsic = numpy.matrix(intrinsic).reshape(4, 4)
        denorm = ev.read_kitti_denorm(os.path.join(config.denorm_dir, key + ".txt"))
        file_gt = os.path.join(gt_dir, key + ".txt")
        file_res = os.path.join(res_dir, key + ".txt")
        if not os.path.exists(file_gt):
            continue
        rerr, _, sims = ev.calc_relative_error_of_files_Surver_ground(
            file_res, file_gt, intrinsic, detail_file, denorm,
            set_type=set_type, iou_thres=iou)
        list_rerr_dist += rerr
        list_similarity += sims
    out = {"class": set_type[0], "matched": len(list_similarity),
           "all": None, "ranges": []}
    if len(list_similarity) < 1:
        return out
    (_, [ACS, AOS, AAS, AGD4_abs, AGD4_Q90, AGD4_Q99, AGD4_rel],
     ACS_list, AOS_list, AAS_list, AGD4_abs_list, AGD4_rel_list) = \
        ev.compute_similarity(list_similarity)
    within = [r[2] for r in list_rerr_dist if range_min < r[1] <= range_max]
    out["all"] = row(
        "all", len(within), ACS, AOS, AAS, AGD4_rel,
        (ACS + AOS + AAS + AGD4_rel) / 4.0, AGD4_abs, AGD4_Q90, AGD4_Q99,
        numpy.mean(within) if within else None,
        numpy.percentile(within, 99) if within else None)
    for start in range(range_min, range_max, range_step):
        end = start + range_step
        idx = [k for k, r in enumerate(list_rerr_dist) if start < r[1] <= end]
        if not idx:
            continue
        acs = [ACS_list[k] for k in idx]
        aos = [AOS_list[k] for k in idx]
        aas = [AAS_list[k] for k in idx]
        ags = [AGD4_rel_list[k] for k in idx]
        agd4 = [AGD4_abs_list[k] for k in idx]
        dist2 = [list_rerr_dist[k][2] for k in idx]
        out["ranges"].append(row(
            "%d-%d" % (start, end), len(idx),
            numpy.sum(numpy.array(acs)) / len(acs),
            numpy.sum(numpy.array(aos)) / len(aos),
            numpy.sum(numpy.array(aas)) / len(aas),
            numpy.sum(numpy.array(ags)) / len(ags),
            numpy.sum(numpy.array(acs + aos + aas + ags)) / len(acs) / 4.0,
            numpy.sum(numpy.array(agd4)) / len(agd4),
            numpy.percentile(agd4, 90), numpy.percentile(agd4, 99),
            numpy.mean(dist2), numpy.percentile(dist2, 99)))
    return out


def cmd_run(args):
    toolkit = os.path.abspath(args.toolkit)
    work = os.path.abspath(args.work)
    for p in ("gt", "pred", "calib", "denorm", "masks"):
        if getattr(args, p):
            setattr(args, p, os.path.abspath(getattr(args, p)))
    if os.path.exists(work):
        shutil.rmtree(work)
    os.makedirs(work)
    ids = frame_ids(args)
    lower_types(args.gt, os.path.join(work, "label_9cls"), ids)
    lower_types(args.pred, os.path.join(work, "pred_lower"), ids)

    os.chdir(work)  # config4cls makes ./debug; roi_filter globs ./mask/
    sys.path.insert(0, toolkit)
    sys.modules.setdefault("config_util", types.ModuleType("config_util"))
    stdout = open(os.path.join(work, "toolkit_stdout.txt"), "w")
    with contextlib.redirect_stdout(stdout):
        import config4cls as config
        import convert_FineclsToCoarse as fine2coarse
        import convert_Pedestrian_ry2GT_4cls as pedestrian
        import run_eval_distance_v2x_ground_4categories as ev
    config.intrinsic_dir = args.calib
    config.denorm_dir = args.denorm
    config.debug_dir = os.path.join(work, "debug")
    log_file = os.path.join(work, "result.txt")

    t0 = time.perf_counter()
    with contextlib.redirect_stdout(stdout):
        # Step 1.
        config.label_dir_9cls = os.path.join(work, "label_9cls")
        fine2coarse.convert_fine2coarse(coarse_gt_path=os.path.join(work, "gt_coarse"))
        config.label_dir_9cls = os.path.join(work, "pred_lower")
        fine2coarse.convert_fine2coarse(coarse_gt_path=os.path.join(work, "res_coarse"))
        gt_dir = os.path.join(work, "gt_coarse", "label_2")
        res_dir = os.path.join(work, "res_filter")
        # Steps 2 and 3.
        if args.masks:
            os.symlink(args.masks, os.path.join(work, "mask"))
            for src, dst in ((gt_dir, os.path.join(work, "gt_filter")),
                             (os.path.join(work, "res_coarse", "label_2"), res_dir)):
                sys.argv = ["roi_filter.py", "--txt_dir", src, "--output_dir", dst]
                runpy.run_path(os.path.join(toolkit, "roi_filter.py"), run_name="__main__")
            gt_dir = os.path.join(work, "gt_filter")
        else:
            os.rename(os.path.join(work, "res_coarse", "label_2"), res_dir)
        # Step 4: it writes <folder>_ped by replacing the folder's name in
        # the whole path, so the name must occur once.
        assert (res_dir + "/").count("res_filter") == 1, res_dir
        config.label_dir = gt_dir
        config.transform_detection_dir = res_dir
        pedestrian.convert_ry2gt()
        # Step 5.
        t5 = time.perf_counter()
        config.transform_detection_dir = res_dir + "_ped"
        for c in CLASSES:
            ev.evaluate_SurveillanceCamera(log_file=log_file, set_type=[c],
                                           coarse_label_path=None,
                                           iou_thresh=args.iou)
    t1 = time.perf_counter()
    if args.time:
        print("toolkit: %d frames, steps 1-5 %.3f s, eval (step 5) %.3f s"
              % (len(ids), t1 - t0, t1 - t5), file=sys.stderr)

    config.debug_flag = False  # the debug detail file is the toolkit run's
    with contextlib.redirect_stdout(stdout):
        scores = {"iou_thresh": float(args.iou),
                  "classes": [full_precision(ev, config, res_dir + "_ped", gt_dir,
                                             args.iou, [c]) for c in CLASSES]}
    text = json.dumps(scores, indent=2)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text)
    else:
        print(text)


def walk(a, b, path, out):
    """Every number pair of two JSON values (out['diffs']) and every
    structural difference (out['mismatch'])."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            out["mismatch"].append("%s: keys %s vs %s" % (path, sorted(a), sorted(b)))
        for k in sorted(set(a) & set(b)):
            walk(a[k], b[k], path + "." + k, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out["mismatch"].append("%s: %d vs %d items" % (path, len(a), len(b)))
        for k, (x, y) in enumerate(zip(a, b)):
            walk(x, y, "%s[%d]" % (path, k), out)
    elif isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        if a != b:
            out["mismatch"].append("%s: %r vs %r" % (path, a, b))
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if isinstance(a, int) and isinstance(b, int) and a != b:
            out["mismatch"].append("%s: %d vs %d" % (path, a, b))
        out["diffs"].append((abs(a - b), path, a, b))
    elif a != b:
        out["mismatch"].append("%s: %r vs %r" % (path, a, b))


def cmd_diff(args):
    with open(args.toolkit_json) as f:
        theirs = json.load(f)
    with open(args.ours_json) as f:
        ours = json.load(f)
    # `kitti-prep eval --metric rope3d --format json` holds it under its
    # metric's name.
    ours = ours.get("rope3d", ours)
    out = {"diffs": [], "mismatch": []}
    walk(theirs, ours, "", out)
    worst = max(out["diffs"], default=(0.0, "", None, None))
    ok = not out["mismatch"] and worst[0] <= args.tol
    print("numbers compared: %d; largest difference %.3g at %s (toolkit %r, ours %r)"
          % (len(out["diffs"]), worst[0], worst[1] or "-", worst[2], worst[3]))
    for m in out["mismatch"]:
        print("mismatch " + m)
    if args.log and args.table:
        with open(args.log) as f:
            log = f.read()
        with open(args.table) as f:
            table = f.read()
        # `kitti-prep eval --metric rope3d` text: the table follows its
        # heading line.
        heading = "==== Rope3D similarity scores"
        if heading in table:
            table = table.split(heading, 1)[1].split("\n", 1)[1]
        if log == table:
            print("table: identical to the toolkit's log (%d bytes)" % len(log))
        else:
            ok = False
            a, b = log.splitlines(), table.splitlines()
            k = next((k for k, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
            print("table differs at line %d:\n  toolkit %r\n  ours    %r"
                  % (k + 1, a[k] if k < len(a) else None, b[k] if k < len(b) else None))
    sys.exit(0 if ok else 1)


def cmd_mask_check(args):
    from PIL import Image
    totals = {"masks": 0, "pixels": 0, "differing": 0, "white_differs": 0, "max_diff": 0}
    for path in sorted(glob.glob(os.path.join(args.masks, "*.jpg"))):
        name = os.path.basename(path)
        img = Image.open(path)
        pil = numpy.asarray(img.convert("RGB"), dtype=numpy.int16)
        h, w, _ = pil.shape
        with open(os.path.join(args.decoded, name + ".rgb"), "rb") as f:
            ours = numpy.frombuffer(f.read(), dtype=numpy.uint8).astype(numpy.int16)
        ours = ours.reshape(h, w, 3)
        diff = numpy.abs(pil - ours)
        differing = int((diff.max(axis=2) > 0).sum())
        white_pil = (pil == 255).all(axis=2)
        white_ours = (ours == 255).all(axis=2)
        row = {"mask": name, "mode": img.mode, "size": [w, h],
               "differing": differing, "max_diff": int(diff.max()),
               "white_pil": int(white_pil.sum()), "white_ours": int(white_ours.sum()),
               "white_differs": int((white_pil != white_ours).sum())}
        print(json.dumps(row))
        totals["masks"] += 1
        totals["pixels"] += w * h
        totals["differing"] += differing
        totals["white_differs"] += row["white_differs"]
        totals["max_diff"] = max(totals["max_diff"], row["max_diff"])
    print(json.dumps({"total": totals}))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("--toolkit", required=True, help="a copy of eval_tools/")
    r.add_argument("--work", required=True, help="scratch folder (emptied)")
    r.add_argument("--gt", required=True)
    r.add_argument("--pred", required=True)
    r.add_argument("--calib", required=True)
    r.add_argument("--denorm", required=True)
    r.add_argument("--masks")
    r.add_argument("--ids")
    r.add_argument("--iou", type=float, default=0.5)
    r.add_argument("--json")
    r.add_argument("--time", action="store_true")
    d = sub.add_parser("diff")
    d.add_argument("toolkit_json")
    d.add_argument("ours_json")
    d.add_argument("--log")
    d.add_argument("--table")
    d.add_argument("--tol", type=float, default=1e-4)
    m = sub.add_parser("mask-check")
    m.add_argument("--masks", required=True)
    m.add_argument("--decoded", required=True)
    args = p.parse_args()
    {"run": cmd_run, "diff": cmd_diff, "mask-check": cmd_mask_check}[args.command](args)


if __name__ == "__main__":
    main()

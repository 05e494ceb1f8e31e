#!/usr/bin/env python3
"""Side-by-side table of `kitti-prep eval --format json` and the official
KITTI devkit's stats files, for docs/eval.md.

The devkit writes, per class and metric, stats_<class>_<name>.txt with one
line per difficulty (easy, moderate, hard) of interpolated precision (or
orientation similarity) at its recall steps. AP|R40 is the mean of steps
1..40 of the 41-step build (the official devkit), and AP|R11 the mean of
steps 0, 4, ..., 40 of the same stats files (what `kitti-prep eval`
computes by default), from OUT_PREFIX_41_{strict,loose}.
With --r11-variant (for `kitti-prep eval --r11 variant-11-steps`), AP|R11
is instead the mean of all 11 steps of an 11-step build of the devkit (a
variant, N_SAMPLE_PTS = 11), from OUT_PREFIX_11_{strict,loose}.

usage: devkit_compare.py [--r11-variant] OUT_PREFIX OURS.json [TITLE]
Prints a Markdown table and the largest absolute difference.
"""
import json
import os
import sys

METRICS = [("2d", "detection"), ("aos", "orientation"),
           ("bev", "detection_ground"), ("3d", "detection_3d")]
IOUS = {"Car": ("0.7", "0.5"), "Pedestrian": ("0.5", "0.25"),
        "Cyclist": ("0.5", "0.25")}


def devkit_ap(prefix, points, loose, cls, name, r11_variant=False):
    build_points = 11 if (points == 11 and r11_variant) else 41
    build = "%s_%d_%s" % (prefix, build_points, "loose" if loose else "strict")
    path = os.path.join(build, "stats_%s_%s.txt" % (cls.lower(), name))
    if not os.path.exists(path):
        return None
    out = []
    for line in open(path):
        v = [float(x) for x in line.split()]
        if not v:
            continue
        if points == 41:
            used = v[1:41]
        elif r11_variant:
            used = v[0:11]
        else:
            used = v[0:41:4]
        out.append(sum(used) / len(used) * 100.0)
    return out if len(out) == 3 else None


def main():
    args = sys.argv[1:]
    r11_variant = "--r11-variant" in args
    args = [a for a in args if a != "--r11-variant"]
    prefix, ours_path = args[0], args[1]
    title = args[2] if len(args) > 2 else prefix
    ours = json.load(open(ours_path))
    worst = (0.0, None)
    rows = []
    for cls in ("Car", "Pedestrian", "Cyclist"):
        if cls not in ours:
            continue
        for key, name in METRICS:
            for k, iou in enumerate(IOUS[cls]):
                for points, field in ((41, "ap40"), (11, "ap11")):
                    dk = devkit_ap(prefix, points, k == 1, cls, name, r11_variant)
                    mine = ours[cls][key][iou][field]
                    if dk is None or mine is None:
                        continue
                    diff = max(abs(a - b) for a, b in zip(dk, mine))
                    if diff > worst[0] or worst[1] is None:
                        worst = (diff, (cls, key, iou, field))
                    rows.append("| %s | %s | %s | %s | %s | %s | %.4f |" % (
                        cls, key, iou, "R40" if points == 41 else "R11",
                        " / ".join("%.4f" % a for a in dk),
                        " / ".join("%.4f" % b for b in mine), diff))
    print("#### %s\n" % title)
    print("| class | metric | IoU | AP | devkit easy / mod / hard |"
          " kitti-prep easy / mod / hard | max abs diff |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print("\n%d rows; largest difference %.6f (%s)\n" % (
        len(rows), worst[0], " ".join(worst[1]) if worst[1] else "-"))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""A seeded, synthetic detector: perturbs a KITTI label folder into a KITTI
result folder, for all metric comparisons (kitti-prep against the KITTI
devkit, nuscenes-devkit, waymo-open-dataset, ...). Pure Python:

    python3 benches/perturb_results.py GT_DIR OUT_DIR --seed N [--split FILE]

Each Car / Pedestrian / Cyclist object (type in any case; other types are
not written) is missed with probability 0.15; otherwise it is written with
each of h, w, l scaled by an independent factor in [0.85, 1.2], x moved by
up to +-0.6 m, z (depth, the error LET tolerates) by up to +-1 m, ry by up
to +-0.3 rad, the 2D box edges by up to +-4 px, alpha recomputed as
ry - atan2(x, z), and a score uniform in [0, 1]. 10 % of the written
objects get a duplicate moved by up to +-0.2 m in x and z, with its own
score. 30 % of the frames get one false positive of a random class, placed
at random on the ground (its 2D box from a typical KITTI P2). Lines have 16
fields, the 16th the score; truncated and occluded are -1. Every frame of
the split (without --split: every .txt of GT_DIR) gets a file, maybe empty.
The randomness of a frame depends on the seed and the frame id only, so a
frame comes out the same whatever split it is in. OUT_DIR may not be GT_DIR
or lie inside it.
"""

import argparse
import math
import os
import random
import sys

CLASSES = {"car": (1.53, 1.63, 3.88), "pedestrian": (1.76, 0.66, 0.84),
           "cyclist": (1.74, 0.60, 1.76)}  # typical h, w, l
FOCAL, CU, CV = 721.5377, 609.5593, 172.854  # a typical KITTI P2


def line(typ: str, box2d: list[float], dims: list[float], loc: list[float],
         ry: float, score: float) -> str:
    x, _, z = loc
    ry = (ry + math.pi) % (2 * math.pi) - math.pi
    alpha = (ry - math.atan2(x, z) + math.pi) % (2 * math.pi) - math.pi
    x1, y1, x2, y2 = box2d
    return ("%s -1 -1 %.4f %.2f %.2f %.2f %.2f %.4f %.4f %.4f %.4f %.4f %.4f %.4f %.4f"
            % (typ, alpha, x1, y1, x2, y2, *dims, *loc, ry, score))


def jitter_box(rng: random.Random, b: list[float]) -> list[float]:
    x1, y1, x2, y2 = (v + rng.uniform(-4, 4) for v in b)
    x1, y1, x2, y2 = min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2)
    # At least a pixel wide and high: an empty 2D box is an invalid line
    # (kitti-prep reports and drops it), and this makes valid results.
    return [x1, y1, max(x2, x1 + 1.0), max(y2, y1 + 1.0)]


def false_positive(rng: random.Random) -> str:
    typ = rng.choice(sorted(CLASSES))
    h, w, l = (d * rng.uniform(0.9, 1.1) for d in CLASSES[typ])
    x, z, ry = rng.uniform(-15, 15), rng.uniform(5, 60), rng.uniform(-math.pi, math.pi)
    y = 1.65  # camera height above the ground
    us = [CU + FOCAL * (x + dx) / z for dx in (-l / 2, l / 2)]
    vs = [CV + FOCAL * dy / z for dy in (y - h, y)]
    return line(typ.capitalize(), [min(us), min(vs), max(us), max(vs)],
                [h, w, l], [x, y, z], ry, rng.random())


def perturb_frame(rng: random.Random, gt_lines: list[str]) -> list[str]:
    out = []
    for raw in gt_lines:
        t = raw.split()
        if len(t) < 15 or t[0].lower() not in CLASSES:
            continue
        if rng.random() < 0.15:
            continue
        v = [float(s) for s in t[4:15]]
        box2d = jitter_box(rng, v[0:4])
        dims = [d * rng.uniform(0.85, 1.2) for d in v[4:7]]
        loc = [v[7] + rng.uniform(-0.6, 0.6), v[8], v[9] + rng.uniform(-1.0, 1.0)]
        ry = v[10] + rng.uniform(-0.3, 0.3)
        out.append(line(t[0], box2d, dims, loc, ry, rng.random()))
        if rng.random() < 0.10:
            dup = [loc[0] + rng.uniform(-0.2, 0.2), loc[1], loc[2] + rng.uniform(-0.2, 0.2)]
            out.append(line(t[0], box2d, dims, dup, ry, rng.random()))
    if rng.random() < 0.30:
        out.append(false_positive(rng))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("gt_dir")
    ap.add_argument("out_dir")
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--split", help="file of frame ids, one per line")
    args = ap.parse_args()

    gt, out = os.path.realpath(args.gt_dir), os.path.realpath(args.out_dir)
    if os.path.commonpath([gt, out]) == gt:
        sys.exit(f"refusing to write into the label folder: {out} is {gt} or inside it")
    if args.split:
        with open(args.split) as f:
            ids = sorted({s.strip() for s in f if s.strip()})
    else:
        ids = sorted(n[:-4] for n in os.listdir(gt) if n.endswith(".txt"))
    os.makedirs(out, exist_ok=True)
    for fid in ids:
        rng = random.Random(f"{args.seed}:{fid}")
        with open(os.path.join(gt, fid + ".txt")) as f:
            lines = perturb_frame(rng, f.readlines())
        with open(os.path.join(out, fid + ".txt"), "w") as f:
            f.write("".join(s + "\n" for s in lines))
    print(f"{len(ids)} frames written to {out}", file=sys.stderr)


if __name__ == "__main__":
    main()

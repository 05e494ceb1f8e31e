#!/usr/bin/env python3
"""Reference for `kitti-prep fix-boxes`: the straightforward Python/numpy
per-object loop a researcher would write, doing the same projection
(corners, near-plane clipping of the box edges, homogeneous projection with
P2, convex hull clipped to the image, bounds rounded to two decimals) and
writing the same label files.

Used two ways (see docs/benchmarks.md):
  * speed baseline:  python3 benches/fix_boxes_reference.py ROOT OUT [--image-sizes FILE]
  * independent check of the Rust output: compare OUT with `fix-boxes --out`.
"""
import argparse
import os
import struct
import sys

import numpy as np

NEAR = 0.1
EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
         (0, 4), (1, 5), (2, 6), (3, 7)]


def read_calib_p2(path):
    for line in open(path):
        if line.startswith("P2:"):
            return np.array([float(v) for v in line.split()[1:]]).reshape(3, 4)
    raise ValueError(f"{path}: no P2")


def png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    return struct.unpack(">II", head[16:24])


def corners(h, w, l, x, y, z, ry):
    xs = np.array([l, l, -l, -l, l, l, -l, -l]) / 2
    ys = np.array([0, 0, 0, 0, -h, -h, -h, -h])
    zs = np.array([w, -w, -w, w, w, -w, -w, w]) / 2
    c, s = np.cos(ry), np.sin(ry)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return (rot @ np.vstack([xs, ys, zs])).T + np.array([x, y, z])


def near_clip(pts):
    front = pts[:, 2] >= NEAR
    out = [p for p in pts[front]]
    if not front.all() and front.any():
        for a, b in EDGES:
            if front[a] != front[b]:
                t = (NEAR - pts[a, 2]) / (pts[b, 2] - pts[a, 2])
                q = pts[a] + (pts[b] - pts[a]) * t
                q[2] = NEAR
                out.append(q)
    return np.array(out)


def hull(points):
    pts = sorted(set(map(tuple, points)))
    if len(pts) < 3:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def clip_to_rect(poly, x1, y1, x2, y2):
    for axis, bound, sign in ((0, x1, 1), (0, x2, -1), (1, y1, 1), (1, y2, -1)):
        if not poly:
            break
        src, poly = poly, []
        for i, cur in enumerate(src):
            prev = src[i - 1]
            cin = sign * (cur[axis] - bound) >= 0
            pin = sign * (prev[axis] - bound) >= 0
            if cin != pin:
                t = (bound - prev[axis]) / (cur[axis] - prev[axis])
                q = [prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])]
                q[axis] = bound
                poly.append(q)
            if cin:
                poly.append(list(cur))
    return poly


def fmt(v):
    s = f"{v:.2f}"
    return "0.00" if s == "-0.00" else s


def fix_box(p2, W, H, h, w, l, x, y, z, ry):
    pts = near_clip(corners(h, w, l, x, y, z, ry))
    if len(pts) == 0:
        return None
    q = p2 @ np.hstack([pts, np.ones((len(pts), 1))]).T
    uv = (q[:2] / q[2]).T
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    if lo[0] >= 0 and lo[1] >= 0 and hi[0] <= W - 1 and hi[1] <= H - 1:
        box = (lo[0], lo[1], hi[0], hi[1])
    else:
        poly = clip_to_rect(hull(uv), 0.0, 0.0, W - 1.0, H - 1.0)
        if not poly:
            return None
        poly = np.array(poly)
        box = (*poly.min(axis=0), *poly.max(axis=0))
    if box[2] - box[0] <= 0 or box[3] - box[1] <= 0:
        return None
    return box


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("root")
    ap.add_argument("out")
    ap.add_argument("--image-sizes")
    args = ap.parse_args()
    data = os.path.join(args.root, "training") if os.path.isdir(os.path.join(args.root, "training")) else args.root
    sizes = {}
    if args.image_sizes:
        for line in open(args.image_sizes):
            if line.startswith("#"):
                continue
            t = line.split("\t")
            sizes[t[0]] = (int(t[4]), int(t[5]))
    os.makedirs(args.out, exist_ok=True)
    ids = sorted(f[:-4] for f in os.listdir(os.path.join(data, "label_2")) if f.endswith(".txt"))
    for fid in ids:
        p2 = read_calib_p2(os.path.join(data, "calib", fid + ".txt"))
        png = os.path.join(data, "image_2", fid + ".png")
        W, H = png_size(png) if os.path.exists(png) else sizes.get(fid, (1242, 375))
        out_lines = []
        for line in open(os.path.join(data, "label_2", fid + ".txt")).read().split("\n"):
            t = line.split(" ")
            if len(t) >= 15 and t[0] != "DontCare":
                h, w, l, x, y, z, ry = map(float, t[8:15])
                box = fix_box(p2, W, H, h, w, l, x, y, z, ry)
                if box is not None:
                    t[4:8] = [fmt(v) for v in box]
                line = " ".join(t)
            out_lines.append(line)
        with open(os.path.join(args.out, fid + ".txt"), "w") as f:
            f.write("\n".join(out_lines))
    print(f"wrote {len(ids)} frames", file=sys.stderr)


if __name__ == "__main__":
    main()

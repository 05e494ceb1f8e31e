#!/usr/bin/env python3
"""Writes a KITTI root (labels and calibs) in each built-in profile's
dialect, for the per-profile speed benchmark of docs/benchmarks.md:

    python3 benches/dialect_roots.py ../shared/kitti/training OUT

OUT/NAME is a root of profile NAME holding the same frames: class names as
that dataset writes them, alpha -10 where the profile recomputes it,
rotation_y past pi where it wraps, the 16th field, dimension order,
truncation states, calibs of P2 alone where the profile reads them so, and
a level ground plane where it has one. No images: the benchmark gives
--image-sizes. Standard library only.
"""

import math
import os
import sys

NAMES = {
    # KITTI class -> the name each dialect writes (None: left out).
    "nuscenes": {"Car": "car", "Van": "car", "Truck": "truck", "Pedestrian": "pedestrian",
                 "Person_sitting": "pedestrian", "Cyclist": "bicycle", "Tram": "bus", "Misc": "barrier"},
    "waymo": {"Car": "Car", "Van": "Car", "Truck": "Car", "Tram": "Car", "Pedestrian": "Pedestrian",
              "Person_sitting": "Pedestrian", "Cyclist": "Cyclist", "Misc": "Sign", "DontCare": "DontCare"},
    "kitti360": {"Car": "Car", "Van": "Car", "Truck": "Truck", "Pedestrian": "Pedestrian",
                 "Person_sitting": "Pedestrian", "Cyclist": "Cyclist", "Misc": "Building"},
    "rope3d": {"Car": "car", "Van": "van", "Truck": "truck", "Tram": "bus", "Pedestrian": "pedestrian",
               "Person_sitting": "pedestrian", "Cyclist": "cyclist", "Misc": "unknown_unmovable"},
    "dair-v2x": {"Car": "Car", "Van": "Van", "Truck": "Truck", "Tram": "Bus", "Pedestrian": "Pedestrian",
                 "Person_sitting": "Pedestrian", "Cyclist": "Cyclist", "Misc": "Trafficcone"},
}
LAYOUT = {  # label dir, calib dir, ground dir
    "nuscenes": ("label_2", "calib", None),
    "waymo": ("label", "calib", None),
    "kitti360": ("label", "calib", None),
    "rope3d": ("label_2", "calib", "denorm"),
    "dair-v2x": ("label_2", "calib", "denorm"),
}


def convert(name, fields):
    t = fields
    kind = NAMES[name].get(t[0])
    if kind is None:
        return None
    t = [kind] + t[1:15]
    trunc = float(t[1])
    if name in ("rope3d", "dair-v2x"):
        t[1] = "0" if trunc == 0 else ("1" if trunc <= 0.3 else "2")
        ry = float(t[14])
        if kind != "DontCare" and ry < -math.pi / 2:
            t[14] = repr(ry + 2 * math.pi)
    if name in ("nuscenes", "waymo") and kind != "DontCare":
        t[3] = "-10"
    if name == "waymo":
        ry = float(t[14])
        if kind != "DontCare" and ry > math.pi / 2:
            t[14] = repr(ry - 2 * math.pi)
        t.append("100")
    if name == "nuscenes":
        t.append("0.0000")
    if name == "dair-v2x":
        t[9], t[10] = t[10], t[9]
    return " ".join(t)


def main(src, out):
    ids = sorted(f[:-4] for f in os.listdir(os.path.join(src, "label_2")) if f.endswith(".txt"))
    for name in NAMES:
        label_dir, calib_dir, ground = LAYOUT[name]
        root = os.path.join(out, name)
        for d in (label_dir, calib_dir) + ((ground,) if ground else ()):
            os.makedirs(os.path.join(root, d), exist_ok=True)
        for fid in ids:
            with open(os.path.join(src, "label_2", fid + ".txt")) as f:
                lines = [convert(name, l.split()) for l in f if l.strip()]
            with open(os.path.join(root, label_dir, fid + ".txt"), "w") as f:
                f.write("".join(l + "\n" for l in lines if l))
            with open(os.path.join(src, "calib", fid + ".txt")) as f:
                calib = f.read()
            if name in ("waymo", "kitti360", "rope3d"):
                calib = "".join(l + "\n" for l in calib.splitlines() if l.startswith("P2:"))
            with open(os.path.join(root, calib_dir, fid + ".txt"), "w") as f:
                f.write(calib)
            if ground:
                with open(os.path.join(root, ground, fid + ".txt"), "w") as f:
                    f.write("0 -1 0 1.65\n")
        print(name, len(ids), "frames ->", root)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

#!/usr/bin/env python3
"""Writes a one-frame KITTI folder whose label file holds N random Car
lines, to time `kitti-prep show` on crowded frames (docs/benchmarks.md).

usage: benches/show_crowded.py OUT_ROOT N [SEED]
then:  kitti-prep show OUT_ROOT 000000 --image-size 1242x375 --out DIR

The calibration is frame 000000's of the bundled fixtures; the boxes are
uniform over the image and the 3D boxes over 5-70 m, so nearly every label
collides with others, the worst case for label placement.
"""
import os
import random
import shutil
import sys


def main() -> None:
    root, n = sys.argv[1], int(sys.argv[2])
    rng = random.Random(int(sys.argv[3]) if len(sys.argv) > 3 else 1)
    here = os.path.dirname(os.path.abspath(__file__))
    fixture = os.path.join(here, "..", "fixtures", "kitti", "training", "calib", "000000.txt")
    for sub in ("label_2", "calib"):
        os.makedirs(os.path.join(root, "training", sub), exist_ok=True)
    shutil.copy(fixture, os.path.join(root, "training", "calib", "000000.txt"))
    lines = []
    for _ in range(n):
        x1, y1 = rng.uniform(0, 1200), rng.uniform(100, 330)
        x2, y2 = min(x1 + rng.uniform(10, 200), 1241), min(y1 + rng.uniform(10, 120), 374)
        lines.append(
            "Car %.2f %d %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f"
            % (
                rng.uniform(0, 0.5), rng.randrange(3), rng.uniform(-3, 3),
                x1, y1, x2, y2,
                rng.uniform(1.3, 1.8), rng.uniform(1.5, 2.0), rng.uniform(3.2, 4.8),
                rng.uniform(-20, 20), rng.uniform(1.0, 2.5), rng.uniform(5, 70),
                rng.uniform(-3.1, 3.1),
            )
        )
    with open(os.path.join(root, "training", "label_2", "000000.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

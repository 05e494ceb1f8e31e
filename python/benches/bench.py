"""Timings of docs/benchmarks.md: ``ds[i]`` with and without images, and
``evaluate`` on val against the CLI.

    python python/benches/bench.py ../shared/kitti path/to/kitti-prep

One process, the machine as it is (say its load when you quote a number).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import kitti_prep

REPO = Path(__file__).resolve().parents[2]


def per_item(ds, rounds):
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        for i in range(len(ds)):
            ds[i]
        times.append((time.perf_counter() - t) / len(ds))
    return min(times), statistics.median(times)


def main():
    shared, cli = Path(sys.argv[1]), sys.argv[2]
    print(f"load average {os.getloadavg()[0]:.1f}")
    sizes = shared / "image_sizes_derived.tsv"
    ds = kitti_prep.Dataset(shared, "train", load_images=False, image_sizes=sizes)
    best, med = per_item(ds, 3)
    print(f"ds[i] without image, shared train ({len(ds)} frames): "
          f"best {best * 1e3:.3f} ms, median {med * 1e3:.3f} ms per item")
    for augment in (False, True):
        fx = kitti_prep.Dataset(REPO / "fixtures" / "kitti", "trainval", augment=augment)
        best, med = per_item(fx, 20)
        print(f"ds[i] with image (decode, warp to 1280x384, normalise), augment={augment}, "
              f"6 fixture frames: best {best * 1e3:.2f} ms, median {med * 1e3:.2f} ms per item")
    # The decoded-image cache of the same frames (kitti-prep cache-images).
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "trainval.kpimg"
        subprocess.run([cli, "cache-images", REPO / "fixtures" / "kitti", "--split", "trainval",
                        "--out", cache], check=True, capture_output=True)
        per_frame = cache.stat().st_size / 6
        for augment in (False, True):
            fx = kitti_prep.Dataset(REPO / "fixtures" / "kitti", "trainval", augment=augment,
                                    image_cache=cache)
            best, med = per_item(fx, 20)
            print(f"ds[i] with image from the cache (warp to 1280x384, normalise), augment={augment}, "
                  f"6 fixture frames: best {best * 1e3:.2f} ms, median {med * 1e3:.2f} ms per item; "
                  f"cache {per_frame / 1e6:.2f} MB a frame")
    fx = kitti_prep.Dataset(REPO / "fixtures" / "kitti", "trainval", load_images=False)
    best, med = per_item(fx, 10)
    print(f"ds[i] without image, same 6 frames: best {best * 1e3:.3f} ms, median {med * 1e3:.3f} ms")

    gt, pred = shared / "training" / "label_2", shared / "predictions" / "pointgnn_car_val"
    py, sh = [], []
    for _ in range(5):
        t = time.perf_counter()
        kitti_prep.evaluate(gt, pred, split="val")
        py.append(time.perf_counter() - t)
        t = time.perf_counter()
        subprocess.run([cli, "eval", "--gt", gt, "--pred", pred, "--split", "val", "--format", "json"],
                       check=True, capture_output=True)
        sh.append(time.perf_counter() - t)
    print(f"evaluate(val, 3 classes): best {min(py):.3f} s, median {statistics.median(py):.3f} s; "
          f"CLI eval --format json: best {min(sh):.3f} s, median {statistics.median(sh):.3f} s")


if __name__ == "__main__":
    main()

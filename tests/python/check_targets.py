#!/usr/bin/env python3
"""Loads what `kitti-prep targets` wrote with real numpy and checks dtypes,
shapes and values against the manifest and the object table Rust wrote, and
against values recomputed here with numpy.

usage: check_targets.py SPLIT_DIR   (exit 0 when every check passes)
"""
import csv
import json
import math
import os
import sys
import time

import numpy as np


def main(split_dir):
    manifest = json.load(open(os.path.join(split_dir, "manifest.json")))
    n = len(manifest["frames"])
    w_out, h_out = manifest["output_size"]
    arrays = {}
    for rec in manifest["arrays"]:
        a = np.load(os.path.join(split_dir, rec["file"]), mmap_mode="r")
        assert a.dtype == np.dtype(rec["dtype"]), (rec["name"], a.dtype, rec["dtype"])
        assert list(a.shape) == rec["shape"], (rec["name"], a.shape, rec["shape"])
        assert a.shape[0] == n
        arrays[rec["name"]] = a
    c = len(manifest["classes"])
    m = manifest["options"]["max_objects"]
    assert arrays["heatmap"].shape == (n, c, h_out, w_out)
    assert arrays["indices"].shape == (n, m) and arrays["indices"].dtype == np.int64
    assert arrays["mask"].dtype == np.uint8 and arrays["offset_2d"].shape == (n, m, 2)

    # Reading one frame through the memory map is fast.
    t0 = time.perf_counter()
    frame = np.array(arrays["heatmap"][n // 2])
    elapsed_ms = (time.perf_counter() - t0) * 1e3
    assert frame.shape == (c, h_out, w_out)

    rows = list(csv.DictReader(open(os.path.join(split_dir, "objects.csv"))))
    kept = [r for r in rows if int(r["slot"]) >= 0]
    assert sum(int(v) for v in arrays["num_objects"]) == len(kept)
    assert int(arrays["mask"].sum()) == len(kept)
    for r in kept:
        f, s = int(r["frame_index"]), int(r["slot"])
        assert manifest["frames"][f] == r["frame"]
        col, row = int(r["cell_col"]), int(r["cell_row"])
        cls = int(r["class_id"])
        # The index is row * W + col, and the heatmap peaks at 1 there.
        assert arrays["indices"][f, s] == row * w_out + col
        assert arrays["heatmap"][f, cls, row, col] == 1.0
        assert arrays["cls_ids"][f, s] == cls
        for name, cols in [("offset_3d", ["offset_3d_x", "offset_3d_y"]), ("size_2d", ["size_2d_w", "size_2d_h"])]:
            np.testing.assert_allclose(arrays[name][f, s], [float(r[k]) for k in cols], atol=1e-5)
        assert abs(arrays["depth"][f, s] - float(r["z"])) < 1e-5
        assert abs(arrays["depth_eq1"][f, s] - float(r["depth_eq1"])) < 1e-4
        # Recompute dz_max and the heading bin from the label with numpy.
        l, w, ry, alpha = float(r["l"]), float(r["w"]), float(r["rotation_y"]), float(r["alpha"])
        assert abs(arrays["dz_max"][f, s] - (l * abs(math.sin(ry)) + w * abs(math.cos(ry))) / 2) < 1e-5
        shifted = (np.mod(alpha, 2 * np.pi) + np.pi / 12) % (2 * np.pi)
        assert arrays["heading_bin"][f, s] == int(shifted // (np.pi / 6))
        # The 3D size residual plus the mean is the label's size.
        np.testing.assert_allclose(arrays["size_3d"][f, s], [float(r["h"]), w, l], atol=1e-5)
    # Slots past num_objects are zero.
    for f in range(n):
        k = int(arrays["num_objects"][f])
        assert not arrays["mask"][f, k:].any()
        assert not arrays["indices"][f, k:].any()
    # The Gaussian of a kept object: its neighbours follow exp(-d^2 / 2 sigma^2).
    for r in kept[:20]:
        f, cls, col, row, rad = int(r["frame_index"]), int(r["class_id"]), int(r["cell_col"]), int(r["cell_row"]), int(r["radius"])
        if rad >= 1 and 0 < col < w_out - 1:
            sigma = (2 * rad + 1) / 6
            expected = math.exp(-1 / (2 * sigma * sigma))
            assert arrays["heatmap"][f, cls, row, col + 1] >= expected - 1e-6
    if "depth_map" in arrays:
        mm = arrays["map_mask"]
        assert set(np.unique(mm)) <= {0, 1}
        assert (arrays["depth_map"][mm == 0] == 0).all()
        assert (arrays["object_map"][mm == 0] == 0).all()
        assert (arrays["object_map"][mm == 1] >= 1).all()
        # The z channel of the back-projected points is the depth map.
        np.testing.assert_allclose(arrays["xyz_map"][:, 2][mm == 1], arrays["depth_map"][mm == 1], rtol=1e-5)
    print(f"ok: {n} frames, {len(kept)} objects, {len(arrays)} arrays; one heatmap frame read in {elapsed_ms:.3f} ms")


if __name__ == "__main__":
    main(sys.argv[1])

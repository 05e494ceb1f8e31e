"""read_label, read_calib and projected_boxes against the files and against
``kitti-prep fix-boxes``; bad input raises with the file named."""

from __future__ import annotations

import numpy as np
import pytest

import kitti_prep
from conftest import FIXTURES, run_cli

LABELS = FIXTURES / "training" / "label_2"
CALIBS = FIXTURES / "training" / "calib"


def test_read_label_matches_the_file_token_by_token():
    path = LABELS / "000001.txt"
    d = kitti_prep.read_label(path)
    rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
    assert d["type"] == [r[0] for r in rows]
    num = np.array([[float(t) for t in r[1:15]] for r in rows])
    np.testing.assert_array_equal(d["truncated"], num[:, 0])
    np.testing.assert_array_equal(d["occluded"], num[:, 1].astype(np.int64))
    np.testing.assert_array_equal(d["alpha"], num[:, 2])
    np.testing.assert_array_equal(d["bbox"], num[:, 3:7])
    np.testing.assert_array_equal(d["dimensions"], num[:, 7:10])
    np.testing.assert_array_equal(d["location"], num[:, 10:13])
    np.testing.assert_array_equal(d["rotation_y"], num[:, 13])
    assert np.isnan(d["score"]).all()
    np.testing.assert_array_equal(d["line"], np.arange(1, len(rows) + 1))
    assert d["bbox"].shape == (len(rows), 4) and d["bbox"].dtype == np.float64


def test_read_calib_names_the_matrices():
    c = kitti_prep.read_calib(CALIBS / "000000.txt")
    assert c["P2"].shape == (3, 4) and c["R0_rect"].shape == (3, 3)
    assert c["Tr_velo_to_cam"].shape == (3, 4)
    first = (CALIBS / "000000.txt").read_text().splitlines()[2]
    assert first.startswith("P2:")
    np.testing.assert_array_equal(c["P2"].ravel(), [float(t) for t in first.split()[1:]])


def test_a_missing_file_raises_file_not_found_with_its_name(tmp_path):
    missing = tmp_path / "nope.txt"
    for f in (kitti_prep.read_label, kitti_prep.read_calib):
        with pytest.raises(FileNotFoundError) as e:
            f(missing)
        assert e.value.filename == str(missing)
        assert str(missing) in str(e.value)


def test_a_bad_label_line_names_file_line_and_field(tmp_path):
    path = tmp_path / "000000.txt"
    good = (LABELS / "000000.txt").read_text()
    path.write_text(good + "Car 0.00 0 x 1 2 3 4 1.5 1.6 3.9 1 1.7 20 0\n")
    with pytest.raises(ValueError) as e:
        kitti_prep.read_label(path)
    msg = str(e.value)
    assert f"{path}:2:" in msg and "field alpha" in msg and "'x' is not a number" in msg, msg


def test_validate_errors_raise_with_the_image_size(tmp_path):
    path = tmp_path / "000000.txt"
    path.write_text("Car 1.50 0 0.1 1 2 3 4 1.5 1.6 3.9 1 1.7 20 0.1\n")
    kitti_prep.read_label(path)  # parses: the range check needs image_size
    with pytest.raises(ValueError) as e:
        kitti_prep.read_label(path, image_size=(1242, 375))
    assert f"{path}:1:" in str(e.value) and "field truncated" in str(e.value)


def test_a_calib_without_p2_names_the_file(tmp_path):
    path = tmp_path / "000000.txt"
    path.write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(ValueError) as e:
        kitti_prep.read_calib(path)
    assert str(path) in str(e.value) and "P2" in str(e.value)
    path.write_text("P2: 1 0 0 0 0 1 0 0 0 0 1 nan\n")
    with pytest.raises(ValueError) as e:
        kitti_prep.read_calib(path)
    assert f"{path}:1:" in str(e.value) and "field P2" in str(e.value)


@pytest.mark.parametrize("clip", ["hull", "clamp", "none"])
def test_projected_boxes_equal_fix_boxes(cli, tmp_path, clip):
    out = tmp_path / "fixed"
    run_cli(cli, "fix-boxes", FIXTURES, "--out", out, "--clip", clip, "--quiet")
    for label in sorted(LABELS.glob("*.txt")):
        fid = label.stem
        labels = kitti_prep.read_label(label)
        calib = kitti_prep.read_calib(CALIBS / label.name)
        size = _png_size(FIXTURES / "training" / "image_2" / f"{fid}.png")
        got = kitti_prep.projected_boxes(labels, calib, size, clip=clip)
        want = kitti_prep.read_label(out / label.name)
        np.testing.assert_array_equal(got["boxes"], want["bbox"], err_msg=f"{fid} {clip}")
        dontcare = np.array([t == "DontCare" for t in labels["type"]])
        assert [s == "dontcare" for s in got["status"]] == list(dontcare)
        assert got["fitted"][~dontcare].any()


def _png_size(path):
    head = path.read_bytes()[16:24]
    return int.from_bytes(head[:4], "big"), int.from_bytes(head[4:], "big")


def test_projected_boxes_keeps_invalid_labels_and_checks_shapes():
    labels = kitti_prep.read_label(LABELS / "000000.txt")
    calib = kitti_prep.read_calib(CALIBS / "000000.txt")
    bad = dict(labels, truncated=np.array([7.0]))
    got = kitti_prep.projected_boxes(bad, calib, (1224, 370))
    assert got["status"] == ["kept_invalid_label"]
    np.testing.assert_array_equal(got["boxes"], labels["bbox"])
    with pytest.raises(ValueError, match="dimensions"):
        kitti_prep.projected_boxes(dict(labels, dimensions=np.zeros((1, 2))), calib, (1224, 370))
    with pytest.raises(ValueError, match="clip"):
        kitti_prep.projected_boxes(labels, calib, (1224, 370), clip="round")

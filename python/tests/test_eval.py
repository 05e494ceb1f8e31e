"""evaluate and evaluate_arrays against ``kitti-prep eval --format json``."""

from __future__ import annotations

import numpy as np
import pytest

import kitti_prep
from conftest import FIXTURES, cli_json

OPTIONS = [
    {},
    {"depth_bins": [0, 20, 40, 80], "depth_filter": "both"},
    {"iou": [0.3, 0.7], "recall_points": "exact"},
    {"r11": "variant-11-steps", "difficulty": "height"},
    {"depth_ranges": ["0-15", "0-30"]},
    {"oracle": ["depth", "dims"]},
]


def flags(options):
    out = []
    for k, v in options.items():
        v = ",".join(map(str, v)) if isinstance(v, list) else str(v)
        out += ["--" + k.replace("_", "-"), v]
    return out


@pytest.fixture(scope="module")
def val(shared):
    pred = shared / "predictions" / "pointgnn_car_val"
    if not pred.is_dir():
        pytest.fail(f"{pred} is missing from the shared data")
    return shared / "training" / "label_2", pred


@pytest.mark.parametrize("options", OPTIONS, ids=lambda o: ",".join(o) or "defaults")
def test_evaluate_equals_the_cli_json(cli, val, options):
    gt, pred = val
    want = cli_json(cli, "eval", "--gt", gt, "--pred", pred, "--split", "val", "--classes", "Car",
                    "--format", "json", *flags(options))
    got = kitti_prep.evaluate(gt, pred, split="val", classes="Car", **options)
    assert got == want
    if "depth_bins" in options:
        assert list(got["by_depth"]) == ["0-20", "20-40", "40-80"]
    if "depth_ranges" in options:
        assert list(got["by_range"]) == ["0-15", "0-30"]
    if "oracle" in options:
        assert list(got["oracle"]) == ["depth", "dims"]
        assert got["oracle"]["depth"]["Car"]["3d"]["0.7"]["ap40"] != got["Car"]["3d"]["0.7"]["ap40"]


def test_evaluate_arrays_equals_evaluate(val, tmp_path):
    gt, pred = val
    split = (gt.parent.parent / "ImageSets" / "val.txt").read_text().split()[:400]
    predictions = {}
    for fid in split:
        path = pred / f"{fid}.txt"
        if path.exists():
            predictions[fid] = kitti_prep.read_label(path, results=True)
    ids = tmp_path / "first400.txt"
    ids.write_text("\n".join(split) + "\n")
    want = kitti_prep.evaluate(gt, pred, split=ids, classes="Car")
    got = kitti_prep.evaluate_arrays(gt, predictions, split=ids, classes="Car")
    assert got == want
    assert got["Car"]["3d"]["0.7"]["ap40"][1] > 10


def test_evaluate_arrays_on_the_fixture_labels_as_predictions(tmp_path):
    gt = FIXTURES / "training" / "label_2"
    preds = {}
    for path in sorted(gt.glob("*.txt")):
        d = kitti_prep.read_label(path)
        keep = [i for i, t in enumerate(d["type"]) if t != "DontCare"]
        preds[path.stem] = {
            "type": [d["type"][i] for i in keep],
            "alpha": d["alpha"][keep], "bbox": d["bbox"][keep],
            "dimensions": d["dimensions"][keep], "location": d["location"][keep],
            "rotation_y": d["rotation_y"][keep], "score": d["location"][keep, 2] * 0 + 1,
        }
    got = kitti_prep.evaluate_arrays(gt, preds, recall_points="exact")
    assert got["Car"]["3d"]["0.7"]["ap40"][0] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="frame 000000.*type"):
        kitti_prep.evaluate_arrays(gt, {"000000": dict(preds["000000"], type=["Auto"])})
    with pytest.raises(ValueError, match="frame 000000.*bbox"):
        kitti_prep.evaluate_arrays(gt, {"000000": dict(preds["000000"], bbox=[[1, 2, 3]])})


def test_bad_input_raises_with_the_file_named(tmp_path):
    gt = FIXTURES / "training" / "label_2"
    with pytest.raises(FileNotFoundError) as e:
        kitti_prep.evaluate(gt, tmp_path / "missing")
    assert e.value.filename == str(tmp_path / "missing")
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "000000.txt").write_text("Car 0 0 0 1 2 3 4 1.5 1.6 3.9 1 1.7 20 0\n")
    with pytest.raises(ValueError) as e:
        kitti_prep.evaluate(gt, pred)
    assert f"{pred / '000000.txt'}:1:" in str(e.value) and "score" in str(e.value)
    with pytest.warns(UserWarning, match="left out"):
        kitti_prep.evaluate(gt, pred, on_error="warn")
    with pytest.raises(TypeError, match="unexpected keyword argument 'ious'"):
        kitti_prep.evaluate(gt, pred, ious=[0.5])
    with pytest.raises(ValueError, match="--iou"):
        kitti_prep.evaluate(gt, pred, iou=[1.5])
    with pytest.raises(ValueError, match="Van"):
        kitti_prep.evaluate(gt, pred, classes=["Van"])


def test_out_never_lands_on_an_input(tmp_path):
    gt = FIXTURES / "training" / "label_2"
    before = {p.name: p.read_bytes() for p in gt.iterdir()}
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "000000.txt").write_text("Car 0 0 0 1 2 30 40 1.5 1.6 3.9 1 1.7 20 0 0.9\n")
    for out in (gt, gt / "curves", pred, tmp_path):
        with pytest.raises(ValueError, match="never writes into its inputs"):
            kitti_prep.evaluate(gt, pred, out=out)
    existing = tmp_path / "file.txt"
    existing.write_text("keep")
    with pytest.raises(ValueError, match="is a file, not a folder"):
        kitti_prep.evaluate(gt, pred, out=existing)
    assert existing.read_text() == "keep"
    assert {p.name: p.read_bytes() for p in gt.iterdir()} == before


# One frame's detections that exercise eval's result-line rules: a
# lowercase class (read as Car, as the devkit compares names), a zero-size
# row and a NaN score (errors: the lines are left out), a DontCare line
# (not evaluated; its alpha of -10 switches AOS off).
RULE_ROWS = {
    "000003": [
        "car 0 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62 0.9",
        "Car 0 0 1.55 614.24 181.78 727.31 284.77 0 1.73 4.15 1.00 1.75 13.22 1.62 0.8",
        "Car 0 0 0 100 100 200 200 1.5 1.6 3.9 1 1.7 20 0 nan",
        "DontCare -1 -1 -10 5 229.89 214.12 367.61 -1 -1 -1 -1000 -1000 -1000 -10 0.5",
    ],
    "000004": [
        "Car 0 0 1.96 280.38 185.10 344.90 215.59 1.49 1.76 4.01 -15.71 2.16 38.26 1.57 0.7",
    ],
}


def test_evaluate_arrays_scores_what_the_cli_scores_under_the_line_rules(cli, tmp_path):
    gt = FIXTURES / "training" / "label_2"
    pred = tmp_path / "pred"
    pred.mkdir()
    arrays = {}
    for fid, lines in RULE_ROWS.items():
        (pred / f"{fid}.txt").write_text("\n".join(lines) + "\n")
        rows = [line.split() for line in lines]
        v = np.array([[float(x) for x in r[1:]] for r in rows])
        arrays[fid] = {
            "type": [r[0] for r in rows], "truncated": v[:, 0], "occluded": v[:, 1],
            "alpha": v[:, 2], "bbox": v[:, 3:7], "dimensions": v[:, 7:10],
            "location": v[:, 10:13], "rotation_y": v[:, 13], "score": v[:, 14],
        }
    want = cli_json(cli, "eval", "--gt", gt, "--pred", pred, "--classes", "Car",
                    "--recall-points", "exact", "--format", "json")
    with pytest.warns(UserWarning, match="2 errors"):
        from_files = kitti_prep.evaluate(gt, pred, classes="Car", recall_points="exact",
                                         on_error="warn")
    with pytest.warns(UserWarning, match="2 errors"):
        from_arrays = kitti_prep.evaluate_arrays(gt, arrays, classes="Car", recall_points="exact",
                                                 on_error="warn")
    assert from_files == want and from_arrays == want
    # The one easy car found and nothing else scored (were the zero-size
    # row kept it would be a false positive at 0.8; were "car" not read as
    # Car the car would be missed); two of the three moderate cars.
    assert want["Car"]["2d"]["0.7"]["ap40"] == pytest.approx([100.0, 65.0, 65.0])
    assert want["Car"]["aos"]["0.7"]["ap40"] is None
    with pytest.raises(ValueError) as e:
        kitti_prep.evaluate_arrays(gt, arrays, classes="Car")
    msg = str(e.value)
    assert "predictions of frame 000003:2: error[size]: field h" in msg, msg
    assert "predictions of frame 000003:3:" in msg and "score" in msg, msg

"""dataset= through the package: the profile's fixture roots read as the
CLI reads them."""

from pathlib import Path

import pytest

import kitti_prep

REPO = Path(__file__).resolve().parents[2]
NUSC = REPO / "fixtures/datasets/nuscenes/mini_train"
WAYMO = REPO / "fixtures/datasets/waymo/validation"


def test_a_dataset_under_a_profile_reads_its_classes_and_sizes():
    ds = kitti_prep.Dataset(WAYMO, REPO / "fixtures/datasets/waymo/ImageSets/val.txt",
                            dataset="waymo", load_images=False)
    assert len(ds) == 4
    # The profile's heatmap classes, read from its vocabulary.
    assert ds.classes == ("Pedestrian", "Car", "Cyclist")
    image, targets, info = ds[0]
    assert image is None
    # The PNG's own size, not the profile's default 1920x1280.
    assert tuple(info["img_size"].tolist()) == (1242, 375)
    assert info["frame"] == "000000"
    assert info["num_objects"] >= 1


def test_a_root_under_the_wrong_profile_names_the_right_one(tmp_path):
    split = tmp_path / "all.txt"
    split.write_text("".join(f.stem + "\n" for f in sorted((NUSC / "label_2").iterdir())))
    with pytest.raises(ValueError, match="try --dataset nuscenes"):
        kitti_prep.Dataset(NUSC, split, load_images=False)
    ds = kitti_prep.Dataset(NUSC, split, dataset="nuscenes", load_images=False)
    assert len(ds) == 4


def test_evaluate_under_a_profile_scores_what_the_cli_scores(tmp_path):
    pred = tmp_path / "pred"
    pred.mkdir()
    for f in (NUSC / "label_2").iterdir():
        rows = [" ".join(l.split()[:15]) + " 0.9" for l in f.read_text().splitlines() if l.strip()]
        (pred / f.name).write_text("".join(r + "\n" for r in rows))
    r = kitti_prep.evaluate(NUSC / "label_2", pred, dataset="nuscenes", recall_points="exact")
    assert r["kitti"]["Car"]["2d"]["0.7"]["ap40"] == [100.0, 100.0, 100.0]
    # The profile's distance ranges come with it.
    assert "by_range" in r["kitti"]
    with pytest.raises(ValueError, match="no such profile"):
        kitti_prep.evaluate(NUSC / "label_2", pred, dataset="nuscene")


def test_evaluate_gives_the_nuscenes_metric_beside_kitti(tmp_path):
    pred = tmp_path / "pred"
    pred.mkdir()
    for f in (NUSC / "label_2").iterdir():
        rows = [" ".join(l.split()[:15]) + " 0.9" for l in f.read_text().splitlines() if l.strip()]
        (pred / f.name).write_text("".join(r + "\n" for r in rows))
    # The nuscenes profile's default: both metrics, one key each.
    r = kitti_prep.evaluate(NUSC / "label_2", pred, dataset="nuscenes")
    assert set(r) == {"kitti", "nuscenes"}
    assert r["nuscenes"]["label_aps"]["car"]["2.0"] == pytest.approx(1.0)
    only = kitti_prep.evaluate(NUSC / "label_2", pred, dataset="nuscenes", metric=["nuscenes"])
    assert set(only) == {"nuscenes"}
    assert only["nuscenes"]["nd_score"] == pytest.approx(r["nuscenes"]["nd_score"])
    with pytest.raises(ValueError, match="possible values: kitti, nuscenes, waymo-let, rope3d"):
        kitti_prep.evaluate(NUSC / "label_2", pred, metric=["waymo"])


def test_evaluate_gives_waymos_let_metric_under_the_waymo_profile(tmp_path):
    pred = tmp_path / "pred"
    pred.mkdir()
    for f in (WAYMO / "label").iterdir():
        # The labels' 16th field is lidar points: a score in its place.
        rows = [" ".join(l.split()[:15]) + " 0.9" for l in f.read_text().splitlines() if l.strip()]
        (pred / f.name).write_text("".join(r + "\n" for r in rows))
    r = kitti_prep.evaluate(WAYMO / "label", pred, dataset="waymo")
    assert set(r) == {"kitti", "waymo-let"}
    vehicle = r["waymo-let"]["breakdowns"]["OBJECT_TYPE_TYPE_VEHICLE_LEVEL_2"]
    assert vehicle["let_mapl"] == pytest.approx(1.0, abs=1e-6)
    assert r["waymo-let"]["breakdowns"]["OBJECT_TYPE_TYPE_PEDESTRIAN_LEVEL_2"]["let_map"] == 0.0


def test_evaluate_gives_rope3ds_scores_under_the_rope3d_profile(tmp_path):
    rope = REPO / "fixtures/datasets/rope3d/training"
    # Labels as results (with a score; 2D-only rows, a zero 3D box, are
    # not results): every object paired with itself.
    pred = tmp_path / "pred"
    pred.mkdir()
    for f in (rope / "label_2").iterdir():
        rows = [l.rstrip() + " 0.9" for l in f.read_text().splitlines()
                if l.strip() and any(float(v) != 0.0 for v in l.split()[8:11])]
        (pred / f.name).write_text("".join(r + "\n" for r in rows))
    r = kitti_prep.evaluate(rope / "label_2", pred, dataset="rope3d")
    assert set(r) == {"kitti", "rope3d"}
    car = next(c for c in r["rope3d"]["classes"] if c["class"] == "car")
    assert car["all"]["acs"] == 1.0 and car["all"]["agd4_mean"] == 0.0
    with pytest.raises(FileNotFoundError):
        kitti_prep.evaluate(rope / "label_2", pred, dataset="rope3d",
                            metric=["rope3d"], roi_mask=tmp_path / "absent")


def test_evaluate_arrays_under_rope3d_leaves_out_the_folder_only_metric(tmp_path):
    import numpy as np
    rope = REPO / "fixtures/datasets/rope3d/training"
    demo = "148711_yz2n151d20211124air_420_1637216135_1637217683_60_obstacle"
    split = tmp_path / "demo.txt"
    split.write_text(demo + "\n")
    # The demo frame's second object (a car), as a detection.
    preds = {demo: {
        "type": ["car"], "alpha": np.array([-1.51435750826211]),
        "bbox": np.array([[895.239136, 100.040535, 960.173889, 160.525208]]),
        "dimensions": np.array([[1.428957, 1.79933, 4.26636]]),
        "location": np.array([[-1.32246069157, -11.8048037747, 87.6414740421]]),
        "rotation_y": np.array([-1.52944580235]), "score": np.array([0.9]),
    }}
    # The profile's default is kitti and rope3d; Rope3D's scores read the
    # result files as its toolkit does, so arrays get KITTI's AP only.
    got = kitti_prep.evaluate_arrays(rope / "label_2", preds, split=split, dataset="rope3d")
    assert "Car" in got and "rope3d" not in got
    with pytest.raises(ValueError, match="result folders"):
        kitti_prep.evaluate_arrays(rope / "label_2", preds, split=split, dataset="rope3d",
                                   metric=["rope3d"])

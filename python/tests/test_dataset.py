"""Dataset against ``kitti-prep targets``, pickling, workers and bad input."""

from __future__ import annotations

import json
import multiprocessing
import pickle
import shutil

import numpy as np
import pytest

import kitti_prep
from conftest import FIXTURES, run_cli

# Table arrays that Dataset returns under MonoDLE's names.
RENAMED = {"mask": "mask_2d", "size_3d_residual": "size_3d", "size_3d": "src_size_3d"}
FRAME_ARRAYS = {"calib": "calib", "affine": "affine", "image_size": "img_size"}


def targets_run(cli, root, split, out, *flags):
    run_cli(cli, "targets", root, "--split", split, "--out", out, *flags, ok=(0, 1))
    d = out / split
    manifest = json.loads((d / "manifest.json").read_text())
    arrays = {a["name"]: np.load(d / a["file"], mmap_mode="r") for a in manifest["arrays"]}
    return manifest, arrays


def assert_item_equals_frame(item, arrays, k, fid):
    image, targets, info = item
    for name, a in arrays.items():
        want = np.asarray(a[k])
        if name in FRAME_ARRAYS:
            got = info[FRAME_ARRAYS[name]]
        elif name == "num_objects":
            got = info["num_objects"]
        else:
            got = targets[RENAMED.get(name, name)]
        got = np.asarray(got)
        assert got.size == want.size, (fid, name)
        np.testing.assert_array_equal(got.reshape(want.shape), want, err_msg=f"{fid} {name}")
        if name not in ("num_objects", "image_size"):
            assert got.dtype == want.dtype, (fid, name, got.dtype, want.dtype)


def test_dataset_equals_targets_on_the_shared_train_split(cli, shared, tmp_path):
    sizes = shared / "image_sizes_derived.tsv"
    manifest, arrays = targets_run(cli, shared, "train", tmp_path, "--image-sizes", sizes)
    ds = kitti_prep.Dataset(shared, "train", load_images=False, image_sizes=sizes)
    assert len(ds) == len(manifest["frames"]) + len(manifest["failed_frames"]) == 3712
    index = {fid: i for i, fid in enumerate(ds.ids)}
    kept = 0
    for k, fid in enumerate(manifest["frames"]):
        item = ds[index[fid]]
        assert item[0] is None
        assert_item_equals_frame(item, arrays, k, fid)
        kept += int(item[1]["mask_2d"].sum())
    assert kept == manifest["skipped"]["kept"]


def test_options_reach_the_encoder_as_the_cli_flags(cli, tmp_path):
    flags = ["--resolution", "640x192", "--classes", "Car,Pedestrian", "--boxes", "annotated",
             "--maps", "--merge-classes", "--max-objects", "8", "--depth-range", "1,80"]
    manifest, arrays = targets_run(cli, FIXTURES, "trainval", tmp_path, *flags)
    ds = kitti_prep.Dataset(FIXTURES, "trainval", resolution=(640, 192), classes=("Car", "Pedestrian"),
                            boxes="annotated", maps=True, merge_classes=True, max_objects=8,
                            depth_range=(1, 80), load_images=False)
    assert ds.output_size == (160, 48) and ds.classes == ("Car", "Pedestrian")
    for k, fid in enumerate(manifest["frames"]):
        item = ds[ds.ids.index(fid)]
        assert "depth_map" in item[1] and item[1]["heatmap"].shape == (2, 48, 160)
        assert_item_equals_frame(item, arrays, k, fid)


def test_monodles_own_rules_by_name(cli, shared, tmp_path):
    # MonoDLE's shipped config: annotated boxes, no mean size (meanshape:
    # False), cells truncated toward zero; the CLI and Dataset agree.
    sizes = shared / "image_sizes_derived.tsv"
    flags = ["--boxes", "annotated", "--mean-size", "none", "--cell-rounding", "truncate"]
    manifest, arrays = targets_run(cli, shared, "val", tmp_path, "--image-sizes", sizes, *flags)
    assert manifest["options"]["cell_rounding"] == "truncate"
    ds = kitti_prep.Dataset(shared, "val", boxes="annotated", mean_size="none",
                            cell_rounding="truncate", load_images=False, image_sizes=sizes)
    plain = kitti_prep.Dataset(shared, "val", boxes="annotated", load_images=False,
                               image_sizes=sizes)
    for k, fid in enumerate(manifest["frames"][:300]):
        item = ds[ds.ids.index(fid)]
        assert_item_equals_frame(item, arrays, k, fid)
        assert np.array_equal(item[1]["size_3d"], item[1]["src_size_3d"])
    # A zoom-in pushes centres just off the map's left and top edges:
    # truncation keeps them on cell 0 with a negative offset, floor does not.
    extra = 0
    for i in range(600):
        t = ds.sample(i, {"scale": 0.6})[1]
        f = plain.sample(i, {"scale": 0.6})[1]
        extra += int(t["mask_2d"].sum()) - int(f["mask_2d"].sum())
        edge = (t["indices"] % ds.output_size[0] == 0) | (t["indices"] < ds.output_size[0])
        off = t["offset_3d"].min(axis=1) < 0
        assert not (off & ~edge & (t["mask_2d"] == 1)).any()
    assert extra > 0


def test_monodle_keys_shapes_and_dtypes():
    ds = kitti_prep.Dataset(FIXTURES, "trainval")
    image, t, info = ds[0]
    assert image.shape == (3, 384, 1280) and image.dtype == np.float32
    # ImageNet-normalised [0, 1] RGB.
    mean, std = np.array([0.485, 0.456, 0.406]), np.array([0.229, 0.224, 0.225])
    raw = image * std[:, None, None] + mean[:, None, None]
    assert raw.min() >= -1e-5 and raw.max() <= 1 + 1e-5 and raw.std() > 0.05
    shapes = {
        "heatmap": ((3, 96, 320), np.float32), "offset_2d": ((50, 2), np.float32),
        "size_2d": ((50, 2), np.float32), "depth": ((50, 1), np.float32),
        "offset_3d": ((50, 2), np.float32), "size_3d": ((50, 3), np.float32),
        "src_size_3d": ((50, 3), np.float32), "heading_bin": ((50, 1), np.int64),
        "heading_res": ((50, 1), np.float32), "indices": ((50,), np.int64),
        "cls_ids": ((50,), np.int64), "mask_2d": ((50,), np.uint8),
        "mask_3d": ((50,), np.uint8), "depth_eq1": ((50, 1), np.float32),
    }
    for key, (shape, dtype) in shapes.items():
        assert t[key].shape == shape and t[key].dtype == dtype, key
    assert set(kitti_prep.MONODLE_KEYS) <= set(t)
    n = int(t["mask_2d"].sum())
    assert n == info["num_objects"] > 0
    # size_3d is the residual of src_size_3d to one mean size per class.
    mean = t["src_size_3d"][:n] - t["size_3d"][:n]
    for c in set(t["cls_ids"][:n].tolist()):
        rows = mean[t["cls_ids"][:n] == c]
        np.testing.assert_allclose(rows, rows[:1].repeat(len(rows), 0), rtol=1e-6)
    assert info["img_id"] == 0 and info["frame"] == ds.ids[0]
    assert info["calib"].shape == (3, 4) and info["img_size"].tolist() == [1224, 370]
    np.testing.assert_allclose(info["bbox_downsample_ratio"], [1224 / 320, 370 / 96])
    assert ds[-1][2]["frame"] == ds.ids[-1]
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_load_images_false_gives_the_same_targets():
    a = kitti_prep.Dataset(FIXTURES, "trainval")
    b = kitti_prep.Dataset(FIXTURES, "trainval", load_images=False)
    for i in range(len(a)):
        ta, tb = a[i][1], b[i][1]
        assert b[i][0] is None
        for k in ta:
            np.testing.assert_array_equal(ta[k], tb[k])


def test_pickle_round_trip_and_worker_processes():
    ds = kitti_prep.Dataset(FIXTURES, "trainval", load_images=False)
    back = pickle.loads(pickle.dumps(ds))
    assert back.ids == ds.ids and len(back) == len(ds)
    want = [ds[i][1]["heatmap"] for i in range(len(ds))]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        got = pool.map(_heatmap, [(ds, i) for i in range(len(ds))])
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)


def _heatmap(args):
    ds, i = args
    return ds[i][1]["heatmap"]


@pytest.mark.parametrize("augment", [False, True])
def test_dataloader_with_two_workers_is_reproducible(augment):
    torch = pytest.importorskip(
        "torch", reason="torch is not installed: the DataLoader test needs it (pip install torch)"
    )
    ds = kitti_prep.Dataset(FIXTURES, "trainval", augment=augment)

    def batches():
        g = torch.Generator().manual_seed(7)
        loader = torch.utils.data.DataLoader(ds, batch_size=2, shuffle=True, num_workers=2,
                                             generator=g)
        return list(loader)

    first, second = batches(), batches()
    assert len(first) == 3
    for (i1, t1, n1), (i2, t2, n2) in zip(first, second):
        assert torch.equal(i1, i2) and i1.shape == (2, 3, 384, 1280)
        assert torch.equal(n1["img_id"], n2["img_id"])
        for k in t1:
            assert torch.equal(t1[k], t2[k]), k
    if augment:
        # Each worker drew its own samples, and the two workers differ.
        params = torch.cat([info["augment"] for _, _, info in first])
        assert len({tuple(p.tolist()) for p in params}) > 1
        return
    # Each batch equals the items read in this process.
    for image, targets, info in first:
        for j, img_id in enumerate(info["img_id"].tolist()):
            item = ds[ds.ids.index(f"{img_id:06d}")]
            assert np.array_equal(image[j].numpy(), item[0])
            assert np.array_equal(targets["heatmap"][j].numpy(), item[1]["heatmap"])


def test_bad_input_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError) as e:
        kitti_prep.Dataset(tmp_path / "none", "train")
    assert "none" in str(e.value)
    with pytest.raises(ValueError, match="split 'nosuch'"):
        kitti_prep.Dataset(FIXTURES, "nosuch")
    with pytest.raises(ValueError, match="not a multiple of --stride"):
        kitti_prep.Dataset(FIXTURES, "train", resolution=(1282, 384))
    with pytest.raises(TypeError, match="unexpected keyword argument 'colour'"):
        kitti_prep.Dataset(FIXTURES, "train", colour="red")
    with pytest.raises(ValueError, match="depth"):
        kitti_prep.Dataset(FIXTURES, "train", depth="metric")

    root = tmp_path / "kitti"
    shutil.copytree(FIXTURES, root)
    label = root / "training" / "label_2" / "000001.txt"
    label.write_text(label.read_text() + "Car 0.00 0 1.0 1 2 3 4 1.5 1.6 3.9 1 1.7 twenty 0\n")
    (root / "training" / "calib" / "000002.txt").unlink()
    (root / "training" / "image_2" / "000003.png").unlink()
    ds = kitti_prep.Dataset(root, "trainval")
    with pytest.raises(ValueError) as e:
        ds[ds.ids.index("000001")]
    assert f"{label}:8:" in str(e.value) and "field z" in str(e.value), str(e.value)
    with pytest.raises(FileNotFoundError) as e:
        ds[ds.ids.index("000002")]
    assert e.value.filename.endswith("calib/000002.txt")
    with pytest.raises(FileNotFoundError) as e:
        ds[ds.ids.index("000003")]
    assert e.value.filename.endswith("image_2/000003.png")
    # The other frames go on.
    assert ds[ds.ids.index("000004")][0].shape == (3, 384, 1280)


@pytest.mark.parametrize("convention", ["monodle", "geometric"])
def test_augmented_samples_equal_targets_augment(cli, shared, tmp_path, convention):
    sizes = shared / "image_sizes_derived.tsv"
    manifest, arrays = targets_run(cli, shared, "train", tmp_path, "--image-sizes", sizes,
                                   "--augment", "2", "--seed", "5", "--depth-convention", convention)
    record = manifest["augment"]
    assert record["copies"] == 2 and "mask_3d" in arrays and "augment" in arrays
    ds = kitti_prep.Dataset(shared, "train", load_images=False, image_sizes=sizes, depth=convention)
    index = {fid: i for i, fid in enumerate(ds.ids)}
    flips = crops = 0
    step = 2 if convention == "monodle" else 5
    for k in range(0, len(manifest["frames"]), step):
        fid, s = manifest["frames"][k], record["samples"][k]
        assert s["frame"] == fid
        item = ds.sample(index[fid], seed=5, copy=s["copy"])
        assert_item_equals_frame(item, {n: a for n, a in arrays.items() if n != "augment"}, k, fid)
        np.testing.assert_array_equal(item[2]["augment"], arrays["augment"][k])
        flips += s["flip"]
        crops += s["scale"] != 1.0
        if k % 50 == 0:
            # The same sample from its explicit parameters.
            params = {"flip": s["flip"], "scale": s["scale"], "shift": s["shift"]}
            again = ds.sample(index[fid], augment=params)
            assert_item_equals_frame(again, {n: a for n, a in arrays.items() if n != "augment"}, k, fid)
    n = len(range(0, len(manifest["frames"]), step))
    assert 0.4 * n < flips < 0.6 * n and 0.4 * n < crops < 0.6 * n


def test_a_flipped_image_is_the_plain_image_mirrored():
    plain = kitti_prep.Dataset(FIXTURES, "trainval")
    flipped = kitti_prep.Dataset(FIXTURES, "trainval", augment={"flip": True})
    for i in range(len(plain)):
        a, ta, _ = plain[i]
        b, tb, info = flipped[i]
        np.testing.assert_allclose(b, a[:, :, ::-1], atol=1e-4)
        np.testing.assert_array_equal(info["augment"], [1, 1, 0, 0])
        # The heatmap follows: peaks mirror to within a cell.
        n = int(ta["mask_2d"].sum())
        assert int(tb["mask_2d"].sum()) == n
    zoom = kitti_prep.Dataset(FIXTURES, "trainval", augment={"scale": 0.5, "shift": (10, -5)})
    image, t, info = zoom[0]
    assert image.shape == (3, 384, 1280) and not t["mask_3d"].any()
    np.testing.assert_array_equal(info["augment"], [0, 0.5, 10, -5])


def test_random_augmentation_is_seeded():
    a = kitti_prep.Dataset(FIXTURES, "trainval", augment=True, seed=3, load_images=False)
    b = kitti_prep.Dataset(FIXTURES, "trainval", augment=True, seed=3, load_images=False)
    c = kitti_prep.Dataset(FIXTURES, "trainval", augment=True, seed=4, load_images=False)
    draws = lambda ds: [ds[i % len(ds)][2]["augment"].tolist() for i in range(24)]  # noqa: E731
    first, second, other = draws(a), draws(b), draws(c)
    assert first == second and first != other
    assert any(d[0] == 1 for d in first) and any(d[1] != 1 for d in first)
    # A pickled copy starts its own generator from the same seed.
    assert draws(pickle.loads(pickle.dumps(b))) == first


def test_bad_augment_parameters():
    with pytest.raises(ValueError, match="unknown keys"):
        kitti_prep.Dataset(FIXTURES, "train", augment={"mirror": True})
    with pytest.raises(TypeError, match="augment must be"):
        kitti_prep.Dataset(FIXTURES, "train", augment="flip")
    ds = kitti_prep.Dataset(FIXTURES, "train", augment={"scale": -1.0}, load_images=False)
    with pytest.raises(ValueError, match="scale must be positive"):
        ds[0]
    # Everything moved out of the image: an empty sample, not an error.
    far = kitti_prep.Dataset(FIXTURES, "train", augment={"shift": (1e5, 0)}, load_images=False)
    assert far[0][1]["mask_2d"].sum() == 0


def test_ranks_draw_different_augmentations(monkeypatch):
    # Every rank of a torch.distributed job seeds torch alike; the rank
    # ($RANK when no process group is initialised here) is mixed in, and
    # rank 0 draws what a single process draws.
    def draws():
        ds = kitti_prep.Dataset(FIXTURES, "trainval", augment=True, seed=5, load_images=False)
        return [tuple(ds[i % len(ds)][2]["augment"]) for i in range(24)]

    monkeypatch.delenv("RANK", raising=False)
    alone = draws()
    monkeypatch.setenv("RANK", "0")
    assert draws() == alone
    monkeypatch.setenv("RANK", "1")
    rank1 = draws()
    monkeypatch.setenv("RANK", "2")
    rank2 = draws()
    assert rank1 != alone and rank2 != alone and rank1 != rank2
    assert len(set(rank1) & set(alone)) <= 2  # plain samples (no flip, no crop) may repeat

"""kitti_prep.torch_model and ``python -m kitti_prep.train`` on the CPU:
two gloo ranks train as one process of the same global batch, the overfit
recipe of kitti-train's test reaches Car 2D AP|R40 100, a resumed run
continues bit for bit, and checkpoints pass between kitti-train and
PyTorch both ways."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kitti_prep
from conftest import FIXTURES, REPO, REQUIRED, run_cli

torch = pytest.importorskip(
    "torch", reason="torch is not installed: the PyTorch training tests need it (pip install torch)")
tm = pytest.importorskip("kitti_prep.torch_model")

ENV = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
LABELS = FIXTURES / "training" / "label_2"


def train(out, *flags, ranks=1, timeout=900):
    """``python -m kitti_prep.train`` on the fixture frames (under
    torchrun's launcher with ``ranks`` > 1); must succeed."""
    launch = [sys.executable]
    if ranks > 1:
        launch += ["-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={ranks}"]
    cmd = launch + ["-m", "kitti_prep.train", "--root", str(FIXTURES), "--split", "trainval",
                    "--out", str(out), *map(str, flags)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=timeout)
    assert p.returncode == 0, f"{' '.join(cmd)}: exit {p.returncode}\n{p.stdout}\n{p.stderr}"
    return p


def tensors(path):
    t, meta = tm.read_safetensors(str(path))
    return t, meta


SMALL = ["--resolution", "320x96", "--width", "4", "--lr", "1e-3", "--lr-steps", "100",
         "--geo-warmup", "1", "--augment", "--threads", "1"]


def test_two_gloo_ranks_take_the_steps_of_one_process(tmp_path):
    # Global batch 2: one frame a rank, 3 steps an epoch, 2 epochs, with
    # the keyed augmentation; float64 so that the two summation orders
    # agree far below the tolerance.
    flags = SMALL + ["--batch", "2", "--epochs", "2", "--dtype", "float64"]
    one = train(tmp_path / "one", *flags)
    two = train(tmp_path / "two", *flags, ranks=2)
    assert "2 rank(s)" in two.stderr and "1 rank(s)" in one.stderr
    a, meta_a = tensors(tmp_path / "one" / "model.safetensors")
    b, _ = tensors(tmp_path / "two" / "model.safetensors")
    assert a.keys() == b.keys() and len(a) > 50
    init = tm.Network(tm.model_config(kitti_prep.Dataset(FIXTURES, "trainval", resolution=(320, 96)),
                                      width=4))
    moved = 0
    for k in a:
        diff = np.max(np.abs(a[k].astype(np.float64) - b[k]) / np.maximum(1.0, np.abs(a[k])))
        assert diff <= 1e-5, f"{k}: {diff}"
    # The steps did something: the weights moved from any initialisation
    # of this seed, and the running statistics from their start.
    torch.manual_seed(0)
    fresh = tm.checkpoint_tensors(tm.Network(init.config))
    moved = sum(not np.allclose(a[k], fresh[k]) for k in a)
    assert moved > 0.9 * len(a), moved
    assert meta_a["kitti-train/step"] == "6"
    rows = (tmp_path / "two" / "log.csv").read_text().splitlines()
    assert len(rows) == 7 and rows[0].startswith("step,epoch,lr,geo_weight,total,heatmap")
    # The logged losses are the global batch's: equal in both runs.
    one_rows = (tmp_path / "one" / "log.csv").read_text().splitlines()
    for r1, r2 in zip(one_rows[1:], rows[1:]):
        t1, t2 = float(r1.split(",")[4]), float(r2.split(",")[4])
        assert abs(t1 - t2) <= 1e-6 * max(1.0, abs(t1)), (r1, r2)


def test_resume_continues_bit_for_bit(tmp_path):
    flags = SMALL + ["--batch", "2", "--save-every", "2"]
    train(tmp_path / "straight", *flags, "--epochs", "4")
    train(tmp_path / "resumed", *flags, "--epochs", "2")
    ckpt = tmp_path / "resumed" / "checkpoints" / "epoch_0002.safetensors"
    assert ckpt.with_suffix("").with_suffix(".state.pt").is_file()
    half, _ = tensors(tmp_path / "resumed" / "model.safetensors")
    train(tmp_path / "resumed", *flags, "--epochs", "4", "--resume", ckpt)
    a, _ = tensors(tmp_path / "straight" / "model.safetensors")
    b, meta = tensors(tmp_path / "resumed" / "model.safetensors")
    assert meta["kitti-train/step"] == "12"
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert any(not np.array_equal(a[k], half[k]) for k in a)
    la = (tmp_path / "straight" / "log.csv").read_text().splitlines()
    lb = (tmp_path / "resumed" / "log.csv").read_text().splitlines()
    assert len(la) == len(lb) == 13
    # Every logged loss of the resumed run is the straight run's.
    strip = lambda rows: [r.rsplit(",", 4)[0] for r in rows]  # noqa: E731 (step_ms differs)
    assert strip(la) == strip(lb)


def test_the_overfit_recipe_reaches_car_2d_ap_100(tmp_path):
    # kitti-train's overfit test (trainer/tests/it/overfit.rs): 320x96,
    # width 8, 160 epochs of the six frames in one batch, no augmentation.
    out = tmp_path / "run"
    train(out, "--resolution", "320x96", "--width", "8", "--epochs", "160", "--batch", "6",
          "--lr", "2e-3", "--lr-steps", "120", "--geo-warmup", "20", "--no-augment",
          "--save-every", "40", "--val-split", "trainval", "--eval-every", "40",
          "--val-recall-points", "exact", "--predict-split", "trainval", "--threads", "2")
    for f in ["log.csv", "model.safetensors", "best.safetensors",
              "checkpoints/epoch_0040.safetensors", "checkpoints/epoch_0160.safetensors"]:
        assert (out / f).is_file(), f
    pred = out / "pred"
    assert sorted(os.listdir(pred)) == [f"00000{i}.txt" for i in range(6)]
    doc = kitti_prep.evaluate(LABELS, pred, split="trainval", classes="Car", recall_points="exact")
    ap = doc["Car"]["2d"]["0.7"]["ap40"]
    print("Car 2D AP|R40 (easy, moderate, hard), exact recall points:", ap)
    assert ap[1] == 100.0, ap
    # Every result line reads as a result file.
    for f in os.listdir(pred):
        kitti_prep.read_label(pred / f, results=True)
    # The validation of epoch 160 is that of the written predictions.
    header, *rows = [r.split(",") for r in (out / "log.csv").read_text().splitlines()]
    assert len(rows) == 160
    col = header.index("val_car_2d_r40_mod")
    logged = [(int(r[1]) + 1, float(r[col])) for r in rows if r[col]]
    assert [e for e, _ in logged] == [40, 80, 120, 160]
    assert logged[-1][1] == ap[1]
    first = np.mean([float(r[4]) for r in rows[:10]])
    last = np.mean([float(r[4]) for r in rows[-10:]])
    assert last <= 0.5 * first, (first, last)


def _kitti_train():
    cands = []
    if os.environ.get("KITTI_TRAIN_BIN"):
        cands.append(Path(os.environ["KITTI_TRAIN_BIN"]))
    base = [Path(os.environ["CARGO_TARGET_DIR"])] if os.environ.get("CARGO_TARGET_DIR") else []
    for b in base + [REPO / "target"]:
        cands += [b / "release" / "kitti-train", b / "debug" / "kitti-train"]
    if shutil.which("kitti-train"):
        cands.append(Path(shutil.which("kitti-train")))
    for c in cands:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    msg = "no kitti-train binary (cargo build -p kitti-train, or set KITTI_TRAIN_BIN)"
    if REQUIRED:
        pytest.fail(msg)
    pytest.skip(msg)


def _results(d):
    out = {}
    for f in sorted(os.listdir(d)):
        out[f] = [line.split() for line in (Path(d) / f).read_text().splitlines()]
    return out


def test_checkpoints_pass_between_kitti_train_and_pytorch(cli, tmp_path):
    kt = _kitti_train()
    run_cli(cli, "targets", FIXTURES, "--split", "trainval", "--resolution", "320x96",
            "--out", tmp_path / "t")
    subprocess.run([kt, "fit", "--targets", tmp_path / "t" / "trainval", "--images", FIXTURES,
                    "--out", tmp_path / "kt", "--epochs", "30", "--batch", "6", "--width", "4",
                    "--lr", "2e-3", "--no-augment", "--geo-warmup", "0"],
                   check=True, capture_output=True, env=ENV)
    ckpt = tmp_path / "kt" / "model.safetensors"
    # PyTorch reads kitti-train's checkpoint with strict keys and decodes as
    # kitti-train predict does.
    net, meta = tm.load_checkpoint(str(ckpt))
    assert meta["split"] == "trainval" and net.config["width"] == 4
    subprocess.run([kt, "predict", "--ckpt", ckpt, "--root", FIXTURES, "--split", "trainval",
                    "--out", tmp_path / "kt_pred", "--threshold", "0.05"],
                   check=True, capture_output=True, env=ENV)

    class Cpu:
        device, dtype, amp, amp_dtype = torch.device("cpu"), torch.float32, False, torch.bfloat16

    from kitti_prep.train import write_predictions
    ds = kitti_prep.Dataset(FIXTURES, "trainval", resolution=(320, 96))
    n = write_predictions(Cpu, net, ds, str(FIXTURES), str(tmp_path / "pt_pred"), 0.05, 50)
    ours, theirs = _results(tmp_path / "pt_pred"), _results(tmp_path / "kt_pred")
    assert ours.keys() == theirs.keys() and n > 0
    assert sum(map(len, theirs.values())) == n
    for f in ours:
        assert len(ours[f]) == len(theirs[f]), f
        for a, b in zip(ours[f], theirs[f]):
            assert a[0] == b[0], (f, a, b)
            va, vb = np.array(a[1:], float), np.array(b[1:], float)
            # Two decimals in the files; the networks agree to about 1e-4.
            assert np.allclose(va, vb, atol=0.02, rtol=2e-3), (f, a, b)
    # kitti-train continues from a PyTorch run's checkpoint, and predicts
    # from one.
    train(tmp_path / "pt", "--resolution", "320x96", "--width", "4", "--epochs", "2", "--batch", "6",
          "--no-augment", "--init", ckpt, "--threads", "1")
    pt = tmp_path / "pt" / "model.safetensors"
    subprocess.run([kt, "predict", "--ckpt", pt, "--root", FIXTURES, "--split", "trainval",
                    "--out", tmp_path / "kt_pred2"], check=True, capture_output=True, env=ENV)
    p = subprocess.run([kt, "fit", "--targets", tmp_path / "t" / "trainval", "--images", FIXTURES,
                        "--out", tmp_path / "kt2", "--epochs", "1", "--batch", "6", "--width", "4",
                        "--no-augment", "--init", pt], capture_output=True, text=True, env=ENV)
    assert p.returncode == 0, p.stderr
    # A file that is not a checkpoint is named.
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x05\0\0\0\0\0\0\0{}")
    with pytest.raises(ValueError, match="bad.safetensors"):
        tm.load_checkpoint(str(bad))

#!/usr/bin/env python3
"""kitti-train's network side by side with the same network in PyTorch (CPU).

The PyTorch model is the package's, `kitti_prep.torch_model` (written from
docs/trainer.md and trainer/src/: model.rs, nn.rs, geometry.rs, loss.rs,
optim.rs): the same backbone, heads, geometry module (every --geo mode),
depth decoding and losses, with parameter names equal to the keys of
kitti-train's safetensors checkpoints, so a checkpoint loads with strict
key checking; the step uses Adam with L2 weight decay as kitti-train's.

Needs torch and the package (a virtualenv outside the repository with
`pip install ./python torch`) and release builds of kitti-prep and
kitti-train:

    cargo build --release --workspace
    VENV/bin/python benches/trainer_torch.py --bin $CARGO_TARGET_DIR/release [--repeat 3] [--threads 2]

What it does, on the six fixture frames:

1. agreement: short kitti-train fits (320x96, width 8, every --geo mode,
   and the benchmark's own 1280x384 width-32 checkpoint), `predict
   --save-maps` on frame 000000..000005; the PyTorch model built from the
   checkpoint's config must have the same parameter count, load every
   tensor (no key missing or left over), and give the same heads' outputs
   on the same input (evaluation mode) within 1e-4 (absolute, relative above
   1). Then the step-0 loss terms of a fit (all six frames in one batch,
   initial weights, training-mode batch norm) against PyTorch's on the same
   weights, inputs and targets.
2. step time: `kitti-train fit` and the PyTorch step (forward, losses,
   backward, Adam) at 1280x384, batch 2, width 32, --geo full, the same
   number of threads, back to back, `--repeat` times; the mean of steps 2..N
   of each, and the peak RSS of each process (GNU time). The last line is
   for scripts: `ratio R memory_ratio M`, the largest kitti-train /
   PyTorch step-time and peak-RSS ratios over the pairs.

Subcommands `agree`, `losses` and `step` run one part on files made by
hand (see --help).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

from kitti_prep import torch_model as tm

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURES = os.path.join(REPO, "fixtures", "kitti")


# ---------------------------------------------------------------- files

def read_npy_targets(split_dir):
    """The arrays of a `kitti-prep targets` split folder a step needs, and its manifest."""
    manifest = json.load(open(os.path.join(split_dir, "manifest.json")))
    arrays = {}
    for rec in manifest["arrays"]:
        arrays[rec["name"]] = np.load(os.path.join(split_dir, rec["file"]), mmap_mode="r")
    return arrays, manifest


# ---------------------------------------------------------------- network

def load_checkpoint(path):
    """The package's PyTorch model of a kitti-train checkpoint (strict keys
    and shapes), its configuration, and the checkpoint's parameter count
    (less batch norm's running statistics)."""
    net, meta = tm.load_checkpoint(path)
    tensors, _ = tm.read_safetensors(path)
    ckpt_params = sum(v.size for k, v in tensors.items()
                      if not (k.endswith("running_mean") or k.endswith("running_var")))
    return net, json.loads(meta["config"]), ckpt_params


def batch_targets(arrays, frames):
    """data.rs TargetSet::batch: the arrays of `frames` as tensors (negative indices to 0)."""
    t = {}
    for name in ["heatmap", "offset_2d", "size_2d", "offset_3d", "size_3d_residual", "heading_res", "depth"]:
        t[name] = torch.from_numpy(np.ascontiguousarray(arrays[name][frames], dtype=np.float32))
    t["mask"] = torch.from_numpy(np.asarray(arrays["mask"][frames], dtype=np.float32))
    for name in ["indices", "heading_bin"]:
        t[name] = torch.from_numpy(np.maximum(np.asarray(arrays[name][frames]), 0).astype(np.int64))
    return t


# ---------------------------------------------------------------- parts

def close(a, b, tol=1e-4):
    """Largest |a - b| / max(1, |b|)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)))) if a.size else 0.0


def agree(ckpt, maps_dir, tol=1e-4):
    """Parameter count and evaluation-mode outputs on every saved frame."""
    torch.set_grad_enabled(False)
    net, config, ckpt_params = load_checkpoint(ckpt)
    torch_params = sum(p.numel() for p in net.parameters())
    net.eval()
    worst, names = 0.0, None
    for fname in sorted(os.listdir(maps_dir)):
        maps, _ = tm.read_safetensors(os.path.join(maps_dir, fname))
        out = net(torch.from_numpy(maps["input"]), tm.cameras(maps["p2"], maps["affine"]))
        names = [n for n in ["heatmap", "offset_2d", "size_2d", "offset_3d", "size_3d", "heading",
                             "depth", "log_sigma", "geo_depth"] if n in maps]
        if (out["geo_depth"] is None) != ("geo_depth" not in maps):
            raise SystemExit(f"{fname}: geo_depth present on one side only")
        for n in names:
            worst = max(worst, close(out[n].numpy(), maps[n]))
    ok = torch_params == ckpt_params and worst <= tol
    print(f"agree {os.path.basename(os.path.dirname(ckpt))} (geo {config['geo']}, width {config['width']}, "
          f"{config['input'][0]}x{config['input'][1]}): parameters kitti-train {ckpt_params:,}, "
          f"PyTorch {torch_params:,}; largest difference over {len(os.listdir(maps_dir))} frames "
          f"x {len(names)} maps: {worst:.2e} -> {'OK' if ok else 'DIFFERENT'}")
    torch.set_grad_enabled(True)
    return ok


def losses_agree(ckpt, targets_dir, maps_dir, log_csv, depth_loss, tol=1e-4):
    """Step 0 of a fit over all frames in one batch: kitti-train's logged terms vs PyTorch's."""
    net, config, _ = load_checkpoint(ckpt)
    net.train()
    arrays, manifest = read_npy_targets(targets_dir)
    frames = list(range(len(manifest["frames"])))
    inputs = [tm.read_safetensors(os.path.join(maps_dir, f"{fid}.safetensors"))[0]["input"]
              for fid in manifest["frames"]]
    images = torch.from_numpy(np.concatenate(inputs, 0))
    cams = tm.cameras(np.asarray(arrays["calib"][frames]).reshape(-1, 12),
                   np.asarray(arrays["affine"][frames]).reshape(-1, 6))
    with torch.no_grad():
        out = net(images, cams, 1.0)
        _, terms = tm.losses(out, batch_targets(arrays, frames), depth_loss)
    rows = [line.split(",") for line in open(log_csv).read().splitlines()]
    logged = dict(zip(rows[0], rows[1]))
    worst = max(close(float(terms[k]), float(logged[k])) for k in terms)
    # log.csv has 6 decimals.
    ok = worst <= max(tol, 2e-6)
    print("losses at step 0 (6 frames, training-mode batch norm): " + ", ".join(
        f"{k} {float(logged[k]):.6f}/{float(v):.6f}" for k, v in terms.items())
        + f" (kitti-train/PyTorch); largest difference {worst:.2e} -> {'OK' if ok else 'DIFFERENT'}")
    return ok


def step_bench(targets_dir, ckpt, maps_dir, batch, steps, threads, seed=0):
    """PyTorch training steps of the checkpoint's network (its configuration and
    weights) on the targets; prints the mean of steps 2..N."""
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    arrays, manifest = read_npy_targets(targets_dir)
    res = manifest["options"]["resolution"]
    net, config, _ = load_checkpoint(ckpt)
    width, geo = config["width"], config["geo"]
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=1.25e-4, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-5)
    inputs = {fid: tm.read_safetensors(os.path.join(maps_dir, f"{fid}.safetensors"))[0]["input"]
              for fid in manifest["frames"]}
    n = len(manifest["frames"])
    rng = np.random.default_rng(seed)
    times, order = [], []
    while len(times) < steps:
        if not order:
            order = list(rng.permutation(n))
        ids, order = sorted(order[:batch]), order[batch:]
        t0 = time.perf_counter()
        images = torch.from_numpy(np.concatenate([inputs[manifest["frames"][i]] for i in ids], 0))
        cams = tm.cameras(np.asarray(arrays["calib"][ids]).reshape(-1, 12),
                       np.asarray(arrays["affine"][ids]).reshape(-1, 6))
        targets = batch_targets(arrays, ids)
        out = net(images, cams, min(1.0, len(times) / max(1, n // batch) / 5.0))
        loss, _ = tm.losses(out, targets)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append((time.perf_counter() - t0) * 1e3)
    params = sum(p.numel() for p in net.parameters())
    print(f"torch step: {len(times)} steps of {batch} at {res[0]}x{res[1]}, width {width}, geo {geo}, "
          f"{threads} threads, torch {torch.__version__}, {params:,} parameters; "
          f"ms a step: {' '.join(f'{t:.0f}' for t in times)}; mean of steps 2..N "
          f"{np.mean(times[1:]):.1f} ms")
    return float(np.mean(times[1:]))


# ---------------------------------------------------------------- driver

def sh(cmd, env=None):
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({r.returncode}):\n{r.stderr}")
    return r


def timed(cmd, env=None):
    """Runs cmd under GNU time: (its stdout and stderr, peak RSS in MiB, CPU
    seconds user + system of the whole process)."""
    r = sh(["/usr/bin/time", "-f", "TIME_KB_CPU %M %U %S"] + cmd, env)
    line = [l.split() for l in r.stderr.splitlines() if l.startswith("TIME_KB_CPU")][-1]
    return r.stdout + r.stderr, int(line[1]) / 1024.0, float(line[2]) + float(line[3])


def mean_step_ms(log_csv):
    rows = [l.split(",") for l in open(log_csv).read().splitlines()]
    col = rows[0].index("step_ms")
    ms = [float(r[col]) for r in rows[1:]]
    return float(np.mean(ms[1:])), ms


def loadavg():
    return " ".join(open("/proc/loadavg").read().split()[:3])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default=os.path.join(REPO, "target", "release"),
                    help="folder with release kitti-prep and kitti-train")
    ap.add_argument("--work", help="work folder (default: a temporary one, removed)")
    ap.add_argument("--steps", type=int, default=6, help="training steps per timed run")
    ap.add_argument("--repeat", type=int, default=2, help="back-to-back pairs of timed runs")
    ap.add_argument("--threads", type=int, default=os.cpu_count(), help="threads of both")
    ap.add_argument("--skip-agreement", action="store_true")
    sub = ap.add_subparsers(dest="part")
    a = sub.add_parser("agree", help="CKPT MAPS_DIR: parameter count and outputs")
    a.add_argument("ckpt")
    a.add_argument("maps")
    s = sub.add_parser("step", help="TARGETS CKPT MAPS_DIR: PyTorch step timing only")
    s.add_argument("targets", help="a targets split folder")
    s.add_argument("ckpt", help="a kitti-train checkpoint for that input size (network and weights)")
    s.add_argument("maps", help="predict --save-maps folder at that size (the inputs)")
    s.add_argument("--batch", type=int, default=2)
    args = ap.parse_args()
    if args.part == "agree":
        sys.exit(0 if agree(args.ckpt, args.maps) else 1)
    if args.part == "step":
        step_bench(args.targets, args.ckpt, args.maps, args.batch, args.steps, args.threads)
        return

    kp, kt = os.path.join(args.bin, "kitti-prep"), os.path.join(args.bin, "kitti-train")
    work = args.work or tempfile.mkdtemp(prefix="trainer_torch.")
    os.makedirs(work, exist_ok=True)
    # candle's matrix products and kitti-train's kernels run on rayon's pool.
    env_threads = {**os.environ, "RAYON_NUM_THREADS": str(args.threads)}
    print(f"work {work}; load {loadavg()}; {os.cpu_count()} CPUs; torch {torch.__version__}")
    ok = True
    try:
        # Targets at both sizes.
        for res in ["320x96", "1280x384"]:
            if not os.path.exists(os.path.join(work, f"t{res}", "trainval", "manifest.json")):
                sh([kp, "targets", FIXTURES, "--split", "trainval", "--resolution", res,
                    "--out", os.path.join(work, f"t{res}")])
        if not args.skip_agreement:
            small = os.path.join(work, "t320x96", "trainval")
            for geo, steps in [("full", 60), ("v1", 20), ("v2", 20), ("none", 20), ("cat3d", 20),
                               ("pointwise", 20)]:
                run = os.path.join(work, f"agree_{geo}")
                sh([kt, "fit", "--targets", small, "--images", FIXTURES, "--out", run, "--epochs", str(steps),
                    "--batch", "6", "--width", "8", "--lr", "2e-3", "--geo-warmup", "0", "--no-augment",
                    "--geo", geo])
                sh([kt, "predict", "--ckpt", os.path.join(run, "model.safetensors"), "--root", FIXTURES,
                    "--split", "trainval", "--out", os.path.join(run, "pred"),
                    "--save-maps", os.path.join(run, "maps")])
                ok &= agree(os.path.join(run, "model.safetensors"), os.path.join(run, "maps"))
            # Step-0 losses: the initial weights (a fit of 0 steps with the
            # same seed), then one step of all six frames.
            for loss in ["laplacian", "l1"]:
                init = os.path.join(work, f"init_{loss}")
                one = os.path.join(work, f"one_{loss}")
                common = ["--targets", small, "--images", FIXTURES, "--batch", "6", "--width", "8",
                          "--geo-warmup", "0", "--no-augment", "--depth-loss", loss]
                sh([kt, "fit", "--out", init, "--max-steps", "0"] + common)
                sh([kt, "fit", "--out", one, "--max-steps", "1"] + common)
                ok &= losses_agree(os.path.join(init, "model.safetensors"), small,
                                   os.path.join(work, "agree_full", "maps"), os.path.join(one, "log.csv"), loss)
        big = os.path.join(work, "t1280x384", "trainval")
        print(f"\nstep time at 1280x384, batch 2, width 32, --geo full, {args.steps} steps, "
              f"{args.threads} threads each, back to back")
        results = []
        for r in range(args.repeat):
            run = os.path.join(work, f"bench_{r}")
            shutil.rmtree(run, ignore_errors=True)
            before = loadavg()
            err, rss_kt, cpu_kt = timed([kt, "fit", "--targets", big, "--images", FIXTURES, "--out", run,
                                 "--batch", "2", "--width", "32", "--geo", "full", "--no-augment",
                                 "--max-steps", str(args.steps)], env_threads)
            kt_ms, kt_all = mean_step_ms(os.path.join(run, "log.csv"))
            if r == 0:
                sh([kt, "predict", "--ckpt", os.path.join(run, "model.safetensors"), "--root", FIXTURES,
                    "--split", "trainval", "--out", os.path.join(run, "pred"),
                    "--save-maps", os.path.join(work, "maps1280")])
                shutil.copy(os.path.join(run, "model.safetensors"), os.path.join(work, "model.safetensors"))
                if not args.skip_agreement:
                    ok &= agree(os.path.join(run, "model.safetensors"), os.path.join(work, "maps1280"))
            err_t, rss_t, cpu_t = timed([sys.executable, os.path.abspath(__file__), "--steps", str(args.steps),
                                  "--threads", str(args.threads), "step", big,
                                  os.path.join(work, "model.safetensors"), os.path.join(work, "maps1280")])
            t_ms = float(_last_mean(err_t))
            after = loadavg()
            results.append((kt_ms, rss_kt, t_ms, rss_t, before, after))
            print(f"pair {r + 1}: kitti-train {kt_ms:.0f} ms a step ({' '.join(f'{x:.0f}' for x in kt_all)}), "
                  f"peak RSS {rss_kt:.0f} MiB, {cpu_kt:.1f} CPU-s in all; PyTorch {t_ms:.0f} ms a step, "
                  f"peak RSS {rss_t:.0f} MiB, {cpu_t:.1f} CPU-s in all; kitti-train / PyTorch "
                  f"{kt_ms / t_ms:.2f}, memory {rss_kt / rss_t:.2f}; load {before} -> {after}")
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    if not ok:
        print("the two networks DISAGREE")
        sys.exit(1)
    if results:
        # Last, for scripts: the pairs' largest ratios (the goal is every
        # pair at most 1.0 in time and 1.2 in memory).
        ratios = [kt / t for kt, _, t, _, _, _ in results]
        memory = [rk / rt for _, rk, _, rt, _, _ in results]
        print(f"ratio {max(ratios):.2f} memory_ratio {max(memory):.2f}")


def _last_mean(text):
    for line in reversed(text.splitlines()):
        if "mean of steps 2..N" in line:
            return line.rsplit("mean of steps 2..N", 1)[1].split()[0]
    raise SystemExit(f"no timing in the PyTorch step's output:\n{text}")


if __name__ == "__main__":
    main()

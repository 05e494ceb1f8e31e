#!/usr/bin/env python3
"""kitti-train's network side by side with the same network in PyTorch (CPU).

The PyTorch model below is written from docs/trainer.md and trainer/src/
(model.rs, nn.rs, geometry.rs, loss.rs, optim.rs): the same backbone, heads,
geometry module (every --geo mode), depth decoding, losses and Adam with L2
weight decay, with parameter names equal to the keys of kitti-train's
safetensors checkpoints, so a checkpoint loads with strict key checking.

Needs torch and numpy (a virtualenv outside the repository; no other
package: safetensors files are read with numpy) and release builds of
kitti-prep and kitti-train:

    cargo build --release --workspace
    VENV/bin/python benches/trainer_torch.py --bin $CARGO_TARGET_DIR/release [--repeat 2]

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
   of each, and the peak RSS of each process (GNU time).

Subcommands `agree`, `losses` and `step` run one part on files made by
hand (see --help).
"""

import argparse
import json
import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

HEADING_BINS = 12
XYZ_SCALE = 10.0
GEO_DEPTH_RANGE = (0.5, 120.0)
MIN_BOX_H = 1.0
MIN_SIZE_3D = 0.05
MIN_DISCRIMINANT = 1e-6
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURES = os.path.join(REPO, "fixtures", "kitti")


# ---------------------------------------------------------------- files

SAFETENSORS_DTYPES = {"F32": np.float32, "F64": np.float64, "I64": np.int64, "U8": np.uint8,
                      "U32": np.uint32, "F16": np.float16}


def read_safetensors(path):
    """(tensors by name as numpy arrays, metadata dict) of a safetensors file."""
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n])
    meta = header.pop("__metadata__", {}) or {}
    base = 8 + n
    tensors = {}
    for name, info in header.items():
        lo, hi = info["data_offsets"]
        arr = np.frombuffer(data[base + lo:base + hi], dtype=SAFETENSORS_DTYPES[info["dtype"]])
        tensors[name] = arr.reshape(info["shape"]).copy()
    return tensors, meta


def read_npy_targets(split_dir):
    """The arrays of a `kitti-prep targets` split folder a step needs, and its manifest."""
    manifest = json.load(open(os.path.join(split_dir, "manifest.json")))
    arrays = {}
    for rec in manifest["arrays"]:
        arrays[rec["name"]] = np.load(os.path.join(split_dir, rec["file"]), mmap_mode="r")
    return arrays, manifest


# ---------------------------------------------------------------- network

class ConvBnRelu(nn.Module):
    def __init__(self, cin, cout, k, stride):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, k // 2, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=1e-5, momentum=0.1)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class Head(nn.Module):
    def __init__(self, cin, mid, cout):
        super().__init__()
        self.conv = nn.Conv2d(cin, mid, 3, 1, 1, bias=True)
        self.out = nn.Conv2d(mid, cout, 1, 1, 0, bias=True)

    def forward(self, x):
        return self.out(F.relu(self.conv(x)))


class Stage(nn.Module):
    def __init__(self, cin, c):
        super().__init__()
        self.down = ConvBnRelu(cin, c, 3, 2)
        self.conv = ConvBnRelu(c, c, 3, 1)

    def forward(self, x):
        return self.conv(self.down(x))


class Up(nn.Module):
    def __init__(self, cin, c):
        super().__init__()
        self.lateral = ConvBnRelu(cin, c, 1, 1)
        self.fuse = ConvBnRelu(c, c, 3, 1)


class Backbone(nn.Module):
    def __init__(self, w):
        super().__init__()
        chans = [w, 2 * w, 4 * w, 8 * w]
        cin = 3
        for i, c in enumerate(chans):
            setattr(self, f"stage{i}", Stage(cin, c))
            cin = c
        self.up3 = Up(chans[3], chans[2])
        self.up2 = Up(chans[2], chans[1])

    def forward(self, x):
        feats = []
        for i in range(4):
            x = getattr(self, f"stage{i}")(x)
            feats.append(x)
        up = x
        for block, skip in [(self.up3, feats[2]), (self.up2, feats[1])]:
            lat = block.lateral(up)
            lat = F.interpolate(lat, size=skip.shape[-2:], mode="nearest")
            up = block.fuse(lat + skip)
        return up


class Heads(nn.Module):
    def __init__(self, f, classes, depth_in):
        super().__init__()
        self.heatmap = Head(f, f, classes)
        self.offset_2d = Head(f, f, 2)
        self.size_2d = Head(f, f, 2)
        self.offset_3d = Head(f, f, 2)
        self.size_3d = Head(f, f, 3)
        self.heading = Head(f, f, 2 * HEADING_BINS)
        self.depth = Head(depth_in, f, 2)


class Geometry(nn.Module):
    def __init__(self, cin, f, k):
        super().__init__()
        for i in range(3):
            setattr(self, f"block{i}", ConvBnRelu(cin if i == 0 else f, f, k, 1))

    def forward(self, x):
        for i in range(3):
            x = getattr(self, f"block{i}")(x)
        return x


def cell_depth(fv, fu, h, big_h, w3, l3, alpha, du, t_centre, formula):
    """geometry.rs cell_depth: Eq. 1 (full), Eq. 3 (v1) or Eq. 2 (v2) per cell."""
    if formula == "v2":
        return fv * big_h / h
    r = torch.sqrt(du * du + fu * fu)
    sin_t, cos_t = du / r, fu / r
    sin_a, cos_a = torch.sin(alpha), torch.cos(alpha)
    sin_ry = sin_a * cos_t + cos_a * sin_t
    cos_ry = cos_a * cos_t - sin_a * sin_t
    dz = (l3 * sin_ry.abs() + w3 * cos_ry.abs()) * 0.5

    def z_of(t):
        k = fv / h
        b = k * (t * dz * 2.0 + big_h)
        if formula == "v1":
            return b
        c = dz * dz - k * big_h * dz
        disc = torch.clamp(b * b + c * 4.0, min=MIN_DISCRIMINANT)
        return (b + torch.sqrt(disc)) * 0.5

    z0 = z_of(t_centre + (h / fv) * 0.5)
    return z_of(t_centre + (big_h / z0) * 0.5)


class Network(nn.Module):
    """model.rs Network, state-dict keys equal to the checkpoint's tensor names."""

    def __init__(self, config):
        super().__init__()
        self.config = config
        w = max(config["width"], 1)
        f = 2 * w
        classes = len(config["classes"])
        self.geo = config["geo"]
        self.stride = config["stride"]
        self.mean_sizes = config["mean_sizes"]
        self.backbone = Backbone(w)
        geo_in, k = {"none": (0, 3), "cat3d": (2 + 2 + 3 + 2 * HEADING_BINS, 3),
                     "pointwise": (classes + 2 + 2 + 2 + 3 + 2 * HEADING_BINS, 1)}.get(self.geo, (3, 3))
        self.heads = Heads(f, classes, 2 * f if geo_in else f)
        if geo_in:
            self.geometry = Geometry(geo_in, f, k)

    def geometry_maps(self, heatmap, size_2d, offset_3d, size_3d, heading, cams):
        b, _, h, w = heatmap.shape
        stride = float(self.stride)
        cls = heatmap.argmax(1, keepdim=True)
        mean = []
        for k in range(3):
            acc = torch.zeros((b, 1, h, w), dtype=heatmap.dtype)
            for c, m in enumerate(self.mean_sizes):
                acc = acc + (cls == c).to(heatmap.dtype) * m[k]
            mean.append(acc)
        big_h = torch.clamp(size_3d[:, 0:1] + mean[0], min=MIN_SIZE_3D)
        w3 = torch.clamp(size_3d[:, 1:2] + mean[1], min=MIN_SIZE_3D)
        l3 = torch.clamp(size_3d[:, 2:3] + mean[2], min=MIN_SIZE_3D)
        box_h = torch.clamp(size_2d[:, 1:2] * stride / cams["s"], min=MIN_BOX_H)
        bins = heading[:, :HEADING_BINS]
        residuals = heading[:, HEADING_BINS:]
        binx = bins.argmax(1, keepdim=True)
        alpha = binx.to(heatmap.dtype) * (math.tau / HEADING_BINS) + residuals.gather(1, binx)
        cols = torch.arange(w, dtype=heatmap.dtype).reshape(1, 1, 1, w)
        rows = torch.arange(h, dtype=heatmap.dtype).reshape(1, 1, h, 1)

        def to_image(cells, t):
            return (cells * stride - t) / cams["s"]

        u3 = to_image(offset_3d[:, 0:1] + cols, cams["tx"])
        v3 = to_image(offset_3d[:, 1:2] + rows, cams["ty"])
        du = u3 - cams["cu"]
        t_centre = (v3 - cams["cv"]) / cams["fv"]
        z = cell_depth(cams["fv"], cams["fu"], box_h, big_h, w3, l3, alpha, du, t_centre, self.geo)
        z = torch.clamp(z - cams["tz"], GEO_DEPTH_RANGE[0], GEO_DEPTH_RANGE[1])
        uc = to_image(cols + 0.5, cams["tx"])
        vc = to_image(rows + 0.5, cams["ty"])
        x = (uc - cams["cu"]) / cams["fu"] * z
        y = (vc - cams["cv"]) / cams["fv"] * z
        return z, torch.cat([x, y, z], 1) / XYZ_SCALE

    def forward(self, images, cams, geo_weight=1.0):
        feats = self.backbone(images)
        hd = self.heads
        out = {name: getattr(hd, name)(feats) for name in
               ["heatmap", "offset_2d", "size_2d", "offset_3d", "size_3d", "heading"]}
        geo_input, out["geo_depth"] = None, None
        if self.geo == "cat3d":
            geo_input = torch.cat([out["size_2d"], out["offset_3d"], out["size_3d"], out["heading"]], 1)
        elif self.geo == "pointwise":
            geo_input = torch.cat([out[n] for n in ["heatmap", "offset_2d", "size_2d", "offset_3d",
                                                    "size_3d", "heading"]], 1)
        elif self.geo != "none":
            out["geo_depth"], geo_input = self.geometry_maps(
                out["heatmap"], out["size_2d"], out["offset_3d"], out["size_3d"], out["heading"], cams)
        depth_in = feats if geo_input is None else torch.cat(
            [feats, self.geometry(geo_input) * geo_weight], 1)
        d = hd.depth(depth_in)
        out["depth"] = 1.0 / torch.sigmoid(d[:, 0:1]) - 1.0
        out["log_sigma"] = d[:, 1:2]
        return out


def cameras(p2, affine):
    """CameraBatch: per image [B, 1, 1, 1] values from P2 ([B, 12]) and the affine ([B, 6])."""
    p2 = torch.as_tensor(np.asarray(p2, dtype=np.float32)).reshape(-1, 12)
    affine = torch.as_tensor(np.asarray(affine, dtype=np.float32)).reshape(-1, 6)
    col = lambda v: v.reshape(-1, 1, 1, 1)
    return {"fu": col(p2[:, 0]), "fv": col(p2[:, 5]), "cu": col(p2[:, 2]), "cv": col(p2[:, 6]),
            "tz": col(p2[:, 11]), "s": col(affine[:, 0]), "tx": col(affine[:, 2]),
            "ty": col(affine[:, 5])}


def load_checkpoint(path):
    """The PyTorch model of a kitti-train checkpoint, every tensor loaded (strict keys)."""
    tensors, meta = read_safetensors(path)
    config = json.loads(meta["kitti-train/config"])
    net = Network(config)
    state = {k: torch.from_numpy(v) for k, v in tensors.items()}
    own = net.state_dict()
    # PyTorch's batch norm also counts its batches; kitti-train does not.
    own_keys = {k for k in own if not k.endswith("num_batches_tracked")}
    missing, extra = own_keys - state.keys(), state.keys() - own_keys
    if missing or extra:
        raise SystemExit(f"{path}: keys differ: missing {sorted(missing)[:5]}, extra {sorted(extra)[:5]}")
    for k in own_keys:
        if tuple(own[k].shape) != tuple(state[k].shape):
            raise SystemExit(f"{path}: {k} has shape {tuple(state[k].shape)}, PyTorch {tuple(own[k].shape)}")
    net.load_state_dict(state, strict=False)
    ckpt_params = sum(v.size for k, v in tensors.items()
                      if not (k.endswith("running_mean") or k.endswith("running_var")))
    return net, config, ckpt_params


# ---------------------------------------------------------------- losses

def focal_loss(logits, gt):
    p = torch.clamp(torch.sigmoid(logits), 1e-4, 1.0 - 1e-4)
    pos = (gt >= 1.0 - 1e-6).to(p.dtype)
    neg = 1.0 - pos
    pos_loss = (torch.log(p) * (1.0 - p) ** 2 * pos).sum()
    neg_loss = (torch.log(1.0 - p) * p ** 2 * (1.0 - gt) ** 4 * neg).sum()
    return -(pos_loss + neg_loss) / max(float(pos.sum()), 1.0)


def gather_slots(pred, indices):
    b, k, h, w = pred.shape
    flat = pred.reshape(b, k, h * w).transpose(1, 2)
    return flat.gather(1, indices.unsqueeze(2).expand(-1, -1, k))


def masked_mean(per, mask):
    if per.dim() == 3:
        k, mask = per.shape[2], mask.unsqueeze(2)
    else:
        k = 1
    n = float(mask.sum())
    return (per * mask).sum() / max(n * k, 1.0)


def l1(pred, target, mask):
    return masked_mean((pred - target).abs(), mask)


def losses(out, t, depth_loss="laplacian"):
    at = lambda p: gather_slots(p, t["indices"])
    terms = {"heatmap": focal_loss(out["heatmap"], t["heatmap"])}
    for name, key in [("offset_2d", "offset_2d"), ("size_2d", "size_2d"), ("offset_3d", "offset_3d"),
                      ("size_3d", "size_3d_residual")]:
        terms[name] = l1(at(out[name]), t[key], t["mask"])
    head = at(out["heading"])
    logits, res = head[..., :HEADING_BINS], head[..., HEADING_BINS:]
    binx = t["heading_bin"].unsqueeze(2)
    ce = masked_mean(-F.log_softmax(logits, -1).gather(2, binx).squeeze(2), t["mask"])
    terms["heading"] = ce + l1(res.gather(2, binx).squeeze(2), t["heading_res"], t["mask"])
    d = at(out["depth"]).squeeze(2)
    if depth_loss == "laplacian":
        ls = at(out["log_sigma"]).squeeze(2)
        per = math.sqrt(2.0) * (d - t["depth"]).abs() * torch.exp(-ls) + ls
        terms["depth"] = masked_mean(per, t["mask"])
    else:
        terms["depth"] = l1(d, t["depth"], t["mask"])
    total = sum(terms.values())
    return total, terms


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
        maps, _ = read_safetensors(os.path.join(maps_dir, fname))
        out = net(torch.from_numpy(maps["input"]), cameras(maps["p2"], maps["affine"]))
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
    inputs = [read_safetensors(os.path.join(maps_dir, f"{fid}.safetensors"))[0]["input"]
              for fid in manifest["frames"]]
    images = torch.from_numpy(np.concatenate(inputs, 0))
    cams = cameras(np.asarray(arrays["calib"][frames]).reshape(-1, 12),
                   np.asarray(arrays["affine"][frames]).reshape(-1, 6))
    with torch.no_grad():
        out = net(images, cams, 1.0)
        _, terms = losses(out, batch_targets(arrays, frames), depth_loss)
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
    inputs = {fid: read_safetensors(os.path.join(maps_dir, f"{fid}.safetensors"))[0]["input"]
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
        cams = cameras(np.asarray(arrays["calib"][ids]).reshape(-1, 12),
                       np.asarray(arrays["affine"][ids]).reshape(-1, 6))
        targets = batch_targets(arrays, ids)
        out = net(images, cams, min(1.0, len(times) / max(1, n // batch) / 5.0))
        loss, _ = losses(out, targets)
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
                  f"{kt_ms / t_ms:.2f}; load {before} -> {after}")
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    if not ok:
        print("the two networks DISAGREE")
        sys.exit(1)


def _last_mean(text):
    for line in reversed(text.splitlines()):
        if "mean of steps 2..N" in line:
            return line.rsplit("mean of steps 2..N", 1)[1].split()[0]
    raise SystemExit(f"no timing in the PyTorch step's output:\n{text}")


if __name__ == "__main__":
    main()

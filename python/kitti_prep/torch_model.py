"""The seed paper's geometry-guided monocular 3D detector in PyTorch.

The network of ``kitti-train`` (trainer/src/model.rs, docs/trainer.md) as a
``torch.nn.Module``: the backbone, the seven heads, the geometry module
(every ``geo`` mode), depth decoding, the losses and the decoder of
``kitti-train predict``. Parameter names are the tensor names of
kitti-train's safetensors checkpoints, and :func:`load_checkpoint` /
:func:`save_checkpoint` read and write that file (the model configuration
as JSON under the ``kitti-train/config`` metadata key), so a run of either
trainer continues in the other (``kitti-train fit --init CKPT``, or
``python -m kitti_prep.train --init CKPT``).

Needs torch (``import kitti_prep`` does not; this module does)::

    import kitti_prep, kitti_prep.torch_model as tm
    ds = kitti_prep.Dataset("fixtures/kitti", "trainval", resolution=(320, 96))
    net = tm.Network(tm.model_config(ds, width=8))
    image, targets, info = ds[0]
    batch = tm.collate([ds[0], ds[1]])
    out = net(batch["image"], tm.cameras(batch["calib"], batch["affine"]))
    loss, terms = tm.losses(out, batch)

A batch is what :func:`collate` makes of ``Dataset`` items (the keys of
kitti-train's targets: ``mask`` is the Dataset's ``mask_2d``,
``size_3d_residual`` its ``size_3d``).
"""

from __future__ import annotations

import json
import math
import os
import struct
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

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
#: The metadata key of the model configuration in a checkpoint.
CONFIG_KEY = "kitti-train/config"
#: The geometry modes (``kitti-train fit --geo``).
GEO_MODES = ("full", "v1", "v2", "none", "cat3d", "pointwise")
#: ``kitti-train predict``'s defaults.
DEFAULT_THRESHOLD = 0.2
DEFAULT_TOP_K = 50


# ---------------------------------------------------------------- batch norm


def _world() -> int:
    dist = torch.distributed
    if dist.is_available() and dist.is_initialized():
        return dist.get_world_size()
    return 1


class _AllReduceSum(torch.autograd.Function):
    """The sum over ranks, differentiable: the gradient of a sum that
    every rank uses is the sum of the ranks' gradients."""

    @staticmethod
    def forward(ctx, x):
        y = x.clone()
        torch.distributed.all_reduce(y)
        return y

    @staticmethod
    def backward(ctx, grad):
        g = grad.clone()
        torch.distributed.all_reduce(g)
        return g


class BatchNorm2d(nn.BatchNorm2d):
    """``nn.BatchNorm2d`` (eps 1e-5, momentum 0.1, as kitti-train) whose
    training-mode statistics are those of the whole global batch when a
    ``torch.distributed`` process group of several ranks is running, on
    any backend (torch's ``SyncBatchNorm`` takes GPUs only): the sums are
    all-reduced with gradients, so two ranks of batch b train as one
    process of batch 2b. Same state dict as ``nn.BatchNorm2d``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or _world() == 1:
            return super().forward(x)
        c = x.shape[1]
        n_local = torch.tensor([x.numel() / c], dtype=x.dtype, device=x.device)
        stats = torch.cat([x.sum((0, 2, 3)), (x * x).sum((0, 2, 3)), n_local])
        stats = _AllReduceSum.apply(stats)
        n = stats[2 * c]
        mean = stats[:c] / n
        var = stats[c:2 * c] / n - mean * mean
        with torch.no_grad():
            self.num_batches_tracked += 1
            m = self.momentum
            self.running_mean.mul_(1 - m).add_(mean.detach() * m)
            self.running_var.mul_(1 - m).add_(var.detach() * (n / (n - 1)) * m)
        inv = torch.rsqrt(var + self.eps)
        scale = (self.weight * inv).reshape(1, c, 1, 1)
        shift = (self.bias - mean * self.weight * inv).reshape(1, c, 1, 1)
        return x * scale + shift


# ---------------------------------------------------------------- network


class ConvBnRelu(nn.Module):
    def __init__(self, cin: int, cout: int, k: int, stride: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, k // 2, bias=False)
        self.bn = BatchNorm2d(cout, eps=1e-5, momentum=0.1)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class Head(nn.Module):
    def __init__(self, cin: int, mid: int, cout: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, mid, 3, 1, 1, bias=True)
        self.out = nn.Conv2d(mid, cout, 1, 1, 0, bias=True)

    def forward(self, x):
        return self.out(F.relu(self.conv(x)))


class Stage(nn.Module):
    def __init__(self, cin: int, c: int):
        super().__init__()
        self.down = ConvBnRelu(cin, c, 3, 2)
        self.conv = ConvBnRelu(c, c, 3, 1)

    def forward(self, x):
        return self.conv(self.down(x))


class Up(nn.Module):
    def __init__(self, cin: int, c: int):
        super().__init__()
        self.lateral = ConvBnRelu(cin, c, 1, 1)
        self.fuse = ConvBnRelu(c, c, 3, 1)


class Backbone(nn.Module):
    """Four stride-2 stages (w, 2w, 4w, 8w channels), then two top-down
    fusions back to stride 4 (2w channels)."""

    def __init__(self, w: int):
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
    def __init__(self, f: int, classes: int, depth_in: int):
        super().__init__()
        self.heatmap = Head(f, f, classes)
        self.offset_2d = Head(f, f, 2)
        self.size_2d = Head(f, f, 2)
        self.offset_3d = Head(f, f, 2)
        self.size_3d = Head(f, f, 3)
        self.heading = Head(f, f, 2 * HEADING_BINS)
        self.depth = Head(depth_in, f, 2)


class Geometry(nn.Module):
    def __init__(self, cin: int, f: int, k: int):
        super().__init__()
        for i in range(3):
            setattr(self, f"block{i}", ConvBnRelu(cin if i == 0 else f, f, k, 1))

    def forward(self, x):
        for i in range(3):
            x = getattr(self, f"block{i}")(x)
        return x


def cell_depth(fv, fu, h, big_h, w3, l3, alpha, du, t_centre, formula):
    """Per cell: the paper's Eq. 1 (``full``), Eq. 3 (``v1``) or Eq. 2
    (``v2``) depth from the 2D height, 3D size and heading (geometry.rs)."""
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
    """kitti-train's network; ``state_dict()`` keys (less batch norm's
    ``num_batches_tracked``) are its checkpoint's tensor names.

    ``config``: the checkpoint's model configuration, ``{"width", "geo",
    "classes", "mean_sizes", "input": [W, H], "stride"}`` (see
    :func:`model_config`).
    """

    def __init__(self, config: Mapping[str, Any]):
        super().__init__()
        config = dict(config)
        if config["geo"] not in GEO_MODES:
            raise ValueError(f"geo {config['geo']!r}: one of {', '.join(GEO_MODES)}")
        if len(config["mean_sizes"]) != len(config["classes"]):
            raise ValueError("model config: one mean size per class")
        self.config = config
        w = max(int(config["width"]), 1)
        f = 2 * w
        classes = len(config["classes"])
        self.geo = config["geo"]
        self.stride = int(config["stride"])
        self.mean_sizes = [[float(v) for v in m] for m in config["mean_sizes"]]
        self.backbone = Backbone(w)
        geo_in, k = {
            "none": (0, 3),
            "cat3d": (2 + 2 + 3 + 2 * HEADING_BINS, 3),
            "pointwise": (classes + 2 + 2 + 2 + 3 + 2 * HEADING_BINS, 1),
        }.get(self.geo, (3, 3))
        self.heads = Heads(f, classes, 2 * f if geo_in else f)
        if geo_in:
            self.geometry = Geometry(geo_in, f, k)

    def geometry_maps(self, heatmap, size_2d, offset_3d, size_3d, heading, cams):
        b, _, h, w = heatmap.shape
        stride = float(self.stride)
        dt, dev = heatmap.dtype, heatmap.device
        cls = heatmap.argmax(1, keepdim=True)
        mean = []
        for k in range(3):
            acc = torch.zeros((b, 1, h, w), dtype=dt, device=dev)
            for c, m in enumerate(self.mean_sizes):
                acc = acc + (cls == c).to(dt) * m[k]
            mean.append(acc)
        big_h = torch.clamp(size_3d[:, 0:1] + mean[0], min=MIN_SIZE_3D)
        w3 = torch.clamp(size_3d[:, 1:2] + mean[1], min=MIN_SIZE_3D)
        l3 = torch.clamp(size_3d[:, 2:3] + mean[2], min=MIN_SIZE_3D)
        box_h = torch.clamp(size_2d[:, 1:2] * stride / cams["s"], min=MIN_BOX_H)
        bins = heading[:, :HEADING_BINS]
        residuals = heading[:, HEADING_BINS:]
        binx = bins.argmax(1, keepdim=True)
        alpha = binx.to(dt) * (math.tau / HEADING_BINS) + residuals.gather(1, binx)
        cols = torch.arange(w, dtype=dt, device=dev).reshape(1, 1, 1, w)
        rows = torch.arange(h, dtype=dt, device=dev).reshape(1, 1, h, 1)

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

    def forward(self, images, cams, geo_weight: float = 1.0) -> Dict[str, Optional[torch.Tensor]]:
        """The heads' maps (raw heatmap logits), ``depth`` (metres),
        ``log_sigma`` and, for the formula modes, ``geo_depth``."""
        feats = self.backbone(images)
        hd = self.heads
        names = ["heatmap", "offset_2d", "size_2d", "offset_3d", "size_3d", "heading"]
        out: Dict[str, Optional[torch.Tensor]] = {n: getattr(hd, n)(feats) for n in names}
        geo_input, out["geo_depth"] = None, None
        if self.geo == "cat3d":
            geo_input = torch.cat([out["size_2d"], out["offset_3d"], out["size_3d"], out["heading"]], 1)
        elif self.geo == "pointwise":
            geo_input = torch.cat([out[n] for n in names], 1)
        elif self.geo != "none":
            out["geo_depth"], geo_input = self.geometry_maps(
                out["heatmap"], out["size_2d"], out["offset_3d"], out["size_3d"], out["heading"], cams)
        depth_in = feats if geo_input is None else torch.cat(
            [feats, self.geometry(geo_input) * geo_weight], 1)
        d = hd.depth(depth_in)
        out["depth"] = 1.0 / torch.sigmoid(d[:, 0:1]) - 1.0
        out["log_sigma"] = d[:, 1:2]
        return out


def model_config(dataset: Any, width: int = 32, geo: str = "full") -> Dict[str, Any]:
    """The model configuration for a :class:`kitti_prep.Dataset`'s targets:
    its classes, mean sizes (float32, as kitti-train stores them), input
    resolution and stride, with ``width`` and ``geo`` as ``kitti-train fit
    --width --geo``."""
    return {
        "width": int(width),
        "geo": geo,
        "classes": list(dataset.classes),
        "mean_sizes": [[float(np.float32(v)) for v in m] for m in dataset.mean_sizes],
        "input": [int(dataset.resolution[0]), int(dataset.resolution[1])],
        "stride": int(dataset.stride),
    }


def cameras(p2: Any, affine: Any, *, dtype=torch.float32, device=None) -> Dict[str, torch.Tensor]:
    """Per image ``[B, 1, 1, 1]`` camera values (``fu fv cu cv tz`` of P2,
    ``s tx ty`` of the input affine) from P2 ``[B, 3, 4]`` and the affine
    ``[B, 2, 3]`` (``info["calib"]``, ``info["affine"]``)."""
    p2 = torch.as_tensor(np.asarray(p2, dtype=np.float32) if not torch.is_tensor(p2) else p2)
    affine = torch.as_tensor(np.asarray(affine, dtype=np.float32) if not torch.is_tensor(affine) else affine)
    p2 = p2.reshape(-1, 12).to(dtype=dtype, device=device)
    affine = affine.reshape(-1, 6).to(dtype=dtype, device=device)

    def col(v):
        return v.reshape(-1, 1, 1, 1)

    return {"fu": col(p2[:, 0]), "fv": col(p2[:, 5]), "cu": col(p2[:, 2]), "cv": col(p2[:, 6]),
            "tz": col(p2[:, 11]), "s": col(affine[:, 0]), "tx": col(affine[:, 2]),
            "ty": col(affine[:, 5])}


# ---------------------------------------------------------------- batches

_TARGET_KEYS = {
    # kitti-train's name: the Dataset's name.
    "heatmap": "heatmap",
    "indices": "indices",
    "mask": "mask_2d",
    "offset_2d": "offset_2d",
    "size_2d": "size_2d",
    "offset_3d": "offset_3d",
    "size_3d_residual": "size_3d",
    "heading_bin": "heading_bin",
    "heading_res": "heading_res",
    "depth": "depth",
}


def collate(items: Sequence[Tuple[Any, Mapping[str, Any], Mapping[str, Any]]],
            dtype=torch.float32) -> Dict[str, Any]:
    """A batch of :class:`kitti_prep.Dataset` items: ``image`` [B, 3, H, W],
    the training targets under kitti-train's names (``mask`` [B, M] float,
    ``indices`` and ``heading_bin`` [B, M] int64 with negative slots at 0,
    ``heading_res`` and ``depth`` [B, M]), ``calib`` [B, 3, 4], ``affine``
    [B, 2, 3] and ``frame`` (the ids). For ``DataLoader(collate_fn=...)``."""
    batch: Dict[str, Any] = {}
    images = [it[0] for it in items]
    if any(im is None for im in images):
        raise ValueError("collate: the dataset was made with load_images=False")
    batch["image"] = torch.from_numpy(np.stack(images)).to(dtype)
    for name, key in _TARGET_KEYS.items():
        a = np.stack([np.asarray(it[1][key]) for it in items])
        if name in ("indices", "heading_bin"):
            t = torch.from_numpy(np.maximum(a.reshape(len(items), -1), 0).astype(np.int64))
        else:
            if name in ("heading_res", "depth", "mask"):
                a = a.reshape(len(items), -1)
            t = torch.from_numpy(a.astype(np.float32)).to(dtype)
        batch[name] = t
    batch["calib"] = torch.from_numpy(np.stack([it[2]["calib"] for it in items]).astype(np.float32))
    batch["affine"] = torch.from_numpy(np.stack([it[2]["affine"] for it in items]).astype(np.float32))
    batch["frame"] = [it[2]["frame"] for it in items]
    return batch


# ---------------------------------------------------------------- losses

#: The loss terms in kitti-train's log order.
LOSS_TERMS = ("heatmap", "offset_2d", "size_2d", "offset_3d", "size_3d", "heading", "depth")


def loss_counts(batch: Mapping[str, Any]) -> torch.Tensor:
    """``[positives of the heatmap, objects in slots]`` of a batch: the
    normalisers of the losses. A distributed step sums them over ranks
    (:func:`losses` ``counts=``) so every rank divides by the global batch's."""
    pos = (batch["heatmap"] >= 1.0 - 1e-6).sum()
    return torch.stack([pos.to(torch.float64), batch["mask"].sum().to(torch.float64)])


def focal_loss(logits, gt, positives):
    p = torch.clamp(torch.sigmoid(logits), 1e-4, 1.0 - 1e-4)
    pos = (gt >= 1.0 - 1e-6).to(p.dtype)
    neg = 1.0 - pos
    pos_loss = (torch.log(p) * (1.0 - p) ** 2 * pos).sum()
    neg_loss = (torch.log(1.0 - p) * p ** 2 * (1.0 - gt) ** 4 * neg).sum()
    return -(pos_loss + neg_loss) / max(float(positives), 1.0)


def gather_slots(pred, indices):
    """``pred`` [B, K, H, W] at the slots' cells: [B, M, K]."""
    b, k, h, w = pred.shape
    flat = pred.reshape(b, k, h * w).transpose(1, 2)
    return flat.gather(1, indices.unsqueeze(2).expand(-1, -1, k))


def _masked_mean(per, mask, objects):
    if per.dim() == 3:
        k, mask = per.shape[2], mask.unsqueeze(2)
    else:
        k = 1
    return (per * mask).sum() / max(float(objects) * k, 1.0)


def losses(out: Mapping[str, Any], t: Mapping[str, Any], depth_loss: str = "laplacian",
           counts: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
    """kitti-train's loss (loss.rs): focal heatmap loss over the positives,
    L1 of the 2D offset and size, 3D offset and size residual, heading bin
    cross-entropy plus residual L1, and the depth loss (``laplacian``:
    ``sqrt(2) exp(-log sigma) |d - d*| + log sigma``; ``l1``), each a mean
    over the objects in slots. ``counts``: the normalisers
    (:func:`loss_counts`), by default this batch's. Returns (total, terms)."""
    if depth_loss not in ("laplacian", "l1"):
        raise ValueError(f"depth_loss {depth_loss!r}: laplacian or l1")
    if counts is None:
        counts = loss_counts(t)
    positives, objects = float(counts[0]), float(counts[1])

    def at(p):
        return gather_slots(p, t["indices"])

    mask = t["mask"]
    terms = {"heatmap": focal_loss(out["heatmap"], t["heatmap"], positives)}
    for name, key in [("offset_2d", "offset_2d"), ("size_2d", "size_2d"), ("offset_3d", "offset_3d"),
                      ("size_3d", "size_3d_residual")]:
        terms[name] = _masked_mean((at(out[name]) - t[key]).abs(), mask, objects)
    head = at(out["heading"])
    logits, res = head[..., :HEADING_BINS], head[..., HEADING_BINS:]
    binx = t["heading_bin"].unsqueeze(2)
    ce = _masked_mean(-F.log_softmax(logits, -1).gather(2, binx).squeeze(2), mask, objects)
    terms["heading"] = ce + _masked_mean(
        (res.gather(2, binx).squeeze(2) - t["heading_res"]).abs(), mask, objects)
    d = at(out["depth"]).squeeze(2)
    if depth_loss == "laplacian":
        ls = at(out["log_sigma"]).squeeze(2)
        per = math.sqrt(2.0) * (d - t["depth"]).abs() * torch.exp(-ls) + ls
        terms["depth"] = _masked_mean(per, mask, objects)
    else:
        terms["depth"] = _masked_mean((d - t["depth"]).abs(), mask, objects)
    total = sum(terms.values())
    return total, terms


def step_lr(base: float, steps: Iterable[int], epoch: int) -> float:
    """kitti-train's schedule: ``base`` times 0.1 per step epoch reached."""
    return base * 0.1 ** sum(1 for s in steps if epoch >= s)


def geo_warmup(epoch_progress: float, warmup: float) -> float:
    """The geometry module's weight: linear from 0 to 1 over ``warmup``
    epochs (1 throughout when 0)."""
    if warmup <= 0.0:
        return 1.0
    return min(max(epoch_progress / warmup, 0.0), 1.0)


def adam(net: nn.Module, lr: float, weight_decay: float = 1e-5) -> torch.optim.Adam:
    """kitti-train's optimiser: Adam (0.9, 0.999, eps 1e-8) with L2 weight
    decay added to the gradient (not AdamW)."""
    return torch.optim.Adam(net.parameters(), lr=lr, betas=(0.9, 0.999), eps=1e-8,
                            weight_decay=weight_decay)


# ---------------------------------------------------------------- safetensors

_DTYPES = {"F32": np.float32, "F64": np.float64, "I64": np.int64, "U8": np.uint8,
           "U32": np.uint32, "F16": np.float16}
_NAMES = {np.dtype(v): k for k, v in _DTYPES.items()}
_MAX_HEADER = 100_000_000


def read_safetensors(path: str) -> Tuple[Dict[str, np.ndarray], Dict[str, str]]:
    """(tensors by name, metadata) of a safetensors file; a file that is
    not one raises ``ValueError`` naming it."""
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 8:
        raise ValueError(f"{path}: not a safetensors file (shorter than its 8-byte header length)")
    (n,) = struct.unpack("<Q", data[:8])
    if n > _MAX_HEADER or 8 + n > len(data):
        raise ValueError(f"{path}: not a safetensors file (header length {n})")
    try:
        header = json.loads(data[8:8 + n])
    except ValueError as e:
        raise ValueError(f"{path}: not a safetensors file (header: {e})") from None
    meta = header.pop("__metadata__", {}) or {}
    base = 8 + n
    tensors = {}
    for name, info in header.items():
        lo, hi = info["data_offsets"]
        if info["dtype"] not in _DTYPES or base + hi > len(data) or lo > hi:
            raise ValueError(f"{path}: tensor {name}: dtype {info['dtype']}, bytes {lo}..{hi}")
        arr = np.frombuffer(data[base + lo:base + hi], dtype=_DTYPES[info["dtype"]])
        tensors[name] = arr.reshape(info["shape"]).copy()
    return tensors, meta


def write_safetensors(path: str, tensors: Mapping[str, np.ndarray], meta: Mapping[str, str]) -> None:
    """Writes a safetensors file atomically (a temporary file beside it,
    renamed): tensors in name order, little-endian, the metadata as given."""
    header: Dict[str, Any] = {"__metadata__": {str(k): str(v) for k, v in meta.items()}}
    blobs, at = [], 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name])
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        b = a.tobytes()
        header[name] = {"dtype": _NAMES[a.dtype.newbyteorder("=")], "shape": list(a.shape),
                        "data_offsets": [at, at + len(b)]}
        blobs.append(b)
        at += len(b)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    tmp = os.path.join(os.path.dirname(os.path.abspath(path)),
                       f".{os.path.basename(path)}.tmp.{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(struct.pack("<Q", len(text)))
            f.write(text)
            for b in blobs:
                f.write(b)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def checkpoint_tensors(net: nn.Module) -> Dict[str, np.ndarray]:
    """The tensors of a checkpoint: every parameter and running statistic
    by its name, float32, without ``num_batches_tracked``."""
    net = getattr(net, "module", net)
    return {k: v.detach().to("cpu", torch.float32).numpy()
            for k, v in net.state_dict().items() if not k.endswith("num_batches_tracked")}


def save_checkpoint(path: str, net: nn.Module, meta: Optional[Mapping[str, Any]] = None) -> None:
    """Writes ``net`` as kitti-train writes its checkpoints: the tensors,
    the configuration under ``kitti-train/config`` and ``meta`` under
    ``kitti-train/KEY``; ``kitti-train predict --ckpt`` and ``fit --init``
    read it."""
    core = getattr(net, "module", net)
    m = {CONFIG_KEY: json.dumps(core.config)}
    for k, v in (meta or {}).items():
        m[f"kitti-train/{k}"] = str(v)
    write_safetensors(path, checkpoint_tensors(core), m)


def load_checkpoint(path: str, map_location: Any = "cpu") -> Tuple[Network, Dict[str, str]]:
    """The network of a checkpoint (kitti-train's or :func:`save_checkpoint`'s),
    every tensor loaded with strict key and shape checks, and its metadata
    (``kitti-train/`` keys without the prefix). Raises ``ValueError`` naming
    the file for a file that is not one."""
    tensors, meta = read_safetensors(path)
    if CONFIG_KEY not in meta:
        raise ValueError(f"{path}: no {CONFIG_KEY} metadata (not a kitti-train checkpoint)")
    net = Network(json.loads(meta[CONFIG_KEY]))
    load_weights(net, tensors, path)
    net.to(map_location)
    return net, {k.split("/", 1)[1]: v for k, v in meta.items() if k.startswith("kitti-train/")}


def load_weights(net: nn.Module, tensors: Mapping[str, np.ndarray], what: str = "checkpoint") -> None:
    """Copies ``tensors`` into ``net`` (same names and shapes, all of them)."""
    core = getattr(net, "module", net)
    own = core.state_dict()
    keys = {k for k in own if not k.endswith("num_batches_tracked")}
    missing, extra = sorted(keys - tensors.keys()), sorted(tensors.keys() - keys)
    if missing or extra:
        raise ValueError(f"{what}: tensors differ from the network's: missing {missing[:5]}, "
                         f"extra {extra[:5]}")
    state = {}
    for k in keys:
        if tuple(own[k].shape) != tuple(tensors[k].shape):
            raise ValueError(f"{what}: {k} has shape {tuple(tensors[k].shape)}, "
                             f"the network {tuple(own[k].shape)}")
        state[k] = torch.from_numpy(np.asarray(tensors[k])).to(own[k].dtype)
    core.load_state_dict(state, strict=False)


# ---------------------------------------------------------------- decoding


def resize_affine(image_size: Tuple[int, int], input_size: Tuple[int, int]) -> Tuple[float, float, float]:
    """``(s, tx, ty)`` of the un-augmented resize (``kitti-prep targets``):
    isotropic by the width, image centre to input centre."""
    w, h = image_size
    s = input_size[0] / w
    return s, s * (0.0 - w / 2.0) + input_size[0] / 2.0, s * (0.0 - h / 2.0) + input_size[1] / 2.0


def _back_project(p, u, v, z):
    a = p[0, 0] - u * p[2, 0]
    b = p[0, 1] - u * p[2, 1]
    c = u * (p[2, 2] * z + p[2, 3]) - p[0, 2] * z - p[0, 3]
    d = p[1, 0] - v * p[2, 0]
    e = p[1, 1] - v * p[2, 1]
    f = v * (p[2, 2] * z + p[2, 3]) - p[1, 2] * z - p[1, 3]
    det = a * e - b * d
    return (c * e - b * f) / det, (a * f - c * d) / det


def _wrap(a):
    return (a + math.pi) % math.tau - math.pi


def peaks(heat: np.ndarray, k: int, threshold: float) -> List[Tuple[float, int, int, int]]:
    """Cells at least as high as their 3x3 neighbours (CenterNet's max-pool
    NMS) scoring at least ``threshold``: ``(score, class, row, col)``, best
    first (ties in class, row, column order), at most ``k``."""
    heat = np.asarray(heat, dtype=np.float32)
    c, h, w = heat.shape
    pad = np.full((c, h + 2, w + 2), -np.inf, dtype=np.float32)
    pad[:, 1:-1, 1:-1] = heat
    top = np.max(np.stack([pad[:, dr:dr + h, dc:dc + w] for dr in range(3) for dc in range(3)]), 0)
    keep = (heat >= top) & (heat.astype(np.float64) >= threshold)
    cls, rows, cols = np.nonzero(keep)
    scores = heat[cls, rows, cols].astype(np.float64)
    order = np.argsort(-scores, kind="stable")[:k]
    return [(float(scores[i]), int(cls[i]), int(rows[i]), int(cols[i])) for i in order]


def decode(maps: Mapping[str, np.ndarray], config: Mapping[str, Any], p2: np.ndarray,
           image_size: Tuple[int, int], top_k: int = DEFAULT_TOP_K,
           threshold: float = DEFAULT_THRESHOLD) -> List[Dict[str, Any]]:
    """One frame's detections, as ``kitti-train predict`` decodes them
    (decode.rs): ``maps`` the network outputs of the frame, ``[K, H, W]``
    float32, the heatmap as probabilities (after the sigmoid); ``p2`` the
    frame's P2 (3, 4) float64 from its calib file; ``image_size`` (W, H).
    Each detection: ``type``, ``score``, ``bbox`` (x1 y1 x2 y2, clipped to
    the image), ``dimensions`` (h w l), ``location`` (x y z, bottom
    centre), ``rotation_y``, ``alpha``."""
    p = np.asarray(p2, dtype=np.float64).reshape(3, 4)
    stride = float(config["stride"])
    s, tx, ty = resize_affine(image_size, tuple(config["input"]))

    def inv(x, y):
        return (x - tx) / s, (y - ty) / s

    at = {n: np.asarray(maps[n], dtype=np.float32) for n in
          ("offset_2d", "size_2d", "offset_3d", "size_3d", "heading", "depth")}
    iw, ih = image_size[0] - 1.0, image_size[1] - 1.0
    dets = []
    for score, cls, r, c in peaks(maps["heatmap"], top_k, threshold):
        def v(name, ch):
            return float(at[name][ch, r, c])

        cx, cy = (c + v("offset_2d", 0)) * stride, (r + v("offset_2d", 1)) * stride
        bw, bh = v("size_2d", 0) * stride, v("size_2d", 1) * stride
        x1, y1 = inv(cx - bw / 2.0, cy - bh / 2.0)
        x2, y2 = inv(cx + bw / 2.0, cy + bh / 2.0)
        u, vv = inv((c + v("offset_3d", 0)) * stride, (r + v("offset_3d", 1)) * stride)
        z = v("depth", 0)
        x, y = _back_project(p, u, vv, z)
        mean = config["mean_sizes"][cls]
        size = [max(v("size_3d", k) + float(np.float32(mean[k])), 0.05) for k in range(3)]
        scores = [v("heading", k) for k in range(HEADING_BINS)]
        # The last of equal maxima, as Rust's Iterator::max_by.
        best = max(range(HEADING_BINS), key=lambda k: (scores[k], k))
        alpha = _wrap(best * (math.tau / HEADING_BINS) + v("heading", HEADING_BINS + best))
        ry = _wrap(alpha + math.atan2(x, z))
        dets.append({
            "type": config["classes"][cls], "score": score,
            "bbox": (min(max(x1, 0.0), iw), min(max(y1, 0.0), ih),
                     min(max(x2, 0.0), iw), min(max(y2, 0.0), ih)),
            "dimensions": tuple(size), "location": (x, y + size[0] / 2.0, z),
            "rotation_y": ry, "alpha": _wrap(alpha),
        })
    return dets


def result_line(d: Mapping[str, Any]) -> str:
    """One KITTI result line (16 fields, the score last), as kitti-train
    writes it."""
    b, (h, w, l), (x, y, z) = d["bbox"], d["dimensions"], d["location"]
    return (f"{d['type']} 0.00 0 {d['alpha']:.2f} {b[0]:.2f} {b[1]:.2f} {b[2]:.2f} {b[3]:.2f} "
            f"{h:.2f} {w:.2f} {l:.2f} {x:.2f} {y:.2f} {z:.2f} {d['rotation_y']:.2f} {d['score']:.4f}")


def frame_maps(out: Mapping[str, Any], i: int) -> Dict[str, np.ndarray]:
    """Frame ``i`` of a batch's outputs as :func:`decode` takes them
    (float32 numpy, the heatmap through the sigmoid)."""
    maps = {n: out[n][i].detach().float().cpu().numpy() for n in
            ("offset_2d", "size_2d", "offset_3d", "size_3d", "heading", "depth")}
    maps["heatmap"] = torch.sigmoid(out["heatmap"][i].detach().float()).cpu().numpy()
    return maps

"""Train the seed paper's network (:mod:`kitti_prep.torch_model`) on a
:class:`kitti_prep.Dataset` with PyTorch, on one process or many::

    python -m kitti_prep.train --root ROOT --split train --out RUN [options]
    torchrun --nproc_per_node N -m kitti_prep.train --root ROOT --split train --out RUN ...

kitti-train's recipe and flags (``kitti-train fit``, docs/trainer.md), with
PyTorch's distributed engine: ``DistributedDataParallel`` over a process
group (gloo on the CPU, NCCL on CUDA), a ``DistributedSampler`` per rank
with ``set_epoch``, batch norm over the global batch (every rank's
statistics all-reduced) and the losses normalised by the global batch's
object counts, so N ranks of batch B/N take the steps one process of batch
B takes. ``--batch`` is the global batch.

Augmentation (MonoDLE's flip and crop, the ``geometric`` depth convention,
as ``kitti-train fit --augment``): ``--augment-draw keyed`` (default) takes
copy ``epoch`` of the library's seeded sampler keyed by the frame id
(``Dataset.sample(i, seed=SEED, copy=EPOCH)``), the same sample whatever
the rank, worker or world size, so runs are reproducible and resumable;
``fresh`` uses ``Dataset(augment=True)``, a new draw every item from the
package's per-worker and per-rank seeding.

On CUDA the forward runs under autocast (bfloat16 where the GPU has it,
else float16 with a gradient scaler) unless ``--no-amp``. Rank 0 writes
the run folder as kitti-train does: ``log.csv`` (the same columns),
``checkpoints/epoch_NNNN.safetensors`` (kitti-train's checkpoint format;
beside each, ``epoch_NNNN.state.pt`` with the optimiser state, for
``--resume``), ``model.safetensors``, with ``--val-split`` the validation
(``kitti_prep.evaluate`` on rank 0: Car 2D, BEV and 3D AP|R40 moderate)
and ``best.safetensors``, and with ``--predict-split`` the KITTI result
files of that split decoded as ``kitti-train predict`` decodes them.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import torch
import torch.distributed as dist

import kitti_prep

from . import torch_model as tm

LOG_COLUMNS = (["step", "epoch", "lr", "geo_weight", "total"] + list(tm.LOSS_TERMS)
               + ["step_ms", "val_car_2d_r40_mod", "val_car_bev_r40_mod", "val_car_3d_r40_mod"])


def _size(text: str):
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: WIDTHxHEIGHT, e.g. 1280x384") from None


def _ints(text: str) -> List[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: epochs separated by commas") from None


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m kitti_prep.train", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", required=True, help="dataset root (training/, ImageSets/)")
    p.add_argument("--split", required=True, help="training split: a name or a file of ids")
    p.add_argument("--out", required=True, help="run folder (created)")
    p.add_argument("--resolution", type=_size, default=(1280, 384), help="network input WxH")
    p.add_argument("--epochs", type=int, default=140)
    p.add_argument("--batch", type=int, default=8, help="global batch (a multiple of the ranks)")
    p.add_argument("--lr", type=float, default=1.25e-4)
    p.add_argument("--lr-steps", type=_ints, default=[90, 120])
    p.add_argument("--weight-decay", type=float, default=1e-5)
    p.add_argument("--geo", choices=tm.GEO_MODES, default="full")
    p.add_argument("--depth-loss", choices=("laplacian", "l1"), default="laplacian")
    p.add_argument("--geo-warmup", type=float, default=5.0)
    p.add_argument("--width", type=int, default=32)
    p.add_argument("--seed", type=int, default=0,
                   help="weight initialisation, frame order and augmentation")
    aug = p.add_mutually_exclusive_group()
    aug.add_argument("--augment", action="store_true",
                     help="augment (default for the train and trainval splits)")
    aug.add_argument("--no-augment", action="store_true")
    p.add_argument("--augment-draw", choices=("keyed", "fresh"), default="keyed")
    p.add_argument("--boxes", choices=("projected", "annotated"), default="projected")
    p.add_argument("--image-cache", help="kitti-prep cache-images file of the training split")
    p.add_argument("--workers", type=int, default=0, help="DataLoader workers per rank")
    p.add_argument("--save-every", type=int, default=10)
    p.add_argument("--max-steps", type=int)
    p.add_argument("--val-split", help="validate on this split every --eval-every epochs")
    p.add_argument("--val-root", help="dataset root of the validation (default --root)")
    p.add_argument("--eval-every", type=int)
    p.add_argument("--val-recall-points", choices=("devkit", "exact"), default="devkit")
    p.add_argument("--val-image-cache", help="cache-images file of the validation split")
    p.add_argument("--predict-split", help="after training, write result files of this split")
    p.add_argument("--predict-out", help="folder of those result files (default RUN/pred)")
    p.add_argument("--threshold", type=float, default=tm.DEFAULT_THRESHOLD)
    p.add_argument("--top-k", type=int, default=tm.DEFAULT_TOP_K)
    p.add_argument("--resume", help="a checkpoint of a run to continue (with its .state.pt, "
                   "exactly; a kitti-train checkpoint: its weights from its epoch on)")
    p.add_argument("--init", help="start from these weights (a kitti-train or earlier checkpoint)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--no-amp", action="store_true", help="float32 on CUDA too")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                   help="CPU arithmetic (float64 for equivalence checks)")
    p.add_argument("--threads", type=int, help="torch CPU threads per rank")
    return p


# ---------------------------------------------------------------- data


class TrainSet(torch.utils.data.Dataset):
    """A kitti_prep.Dataset seen by epoch: the item of frame i in epoch e is
    copy e of the seeded sampler keyed by the frame (``keyed``), a fresh
    draw (``fresh``), or the plain resize."""

    def __init__(self, ds: kitti_prep.Dataset, augment: bool, draw: str, seed: int):
        self.ds, self.augment, self.draw, self.seed = ds, augment, draw, seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int):
        if self.augment and self.draw == "keyed":
            return self.ds.sample(i, seed=self.seed, copy=self.epoch)
        return self.ds[i]


def _layout(root: str):
    """(label folder, calib folder) of a dataset root."""
    for base in (os.path.join(root, "training"), root):
        if os.path.isdir(os.path.join(base, "calib")):
            return os.path.join(base, "label_2"), os.path.join(base, "calib")
    raise FileNotFoundError(f"{root}: no calib/ folder (nor training/calib/)")


# ---------------------------------------------------------------- run


class Run:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.distributed = "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1
        want_cuda = args.device == "cuda" or (args.device == "auto" and torch.cuda.is_available())
        if args.device == "cuda" and not torch.cuda.is_available():
            raise SystemExit("--device cuda: torch sees no CUDA GPU")
        if self.distributed:
            dist.init_process_group("nccl" if want_cuda else "gloo")
            self.rank, self.world = dist.get_rank(), dist.get_world_size()
            self.local = int(os.environ.get("LOCAL_RANK", "0"))
        else:
            self.rank, self.world, self.local = 0, 1, 0
        if want_cuda:
            torch.cuda.set_device(self.local)
            self.device = torch.device("cuda", self.local)
        else:
            self.device = torch.device("cpu")
        if args.threads:
            torch.set_num_threads(args.threads)
        self.dtype = torch.float64 if (args.dtype == "float64" and not want_cuda) else torch.float32
        self.amp = want_cuda and not args.no_amp
        self.amp_dtype = (torch.bfloat16 if self.amp and torch.cuda.is_bf16_supported()
                          else torch.float16)
        if args.batch % self.world:
            raise SystemExit(f"--batch {args.batch} is not a multiple of the {self.world} ranks")

    def log(self, msg: str) -> None:
        if self.rank == 0:
            print(f"train: {msg}", file=sys.stderr, flush=True)

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()


def _val_scores(run: Run, net, args, val: kitti_prep.Dataset, root: str, work: str) -> List[float]:
    """Car 2D, BEV and 3D AP|R40 moderate of the network on the val split,
    from result files written as kitti-train predict writes them."""
    label_dir, _ = _layout(root)
    write_predictions(run, net, val, root, work, args.threshold, args.top_k)
    doc = kitti_prep.evaluate(label_dir, work, split=args.val_split, classes="Car",
                              recall_points=args.val_recall_points)
    return [float(doc["Car"][m]["0.7"]["ap40"][1]) for m in ("2d", "bev", "3d")]


def write_predictions(run: Run, net, ds: kitti_prep.Dataset, root: str, out: str,
                      threshold: float, top_k: int) -> int:
    """Result files of every frame of ``ds`` (un-augmented) into ``out``:
    the network in evaluation mode, decoded as kitti-train predict does.
    Returns the number of detections."""
    _, calib_dir = _layout(root)
    os.makedirs(out, exist_ok=True)
    core = getattr(net, "module", net)
    was_training = core.training
    core.eval()
    n = 0
    with torch.no_grad():
        for i in range(len(ds)):
            image, _, info = ds[i]
            x = torch.from_numpy(image)[None].to(run.device, run.dtype)
            cams = tm.cameras(info["calib"][None], info["affine"][None], dtype=run.dtype,
                              device=run.device)
            with torch.autocast("cuda", dtype=run.amp_dtype, enabled=run.amp):
                o = core(x, cams, 1.0)
            p2 = kitti_prep.read_calib(os.path.join(calib_dir, f"{info['frame']}.txt"))["P2"]
            dets = tm.decode(tm.frame_maps(o, 0), core.config, p2, tuple(int(v) for v in info["img_size"]),
                             top_k, threshold)
            text = "".join(tm.result_line(d) + "\n" for d in dets)
            path = os.path.join(out, f"{info['frame']}.txt")
            with open(path + ".tmp", "w") as f:
                f.write(text)
            os.replace(path + ".tmp", path)
            n += len(dets)
    core.train(was_training)
    return n


def _save(run: Run, net, opt, scaler, path: str, meta: Dict[str, Any], state: Optional[Dict[str, Any]]):
    if run.rank != 0:
        return
    tm.save_checkpoint(path, net, meta)
    if state is not None:
        full = dict(state, optimizer=opt.state_dict())
        if scaler is not None:
            full["scaler"] = scaler.state_dict()
        tmp = path[:-len(".safetensors")] + ".state.pt.tmp"
        torch.save(full, tmp)
        os.replace(tmp, path[:-len(".safetensors")] + ".state.pt")


def _write_log(run: Run, rows: List[Dict[str, Any]]) -> None:
    if run.rank != 0:
        return
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LOG_COLUMNS)
    for r in rows:
        w.writerow([r["step"], r["epoch"], f"{r['lr']:e}", f"{r['geo_weight']:.4f}", f"{r['total']:.6f}"]
                   + [f"{r[t]:.6f}" for t in tm.LOSS_TERMS] + [f"{r['step_ms']:.2f}"]
                   + (["" if v is None else repr(v) for v in r.get("val") or [None] * 3]))
    path = os.path.join(run.args.out, "log.csv")
    with open(path + ".tmp", "w") as f:
        f.write(buf.getvalue())
    os.replace(path + ".tmp", path)


def train(args: argparse.Namespace) -> Dict[str, Any]:
    run = Run(args)
    try:
        return _train(run, args)
    finally:
        if run.distributed:
            dist.destroy_process_group()


def _train(run: Run, args) -> Dict[str, Any]:
    if args.epochs < 1 or args.batch < 1 or args.width < 1:
        raise SystemExit("--epochs, --batch and --width must be at least 1")
    split_name = os.path.splitext(os.path.basename(args.split))[0]
    augment = not args.no_augment and (args.augment or split_name in ("train", "trainval"))
    ds = kitti_prep.Dataset(
        args.root, args.split, resolution=args.resolution, boxes=args.boxes, depth="geometric",
        augment=augment and args.augment_draw == "fresh", seed=args.seed,
        image_cache=args.image_cache)
    if len(ds) == 0:
        raise SystemExit(f"{args.split}: the split has no frames")
    torch.manual_seed(args.seed)
    config = tm.model_config(ds, width=args.width, geo=args.geo)
    net = tm.Network(config)
    start_epoch, step, rows, best = 0, 0, [], None
    state = None
    if args.init:
        init, _ = tm.load_checkpoint(args.init)
        _same_shape(init.config, config, args.init)
        tm.load_weights(net, tm.checkpoint_tensors(init), args.init)
        run.log(f"weights from {args.init}")
    if args.resume:
        old, meta = tm.load_checkpoint(args.resume)
        _same_shape(old.config, config, args.resume)
        tm.load_weights(net, tm.checkpoint_tensors(old), args.resume)
        side = args.resume[:-len(".safetensors")] + ".state.pt"
        if os.path.exists(side):
            state = torch.load(side, map_location="cpu", weights_only=False)
            start_epoch, step, rows, best = state["epoch"], state["step"], state["rows"], state["best"]
        else:
            start_epoch = int(meta.get("epoch", 0))
            step = int(meta.get("step", 0))
            run.log(f"{args.resume}: no {os.path.basename(side)}, so Adam starts afresh "
                    f"from its weights at epoch {start_epoch}")
    net = net.to(run.device, run.dtype)
    opt = tm.adam(net, args.lr, args.weight_decay)
    scaler = None
    if run.amp and run.amp_dtype == torch.float16:
        scaler = torch.amp.GradScaler("cuda")
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        if scaler is not None and "scaler" in state:
            scaler.load_state_dict(state["scaler"])
    model = net
    if run.distributed:
        model = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[run.local] if run.device.type == "cuda" else None)

    data = TrainSet(ds, augment, args.augment_draw, args.seed)
    # One sampler on every rank count: rank r takes positions r, r + N, ...
    # of the epoch's permutation, so the N local batches of a step make
    # up the global batch of one process (n a multiple of N: no padding).
    sampler = torch.utils.data.distributed.DistributedSampler(
        data, num_replicas=run.world, rank=run.rank, shuffle=True, seed=args.seed, drop_last=False)
    local_batch = args.batch // run.world
    loader = torch.utils.data.DataLoader(
        data, batch_size=local_batch, sampler=sampler, num_workers=args.workers,
        collate_fn=tm.collate, drop_last=False)
    n = len(ds)
    per_epoch = math.ceil(n / args.batch)
    total_steps = min(per_epoch * args.epochs, args.max_steps or 1 << 62)
    val = None
    if args.val_split:
        val = kitti_prep.Dataset(args.val_root or args.root, args.val_split, resolution=args.resolution,
                                 boxes=args.boxes, depth="geometric", image_cache=args.val_image_cache)
    eval_every = max(args.eval_every or args.save_every, 1)
    ckpt_dir = os.path.join(args.out, "checkpoints")
    if run.rank == 0:
        os.makedirs(ckpt_dir, exist_ok=True)
    run.barrier()
    run.log(f"{n} frames of {args.split}, {run.world} rank(s) on {run.device}, global batch "
            f"{args.batch}, {'augmented (' + args.augment_draw + ')' if augment else 'plain'}, "
            f"{'amp ' + str(run.amp_dtype).split('.')[-1] if run.amp else str(run.dtype).split('.')[-1]}")
    epoch = start_epoch
    for epoch in range(start_epoch, args.epochs):
        if step >= total_steps:
            break
        for g in opt.param_groups:
            g["lr"] = tm.step_lr(args.lr, args.lr_steps, epoch)
        sampler.set_epoch(epoch)
        data.set_epoch(epoch)
        model.train()
        for k, batch in enumerate(loader):
            if step >= total_steps:
                break
            t0 = time.perf_counter()
            gw = tm.geo_warmup(epoch + k / per_epoch, args.geo_warmup)
            b = {key: (v.to(run.device, non_blocking=True) if torch.is_tensor(v) else v)
                 for key, v in batch.items()}
            for key in ("image", "heatmap", "mask", "offset_2d", "size_2d", "offset_3d",
                        "size_3d_residual", "heading_res", "depth"):
                b[key] = b[key].to(run.dtype)
            cams = tm.cameras(b["calib"], b["affine"], dtype=run.dtype, device=run.device)
            counts = tm.loss_counts(b)
            if run.distributed:
                dist.all_reduce(counts)
            with torch.autocast("cuda", dtype=run.amp_dtype, enabled=run.amp):
                out = model(b["image"], cams, gw)
            out = {key: (v.to(run.dtype) if v is not None else None) for key, v in out.items()}
            loss, terms = tm.losses(out, b, args.depth_loss, counts)
            # DDP averages the ranks' gradients; each rank's share of the
            # global mean is its sum over the global count, times N.
            scaled = loss * run.world
            opt.zero_grad(set_to_none=True)
            if scaler is not None:
                scaler.scale(scaled).backward()
                scaler.step(opt)
                scaler.update()
            else:
                scaled.backward()
                opt.step()
            vals = torch.stack([terms[t].detach() for t in tm.LOSS_TERMS]).to(torch.float64)
            if run.distributed:
                dist.all_reduce(vals)
            if not torch.isfinite(vals).all():
                raise SystemExit(f"step {step}: the loss is not finite")
            ms = (time.perf_counter() - t0) * 1e3
            row = {"step": step, "epoch": epoch, "lr": opt.param_groups[0]["lr"], "geo_weight": gw,
                   "step_ms": ms, "val": None}
            row.update({t: float(vals[j]) for j, t in enumerate(tm.LOSS_TERMS)})
            row["total"] = sum(row[t] for t in tm.LOSS_TERMS)
            rows.append(row)
            step += 1
        last = epoch + 1 == args.epochs or step >= total_steps
        done = epoch + 1
        if val is not None and (done % eval_every == 0 or last):
            if run.rank == 0:
                work = tempfile.mkdtemp(prefix=".val.", dir=args.out)
                try:
                    scores = _val_scores(run, net, args, val, args.val_root or args.root, work)
                finally:
                    shutil.rmtree(work, ignore_errors=True)
                rows[-1]["val"] = scores
                run.log(f"epoch {done} validation on {len(val)} frames: Car AP|R40 moderate "
                        f"2D {scores[0]:.2f}, BEV {scores[1]:.2f}, 3D {scores[2]:.2f}")
                if best is None or scores[2] > best[0] or (math.isnan(best[0]) and not math.isnan(scores[2])):
                    best = (scores[2], done)
                    tm.save_checkpoint(os.path.join(args.out, "best.safetensors"), net, {
                        "epoch": done, "step": step, "val_split": args.val_split,
                        "val_car_2d_r40_mod": scores[0], "val_car_bev_r40_mod": scores[1],
                        "val_car_3d_r40_mod": scores[2]})
            run.barrier()
        if done % max(args.save_every, 1) == 0 or last:
            path = os.path.join(ckpt_dir, f"epoch_{done:04d}.safetensors")
            _save(run, net, opt, scaler, path, {"epoch": done, "step": step, "split": split_name},
                  {"epoch": done, "step": step, "rows": rows, "best": best, "args": vars(args)})
            _write_log(run, rows)
    _save(run, net, opt, scaler, os.path.join(args.out, "model.safetensors"),
          {"step": step, "split": split_name}, None)
    _write_log(run, rows)
    summary: Dict[str, Any] = {"steps": step, "epochs": epoch + 1, "rank": run.rank, "world": run.world}
    if args.predict_split and run.rank == 0:
        pred = kitti_prep.Dataset(args.root, args.predict_split, resolution=args.resolution,
                                  boxes=args.boxes, depth="geometric")
        out_dir = args.predict_out or os.path.join(args.out, "pred")
        summary["detections"] = write_predictions(run, net, pred, args.root, out_dir,
                                                  args.threshold, args.top_k)
        run.log(f"{summary['detections']} detections of {len(pred)} frames in {out_dir}")
    run.barrier()
    if rows:
        run.log(f"{step} steps, total loss {rows[0]['total']:.4f} -> {rows[-1]['total']:.4f}, "
                f"weights in {os.path.join(args.out, 'model.safetensors')}")
    return summary


def _same_shape(a: Dict[str, Any], b: Dict[str, Any], path: str) -> None:
    for k in ("width", "geo", "classes", "input", "stride"):
        if a[k] != b[k]:
            raise SystemExit(f"{path}: {k} {a[k]!r}, this run {b[k]!r} (same --width, --geo, "
                             f"--resolution and classes needed)")


def main(argv: Optional[Sequence[str]] = None) -> None:
    args = parser().parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    train(args)


if __name__ == "__main__":
    main()

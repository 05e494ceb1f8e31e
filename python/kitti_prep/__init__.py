"""kitti-prep inside PyTorch training loops.

The Python face of the kitti-prep Rust library: the same label and calib
parsers with the same messages, the fix-boxes repair, the targets of
``kitti-prep targets`` frame by frame as a map-style dataset, and the KITTI
evaluation of ``kitti-prep eval``. Every rule and formula runs in the Rust
library; this module only checks arguments and names arrays.

- :func:`read_label`, :func:`read_calib`: KITTI files as numpy arrays.
- :func:`projected_boxes`: the 2D boxes of the projected 3D boxes
  (``kitti-prep fix-boxes``).
- :class:`Dataset`: ``(image, targets, info)`` items with MonoDLE's keys,
  shapes and dtypes, for ``torch.utils.data.DataLoader``.
- :func:`evaluate`, :func:`evaluate_arrays`: the nested dict of
  ``kitti-prep eval --format json``.

Errors in the data raise ``ValueError`` whose message names the file, line
and field as the CLI prints them (``label_2/000042.txt:3: error[range]:
field truncated: ...``); a missing file raises ``FileNotFoundError``.
"""

from __future__ import annotations

import errno
import json
import os
import sys
import warnings
from typing import (
    Any,
    Dict,
    Iterable,
    Mapping,
    Optional,
    Sequence,
    Tuple,
    Union,
)

import numpy as np

from . import _native

__version__: str = _native.__version__

__all__ = [
    "read_label",
    "read_calib",
    "projected_boxes",
    "evaluate",
    "evaluate_arrays",
    "Dataset",
    "cache_images",
    "LABEL_FIELDS",
    "MONODLE_KEYS",
]

PathLike = Union[str, "os.PathLike[str]"]

#: The numeric fields of a label dict, in the order of the label file.
LABEL_FIELDS: Tuple[str, ...] = (
    "truncated",
    "occluded",
    "alpha",
    "bbox",
    "dimensions",
    "location",
    "rotation_y",
)

#: The keys of MonoDLE's ``targets`` dict that :class:`Dataset` returns.
MONODLE_KEYS: Tuple[str, ...] = (
    "heatmap",
    "offset_2d",
    "size_2d",
    "depth",
    "offset_3d",
    "size_3d",
    "src_size_3d",
    "heading_bin",
    "heading_res",
    "cls_ids",
    "indices",
    "mask_2d",
    "mask_3d",
)

def _warn(messages: Iterable[str]) -> None:
    for m in messages:
        warnings.warn(m, stacklevel=3)


def _fspath(path: PathLike) -> str:
    return os.fspath(path)


def _option_values(options: Mapping[str, Any]) -> Dict[str, Any]:
    """Keyword options as the native layer takes them: paths as strings,
    numpy arrays as lists; the names and values are checked there, by the
    library's own configuration types."""
    out: Dict[str, Any] = {}
    for key, value in options.items():
        if isinstance(value, os.PathLike):
            value = os.fspath(value)
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        out[key] = value
    return out


def _need_file(path: str, what: str) -> None:
    if not os.path.exists(path):
        raise FileNotFoundError(errno.ENOENT, f"{what} does not exist", path)


def _need_dir(path: str, what: str) -> None:
    _need_file(path, what)
    if not os.path.isdir(path):
        raise NotADirectoryError(errno.ENOTDIR, f"{what} is not a directory", path)


def read_label(
    path: PathLike,
    *,
    results: bool = False,
    image_size: Optional[Tuple[int, int]] = None,
) -> Dict[str, Any]:
    """Read a KITTI label file (``label_2/NNNNNN.txt``) or result file.

    Parsed by the parser of every kitti-prep command, with its checks:
    a line that cannot be read raises ``ValueError`` naming the file, line
    and field, exactly as ``kitti-prep validate`` prints it. Warnings
    (e.g. a 16th field in a label file) go to :mod:`warnings`.

    Args:
        path: the file.
        results: a detector's result file (the 16th field, the score, is
            required) rather than ground truth.
        image_size: ``(width, height)`` of the frame's image; when given,
            the per-object errors of ``validate`` (values out of range,
            inverted or out-of-image boxes, objects behind the camera) raise
            too, as the objects ``targets`` and ``fix-boxes`` refuse.

    Returns:
        One row per object line (DontCare included), in file order:
        ``type`` (list of str), ``truncated`` (N,) float64, ``occluded`` (N,)
        int64, ``alpha`` (N,), ``bbox`` (N, 4) x1 y1 x2 y2, ``dimensions``
        (N, 3) h w l in metres, ``location`` (N, 3) x y z (camera frame,
        bottom centre), ``rotation_y`` (N,), ``score`` (N,) (NaN without
        one) and ``line`` (N,) int64, the 1-based line numbers.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: a line has an error (the message names file, line and
            field).
    """
    d, warns = _native.read_label(
        _fspath(path),
        results,
        None if image_size is None else (int(image_size[0]), int(image_size[1])),
    )
    _warn(warns)
    return d


def read_calib(path: PathLike) -> Dict[str, np.ndarray]:
    """Read a KITTI object calibration file (``calib/NNNNNN.txt``).

    Returns:
        The matrices present, float64, by their KITTI names: ``P0`` .. ``P3``
        (3, 4), ``R0_rect`` (3, 3), ``Tr_velo_to_cam`` and ``Tr_imu_to_velo``
        (3, 4). ``P2`` is always there (a file without it raises).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: a line has an error, or there is no usable P2 (the
            message names file, line and key).
    """
    d, warns = _native.read_calib(_fspath(path))
    _warn(warns)
    return d


def _label_matrix(labels: Mapping[str, Any], with_score: bool) -> Tuple[list, np.ndarray]:
    """(types, an N x 14 float64 matrix in file order [, score])."""
    missing = [k for k in ("type",) + LABEL_FIELDS if k not in labels]
    if with_score and "score" not in labels:
        missing.append("score")
    if missing:
        raise ValueError(f"labels lack the fields {', '.join(missing)} (see read_label)")
    types = [str(t) for t in labels["type"]]
    n = len(types)
    fields = LABEL_FIELDS + (("score",) if with_score else ())
    if n == 0:
        return types, np.zeros((0, 14 + int(with_score)))
    cols = []
    for k in fields:
        width = {"bbox": 4, "dimensions": 3, "location": 3}.get(k, 1)
        v = np.asarray(labels[k], dtype=np.float64)
        if v.size != n * width:
            raise ValueError(
                f"labels field {k}: shape {v.shape}, expected "
                f"({n}{', ' + str(width) if width > 1 else ''}) for {n} objects"
            )
        cols.append(v.reshape(n, width))
    return types, np.ascontiguousarray(np.concatenate(cols, axis=1))


def projected_boxes(
    labels: Mapping[str, Any],
    calib: Union[Mapping[str, Any], np.ndarray],
    image_size: Tuple[int, int],
    clip: str = "hull",
    *,
    near: float = 0.1,
    projection: str = "homogeneous",
) -> Dict[str, Any]:
    """The fix-boxes repair as arrays: the 2D box of each projected 3D box.

    The same code as ``kitti-prep fix-boxes``: the 3D box is cut at the
    near plane, projected with P2 and fitted into the image by ``clip``,
    then rounded to the two decimals KITTI writes. DontCare lines, lines
    with an error of ``validate`` and boxes with nothing in the image keep
    their annotated box, with the reason in ``status``.

    Args:
        labels: a dict as :func:`read_label` returns (``type``, ``truncated``,
            ``occluded``, ``alpha``, ``bbox``, ``dimensions``, ``location``,
            ``rotation_y``; ``line`` optional).
        calib: a :func:`read_calib` dict or P2 itself (3, 4).
        image_size: ``(width, height)`` of the image.
        clip: ``"hull"`` (the projected outline clipped to the image),
            ``"clamp"`` (corner bounds clamped) or ``"none"``.
        near: the near plane in metres.
        projection: ``"homogeneous"`` (divide by ``Z + P2[2,3]``) or
            ``"depth"`` (by Z, as MonoDLE).

    Returns:
        ``boxes`` (N, 4) float64: the box fix-boxes writes (the annotated one
        where kept); ``fitted`` (N,) bool; ``status`` list of str (fix-boxes'
        report names: ``inside``, ``clipped``, ``kept_behind_camera``,
        ``kept_invalid_label``, ..., and ``dontcare``); ``near_clipped`` (N,)
        bool.
    """
    types, m = _label_matrix(labels, with_score=False)
    p2 = calib["P2"] if isinstance(calib, Mapping) else calib
    p2 = np.asarray(p2, dtype=np.float64)
    if p2.shape != (3, 4):
        raise ValueError(f"P2 has shape {p2.shape}, expected (3, 4)")
    lines = [int(v) for v in labels.get("line", range(1, len(types) + 1))]
    return _native.projected_boxes(
        types,
        m,
        lines,
        p2.reshape(-1).tolist(),
        (int(image_size[0]), int(image_size[1])),
        clip,
        float(near),
        projection,
    )


_ON_ERROR = ("raise", "warn")


def _eval_options(
    gt_dir: PathLike,
    split: Optional[PathLike],
    classes: Union[str, Sequence[str], None],
    dataset: Optional[PathLike],
    options: Mapping[str, Any],
    what: str,
) -> Tuple[str, Dict[str, Any]]:
    if "format" in options:
        raise TypeError(f"{what}() always returns the JSON report as a dict; drop format=")
    gt = _fspath(gt_dir)
    _need_dir(gt, "ground-truth label folder")
    if isinstance(classes, str):
        classes = [classes]
    opts = _option_values(options)
    if classes is not None:
        opts["classes"] = list(classes)
    if split is not None:
        opts["split"] = _fspath(split)
    if dataset is not None:
        opts["dataset"] = _fspath(dataset)
    return gt, opts


def _eval_result(out: Tuple[str, list, list, int], on_error: str) -> Dict[str, Any]:
    doc, errors, warns, _missing = out
    if errors:
        msg = "\n".join(errors[:20]) + (f"\n... and {len(errors) - 20} more" if len(errors) > 20 else "")
        if on_error == "raise":
            raise ValueError(msg)
        warnings.warn(
            f"{len(errors)} errors (the lines were left out, as kitti-prep eval does):\n{msg}",
            stacklevel=3,
        )
    _warn(warns)
    return json.loads(doc)


def evaluate(
    gt_dir: PathLike,
    pred_dir: PathLike,
    split: Optional[PathLike] = None,
    classes: Union[str, Sequence[str], None] = None,
    *,
    dataset: Optional[PathLike] = None,
    on_error: str = "raise",
    **options: Any,
) -> Dict[str, Any]:
    """KITTI AP of a result folder: ``kitti-prep eval --format json`` as a dict.

    The same evaluator, options and document as the CLI (the official
    devkit's semantics; AP|R40 and AP|R11; 2D, BEV, 3D, AOS; easy,
    moderate, hard)::

        {"Car": {"3d": {"0.7": {"ap40": [easy, moderate, hard],
                                "ap11": [...]}, "0.5": {...}},
                 "bev": ..., "2d": ..., "aos": ...}, ...}

    AOS lists are ``None`` when detections carry no orientation.

    Args:
        gt_dir: the ground-truth label folder (``training/label_2``).
        pred_dir: one ``NNNNNN.txt`` result file per frame (a missing file
            means no detections).
        split: a split name looked up in an ``ImageSets`` folder beside the
            labels (``"val"``) or a file of frame ids; default every label
            file.
        classes: the classes to evaluate; default the profile's evaluated
            classes (KITTI's: Car, Pedestrian, Cyclist).
        dataset: the dataset's conventions, as ``--dataset``: a built-in
            profile (``"kitti"``, the default, ``"nuscenes"``, ``"waymo"``,
            ``"kitti360"``, ``"rope3d"``, ``"dair-v2x"``) or a profile file
            (``.toml`` or ``.json``); docs/datasets.md. Its distance ranges
            are evaluated (``"by_range"``) unless ``depth_ranges`` is given.
        on_error: ``"raise"`` (default): an unreadable result or label line
            raises ``ValueError`` naming the file and line; ``"warn"``: the
            lines are left out with a warning, as the CLI does.
        **options: the flags of ``kitti-prep eval`` that shape one
            evaluation, underscores for dashes, checked by the library's
            ``EvalConfig`` as the CLI's are: ``r11="r40-steps"|"variant-11-steps"``,
            ``recall_points="devkit"|"exact"``, ``depth_bins=[0, 15, 30]``
            (adds ``"by_depth"``), ``depth_ranges=["0-30", (20, 40)]``
            (adds ``"by_range"``), ``depth_filter="gt"|"both"``,
            ``iou=[0.3, 0.5, 0.7]``, ``difficulty="kitti"|"height"|"none"``,
            ``oracle=["depth", "dims"]`` (adds ``"oracle"``), ``calib=DIR``,
            ``metric=["kitti", "nuscenes", "waymo-let", "rope3d"]`` (one
            key per metric, as ``eval --metric``; default the profile's),
            ``roi_mask=DIR`` (Rope3D's ROI masks for ``"rope3d"``),
            ``out=DIR`` (also writes the precision-recall curves' CSV files).

    Raises:
        FileNotFoundError: a folder does not exist.
        ValueError: a bad option value, an unknown split, or (with
            ``on_error="raise"``) a bad line in a file.
        TypeError: an option that ``kitti-prep eval`` does not have.
    """
    if on_error not in _ON_ERROR:
        raise ValueError(f"on_error must be 'raise' or 'warn', not {on_error!r}")
    pred = _fspath(pred_dir)
    _need_dir(pred, "result folder")
    if options.get("roi_mask") is not None:
        _need_dir(_fspath(options["roi_mask"]), "ROI mask folder")
    gt, opts = _eval_options(gt_dir, split, classes, dataset, options, "evaluate")
    return _eval_result(_native.evaluate(gt, pred, opts), on_error)


def evaluate_arrays(
    gt_dir: PathLike,
    predictions: Mapping[str, Mapping[str, Any]],
    split: Optional[PathLike] = None,
    classes: Union[str, Sequence[str], None] = None,
    *,
    dataset: Optional[PathLike] = None,
    on_error: str = "raise",
    **options: Any,
) -> Dict[str, Any]:
    """As :func:`evaluate`, with the detections given as arrays per frame.

    For a training loop that need not write result files. ``predictions``
    maps a frame id (``"000042"``) to a dict laid out as :func:`read_label`
    returns it, with the score: ``type`` (N class names), ``truncated``,
    ``occluded`` (ignored for detections, any value), ``alpha`` (N,),
    ``bbox`` (N, 4) image pixels, ``dimensions`` (N, 3) h w l, ``location``
    (N, 3) x y z, ``rotation_y`` (N,), ``score`` (N,). Rows are matched in
    the order given, as lines of a result file. A frame of the split that
    is absent has no detections.

    Args: as :func:`evaluate`; ``truncated`` and ``occluded`` may be left
    out of each frame's dict.
    """
    if on_error not in _ON_ERROR:
        raise ValueError(f"on_error must be 'raise' or 'warn', not {on_error!r}")
    given = {}
    for fid, det in predictions.items():
        det = dict(det)
        n = len(det.get("type", ()))
        det.setdefault("truncated", np.zeros(n))
        det.setdefault("occluded", np.zeros(n))
        try:
            given[str(fid)] = _label_matrix(det, with_score=True)
        except ValueError as e:
            raise ValueError(f"predictions of frame {fid}: {e}") from None
    gt, opts = _eval_options(gt_dir, split, classes, dataset, options, "evaluate_arrays")
    return _eval_result(_native.evaluate_arrays(gt, given, opts), on_error)


def cache_images(
    root: PathLike,
    split: Optional[PathLike],
    out: PathLike,
    *,
    force: bool = False,
    dataset: Optional[PathLike] = None,
) -> Dict[str, int]:
    """Decode the images of a split once into a cache file for
    ``Dataset(..., image_cache=out)``: ``kitti-prep cache-images ROOT
    --split SPLIT --out OUT`` (the same code and file). ``split=None``:
    every frame. An existing ``out`` is kept unless ``force``; ``out`` may
    not lie in the image folder. ``dataset``: the profile, as for
    :class:`Dataset`.

    Returns:
        ``{"frames": N, "file_bytes": B}``.
    """
    frames, size = _native.cache_images(
        _fspath(root),
        None if split is None else _fspath(split),
        _fspath(out),
        bool(force),
        None if dataset is None else _fspath(dataset),
    )
    return {"frames": int(frames), "file_bytes": int(size)}


# Arrays of the `kitti-prep targets` table that MonoDLE names otherwise.
_RENAMED = {"mask": "mask_2d", "size_3d_residual": "size_3d", "size_3d": "src_size_3d"}
# MonoDLE's (max_objects, 1) arrays.
_COLUMNS = frozenset({"depth", "heading_bin", "heading_res", "depth_eq1"})
# Per-frame arrays, returned in `info`.
_FRAME_ARRAYS = frozenset({"calib", "affine", "augment", "image_size", "num_objects"})


def _torch_worker_seed() -> Optional[int]:
    """The seed torch gave this DataLoader worker, or None outside one (or
    without torch). torch is never imported here: a DataLoader worker has
    it loaded already."""
    torch = sys.modules.get("torch")
    if torch is None:
        return None
    info = torch.utils.data.get_worker_info()
    return None if info is None else int(info.seed)


def _distributed_rank() -> int:
    """This process's rank in a torch.distributed job: the initialised
    process group's, else ``$RANK`` (torchrun sets it, and DataLoader
    workers inherit it), else 0. torch is never imported here."""
    torch = sys.modules.get("torch")
    if torch is not None:
        dist = getattr(torch, "distributed", None)
        if dist is not None and dist.is_available() and dist.is_initialized():
            return int(dist.get_rank())
    try:
        return int(os.environ.get("RANK", "0"))
    except ValueError:
        return 0


class Dataset:
    """The targets of ``kitti-prep targets``, one frame per item, with the
    network input image: a map-style dataset for
    ``torch.utils.data.DataLoader`` with MonoDLE's keys, shapes and dtypes.

    ``ds[i]`` returns ``(image, targets, info)``:

    - ``image``: float32 ``(3, H, W)`` (``resolution`` is ``(W, H)``), the PNG
      warped by MonoDLE's affine (isotropic scale by the width, centred),
      bilinear, black outside, normalised with ImageNet's mean and std; or
      ``None`` with ``load_images=False``.
    - ``targets`` at output resolution ``(W/4, H/4)``, ``M = 50`` slots:
      ``heatmap`` (C, H/4, W/4) float32; ``offset_2d``, ``size_2d``,
      ``offset_3d`` (M, 2) float32 in output cells; ``depth`` (M, 1) the
      label's z; ``size_3d`` (M, 3) h w l minus the class mean size;
      ``src_size_3d`` (M, 3) h w l; ``heading_bin`` (M, 1) int64,
      ``heading_res`` (M, 1) float32; ``cls_ids``, ``indices`` (M,) int64;
      ``mask_2d``, ``mask_3d`` (M,) uint8 (``mask_3d`` 0 on crops under
      ``depth="monodle"``); the paper's ``depth_eq1`` (M, 1);
      the other per-object arrays of ``kitti-prep targets`` under their
      names (``box_2d``, ``rotation_y``, ``alpha``, ``dz_max``, ``tan_beta``,
      ``box_h``, ``depth_v1``, ``depth_v2``, ``depth_exact``, ``geo_case``),
      and with ``maps=True`` the dense maps (``depth_map``, ``dz_map``,
      ``xyz_map``, ``object_map``, ``map_mask``).
    - ``info``: ``img_id`` (int), ``frame`` (str id), ``img_size`` int64
      (W, H) of the original image, ``bbox_downsample_ratio`` float64
      ``img_size / (W/4, H/4)`` as MonoDLE defines it, ``calib`` (3, 4)
      float32 and ``affine`` (2, 3): the sample's calibration (``affine @
      calib`` projects the sample's 3D labels onto the network input),
      ``augment`` (flip, scale, shift x, shift y), ``num_objects``.

    Every array comes from the library's array table, the code that writes
    ``kitti-prep targets``' ``.npy`` files: an item equals frame ``i`` of
    ``kitti-prep targets ROOT --split SPLIT`` with the same options.

    Args:
        root: the dataset root (a folder holding ``training/`` and
            ``ImageSets/``, or one with ``label_2/``, ``calib/``, ``image_2/``).
        split: a split name (``ImageSets/NAME.txt``) or a file of ids.
        resolution: the network input ``(width, height)``, a multiple of 4.
        augment: ``False``; ``True``: every item a fresh draw of MonoDLE's
            sampler (flip with probability 0.5; crop with probability 0.5,
            ``scale = clip(N(0,1) * 0.4 + 1, 0.6, 1.4)``, centre shifted by
            ``size * clip(N(0,1) * 0.1, -0.2, 0.2)``), from the library's
            transform (the one ``targets --augment`` uses); or a dict ``{"flip": bool, "scale": float,
            "shift": (dx, dy)}`` applied to every item (``scale`` the crop
            size over the image size, ``shift`` the crop centre minus the
            image centre in pixels of the original image).
        seed: the augmentation seed outside DataLoader workers; inside one,
            the worker's torch seed (``get_worker_info().seed``) seeds it, so
            a run with the same ``torch.manual_seed`` (or DataLoader
            ``generator``) draws the same samples. In a ``torch.distributed``
            job the rank (of the process group, else ``$RANK``) is mixed in,
            so no two ranks draw the same augmentation; rank 0 draws what a
            single process draws.
        classes: heatmap channels in order; default the profile's (KITTI's:
            Pedestrian, Car, Cyclist).
        boxes: ``"projected"`` (the 2D box of the projected 3D box, as
            fix-boxes) or ``"annotated"``.
        depth: the depth convention of augmented samples (docs/targets.md):
            ``"monodle"`` (depth target ``z * scale``, ``mask_3d`` 0 on crops,
            the calibration unchanged) or ``"geometric"`` (metric z, the
            sample's calibration carries the flip and scale); without
            augmentation both give the same targets.
        maps: also the dense maps.
        load_images: decode and warp the PNGs; with ``False`` targets are
            built from the PNG header or ``image_sizes`` and ``image`` is None.
        image_sizes: a table of per-frame sizes, as the CLI's
            ``--image-sizes`` (e.g. ``image_sizes_derived.tsv``), for frames
            without a PNG.
        image_cache: a file written by ``kitti-prep cache-images ROOT
            --split SPLIT --out FILE``: the split's decoded images, read
            (memory-mapped) instead of decoding the PNGs, the same pixels.
            Every frame is checked against its PNG (size in bytes and
            modification time) when the dataset is made and at every item;
            a changed PNG raises ``ValueError`` naming it, never a stale
            image.
        dataset: the dataset's conventions, as ``--dataset``: a built-in
            profile (``"kitti"``, the default, ``"nuscenes"``, ``"waymo"``,
            ``"kitti360"``, ``"rope3d"``, ``"dair-v2x"``) or a profile file
            (``.toml`` or ``.json``): its folders and extensions, label
            rules, classes, mean sizes and difficulty levels.
        **target_options: every other encoder flag of ``kitti-prep
            targets``, underscores for dashes, checked by the library's
            ``TargetSettings`` as the CLI's are: ``stride``, ``center="3d"|"2d"``,
            ``max_objects``, ``depth_range=(2, 65)``,
            ``mean_size="monodle"|"gupnet"|"none"``,
            ``cell_rounding="floor"|"truncate"``, ``merge_classes``,
            ``keep_unknown_difficulty``, ``clip``, ``near``,
            ``image_size=(W, H)``.

    Raises:
        FileNotFoundError: the root or the size table does not exist;
            from ``ds[i]``: the frame's label, calib or (with images) PNG.
        ValueError: a bad option or split; from ``ds[i]``: a frame whose
            label or calib has errors (named by file, line and field).

    Items are built in Rust with the GIL released. A Dataset pickles by its
    arguments, so ``DataLoader(num_workers=N)`` works with any start method.
    """

    def __init__(
        self,
        root: PathLike,
        split: PathLike,
        resolution: Tuple[int, int] = (1280, 384),
        augment: Union[bool, Mapping[str, Any]] = False,
        seed: int = 0,
        classes: Optional[Sequence[str]] = None,
        boxes: str = "projected",
        depth: str = "monodle",
        maps: bool = False,
        load_images: bool = True,
        image_sizes: Optional[PathLike] = None,
        image_cache: Optional[PathLike] = None,
        dataset: Optional[PathLike] = None,
        **target_options: Any,
    ) -> None:
        self._args: Dict[str, Any] = dict(
            root=root,
            split=split,
            resolution=tuple(resolution),
            augment=augment,
            seed=seed,
            classes=None if classes is None else tuple(classes),
            boxes=boxes,
            depth=depth,
            maps=maps,
            load_images=load_images,
            image_sizes=image_sizes,
            image_cache=image_cache,
            dataset=dataset,
            **target_options,
        )
        if depth not in ("monodle", "geometric"):
            raise ValueError(f"depth must be 'monodle' or 'geometric', not {depth!r}")
        self._params = None if augment is True or augment is False else _augment_params(augment)
        self.augment = augment
        root_s = _fspath(root)
        _need_dir(root_s, "dataset root")
        if image_sizes is not None:
            _need_file(_fspath(image_sizes), "image size table")
        if image_cache is not None:
            if not load_images:
                raise ValueError("image_cache= serves images: it needs load_images=True")
            _need_file(_fspath(image_cache), "image cache")
        options = _option_values(target_options)
        options.update(
            resolution=self._args["resolution"],
            boxes=boxes,
            maps=bool(maps),
            image_sizes=None if image_sizes is None else _fspath(image_sizes),
        )
        if classes is not None:
            options["classes"] = list(classes)
        if dataset is not None:
            options["dataset"] = _fspath(dataset)
        self._native = _native.NativeDataset(
            root_s,
            _fspath(split),
            options,
            bool(load_images),
            depth,
            None if image_cache is None else _fspath(image_cache),
        )
        self.image_cache: Optional[str] = None if image_cache is None else _fspath(image_cache)
        self._rng: Optional[np.random.Generator] = None
        self._rng_key: Optional[Tuple[int, int]] = None
        self.root = root_s
        self.split = _fspath(split)
        self.resolution: Tuple[int, int] = self._args["resolution"]
        self.load_images = bool(load_images)
        self.seed = int(seed)
        #: Frame ids in item order.
        self.ids: Tuple[str, ...] = tuple(self._native.ids)
        #: Heatmap channel names in order.
        self.classes: Tuple[str, ...] = tuple(self._native.classes)
        #: (width, height) of the heatmap.
        self.output_size: Tuple[int, int] = tuple(self._native.output_size)
        #: Mean 3D size (h, w, l) per heatmap channel, metres: what
        #: ``size_3d`` is the residual to.
        self.mean_sizes: Tuple[Tuple[float, float, float], ...] = tuple(
            tuple(m) for m in self._native.mean_sizes
        )
        #: Network input pixels per heatmap cell.
        self.stride: int = int(self._native.stride)

    def __len__(self) -> int:
        return len(self.ids)

    def __repr__(self) -> str:
        return (
            f"kitti_prep.Dataset({self.root!r}, split={self.split!r}, {len(self)} frames, "
            f"resolution={self.resolution}, classes={self.classes})"
        )

    def __getstate__(self) -> Dict[str, Any]:
        # The arguments only: a worker rebuilds the native half and seeds
        # its own generator (see _draw_seed).
        return dict(self._args)

    def _draw_seed(self) -> int:
        """The seed of one random sample: drawn from a generator seeded by
        the DataLoader worker's torch seed (``seed`` outside a worker) and,
        in a distributed job, the rank (every rank seeds torch alike, so
        its workers' seeds would repeat across ranks), made anew when this
        process's key is not the one it was made with (a forked worker
        starts with its parent's state)."""
        seed = _torch_worker_seed()
        seed = self.seed if seed is None else seed
        rank = _distributed_rank()
        key = (seed, rank)
        if self._rng is None or self._rng_key != key:
            # Rank 0 (and a single process) keeps the generator of `seed`.
            self._rng = np.random.default_rng(seed if rank == 0 else [seed, rank])
            self._rng_key = key
        return int(self._rng.integers(0, 2**63))

    def __setstate__(self, state: Dict[str, Any]) -> None:
        self.__init__(**state)  # type: ignore[misc]

    def __getitem__(self, index: int) -> Tuple[Optional[np.ndarray], Dict[str, np.ndarray], Dict[str, Any]]:
        """Item ``index``: ``(image, targets, info)`` (see the class), with
        the dataset's augmentation: none, the fixed parameters, or (with
        ``augment=True``) a fresh draw of MonoDLE's sampler."""
        if self.augment is True:
            return self._item(index, None, self._draw_seed(), 0)
        return self._item(index, self._params, None, 0)

    def sample(
        self,
        index: int,
        augment: Optional[Mapping[str, Any]] = None,
        *,
        seed: Optional[int] = None,
        copy: int = 0,
    ) -> Tuple[Optional[np.ndarray], Dict[str, np.ndarray], Dict[str, Any]]:
        """Item ``index`` as one given sample, whatever the dataset's
        ``augment``: ``augment={"flip": bool, "scale": float, "shift": (dx,
        dy)}`` (missing keys: no flip, scale 1, no shift); or, with ``seed``,
        copy ``copy`` of ``kitti-prep targets --augment N --seed SEED`` (the
        library's seeded MonoDLE sampler, keyed by the frame id); or, with
        neither, no augmentation."""
        params = None if augment is None else _augment_params(augment)
        return self._item(index, params, seed, copy)

    def _item(self, index: Any, params: Optional[tuple], seed: Optional[int], copy: int):
        try:
            i = int(index)
        except TypeError:
            raise TypeError(f"Dataset indices are integers, not {type(index).__name__}") from None
        n = len(self.ids)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"index {index} out of range for {n} frames")
        if seed is not None and not 0 <= int(seed) < 2**64:
            raise ValueError(f"seed must be in [0, 2**64), not {seed}")
        image, arrays, fid = self._native.get(
            i, None if seed is None else int(seed), int(copy), params
        )
        targets: Dict[str, np.ndarray] = {}
        frame: Dict[str, np.ndarray] = {}
        for name, dtype, shape, buf in arrays:
            a = buf.view(np.dtype(dtype).newbyteorder("<")).reshape(shape)
            if name in _FRAME_ARRAYS:
                frame[name] = a
                continue
            if name in _COLUMNS:
                a = a.reshape(-1, 1)
            targets[_RENAMED.get(name, name)] = a
        img_size = frame["image_size"].astype(np.int64)
        info: Dict[str, Any] = {
            "img_id": int(fid) if fid.isdigit() else fid,
            "frame": fid,
            "img_size": img_size,
            "bbox_downsample_ratio": img_size / np.asarray(self.output_size, dtype=np.float64),
            "calib": frame["calib"],
            "affine": frame["affine"],
            "augment": frame["augment"],
            "num_objects": int(frame["num_objects"]),
        }
        return image, targets, info


def _augment_params(augment: Any) -> Tuple[bool, float, Tuple[float, float]]:
    """(flip, scale, shift) of an ``augment`` dict, checked."""
    if not isinstance(augment, Mapping):
        raise TypeError(f"augment must be False, True or a dict of parameters, not {augment!r}")
    unknown = set(augment) - {"flip", "scale", "shift"}
    if unknown:
        raise ValueError(f"augment: unknown keys {sorted(unknown)} (flip, scale, shift)")
    shift = augment.get("shift", (0.0, 0.0))
    try:
        dx, dy = (float(v) for v in shift)
    except (TypeError, ValueError):
        raise ValueError(f"augment: shift must be (dx, dy), not {shift!r}") from None
    return bool(augment.get("flip", False)), float(augment.get("scale", 1.0)), (dx, dy)

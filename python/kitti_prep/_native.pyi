# Stubs of the Rust extension (python/src/lib.rs). The public, documented API
# is kitti_prep/__init__.py; these are its private building blocks.
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

__version__: str

def read_label(
    path: str, results: bool = ..., image_size: Optional[Tuple[int, int]] = ...
) -> Tuple[Dict[str, Any], List[str]]: ...
def read_calib(path: str) -> Tuple[Dict[str, np.ndarray], List[str]]: ...
def projected_boxes(
    types: List[str],
    values: np.ndarray,
    lines: List[int],
    p2: List[float],
    image_size: Tuple[int, int],
    clip: str,
    near: float,
    projection: str,
) -> Dict[str, Any]: ...
def evaluate(gt: str, pred: str, options: Dict[str, Any]) -> Tuple[str, List[str], List[str], int]: ...
def evaluate_arrays(
    gt: str, predictions: Dict[str, Tuple[List[str], np.ndarray]], options: Dict[str, Any]
) -> Tuple[str, List[str], List[str], int]: ...

class NativeDataset:
    def __init__(
        self,
        root: str,
        split: str,
        options: Dict[str, Any],
        load_images: bool,
        convention: str,
        image_cache: Optional[str] = None,
    ) -> None: ...
    def __len__(self) -> int: ...
    @property
    def ids(self) -> List[str]: ...
    @property
    def classes(self) -> List[str]: ...
    @property
    def output_size(self) -> Tuple[int, int]: ...
    @property
    def mean_sizes(self) -> List[Tuple[float, float, float]]: ...
    @property
    def stride(self) -> int: ...
    def get(
        self, i: int
    ) -> Tuple[Optional[np.ndarray], List[Tuple[str, str, List[int], np.ndarray]], str]: ...
def cache_images(root: str, split: Optional[str], out: str, force: bool = ...) -> Tuple[int, int]: ...

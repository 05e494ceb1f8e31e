"""Shared fixtures: the repository's fixture data, the shared KITTI data and
the kitti-prep binary whose output the package must equal.

- The shared data is ``../shared/kitti`` beside the repository (or
  ``$KITTI_PREP_SHARED``); tests that need it skip without it, and fail
  instead when ``KITTI_PREP_REQUIRE_SHARED=1``, as in CI.
- The binary is ``$KITTI_PREP_BIN``, else ``$CARGO_TARGET_DIR/release/kitti-prep``
  (then ``debug``), else ``target/release/kitti-prep`` in the repository,
  else ``kitti-prep`` on PATH; without one the parity tests skip (fail with
  ``KITTI_PREP_REQUIRE_SHARED=1``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "fixtures" / "kitti"
REQUIRED = os.environ.get("KITTI_PREP_REQUIRE_SHARED") == "1"


def _missing(what: str):
    if REQUIRED:
        pytest.fail(f"{what} (KITTI_PREP_REQUIRE_SHARED=1)")
    pytest.skip(what)


@pytest.fixture(scope="session")
def shared() -> Path:
    root = Path(os.environ.get("KITTI_PREP_SHARED", REPO.parent / "shared" / "kitti"))
    if not (root / "training" / "label_2").is_dir():
        _missing(f"no shared KITTI data at {root}")
    return root


@pytest.fixture(scope="session")
def cli() -> Path:
    candidates = []
    if os.environ.get("KITTI_PREP_BIN"):
        candidates.append(Path(os.environ["KITTI_PREP_BIN"]))
    target = os.environ.get("CARGO_TARGET_DIR")
    for base in ([Path(target)] if target else []) + [REPO / "target"]:
        candidates += [base / "release" / "kitti-prep", base / "debug" / "kitti-prep"]
    on_path = shutil.which("kitti-prep")
    if on_path:
        candidates.append(Path(on_path))
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    _missing("no kitti-prep binary (build it with cargo build --release, or set KITTI_PREP_BIN)")


def run_cli(cli: Path, *args: str, ok=(0,)) -> subprocess.CompletedProcess:
    p = subprocess.run([str(cli), *map(str, args)], capture_output=True, text=True)
    assert p.returncode in ok, f"kitti-prep {' '.join(map(str, args))}: exit {p.returncode}\n{p.stderr}"
    return p


def cli_json(cli: Path, *args: str) -> dict:
    return json.loads(run_cli(cli, *args, ok=(0, 1)).stdout)

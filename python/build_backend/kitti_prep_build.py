"""The package's PEP 517 build backend: maturin's, after one check.

maturin compiles the Rust extension with cargo. Without cargo on PATH it
would try to download a Rust toolchain itself (its ``puccinialin``
helper); instead the build stops here with one line saying what to
install. Everything else is maturin's own hooks, unchanged.
"""

import os
import shutil
import sys

import maturin
from maturin import build_sdist, get_requires_for_build_sdist  # noqa: F401

MESSAGE = (
    "kitti_prep: building it needs a Rust toolchain (cargo 1.85 or newer) on PATH, "
    "and there is none: install one from https://rustup.rs "
    "(curl --proto '=https' --tlsv1.2 -sSf https://sh.rustup.rs | sh), then run pip again"
)


def _need_cargo():
    if shutil.which(os.environ.get("CARGO", "cargo")) is None:
        sys.stderr.write(MESSAGE + "\n")
        sys.stderr.flush()
        raise SystemExit(1)


def get_requires_for_build_wheel(config_settings=None):
    _need_cargo()
    return maturin.get_requires_for_build_wheel(config_settings)


def get_requires_for_build_editable(config_settings=None):
    _need_cargo()
    return maturin.get_requires_for_build_editable(config_settings)


def prepare_metadata_for_build_wheel(metadata_directory, config_settings=None):
    _need_cargo()
    return maturin.prepare_metadata_for_build_wheel(metadata_directory, config_settings)


def prepare_metadata_for_build_editable(metadata_directory, config_settings=None):
    _need_cargo()
    return maturin.prepare_metadata_for_build_editable(metadata_directory, config_settings)


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    _need_cargo()
    return maturin.build_wheel(wheel_directory, config_settings, metadata_directory)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    _need_cargo()
    return maturin.build_editable(wheel_directory, config_settings, metadata_directory)

"""The package's build backend: without cargo, one line saying what to
install (python/build_backend/kitti_prep_build.py)."""

from __future__ import annotations

import subprocess
import sys

from conftest import REPO


def test_a_build_without_cargo_stops_with_one_line(tmp_path):
    # maturin itself is a stub here: the check runs before any of its hooks.
    stub = tmp_path / "maturin"
    stub.mkdir()
    (stub / "__init__.py").write_text(
        "def build_sdist(*a, **k): raise AssertionError\n"
        "def get_requires_for_build_sdist(*a, **k): return []\n"
        "def get_requires_for_build_wheel(*a, **k): raise AssertionError('maturin was called')\n")
    env = {"PATH": str(tmp_path), "PYTHONPATH": f"{REPO / 'python' / 'build_backend'}:{tmp_path}"}
    for hook in ("get_requires_for_build_wheel()", "build_wheel('out')",
                 "prepare_metadata_for_build_wheel('out')"):
        p = subprocess.run([sys.executable, "-c", f"import kitti_prep_build as b; b.{hook}"],
                           env=env, capture_output=True, text=True)
        assert p.returncode == 1, (hook, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1, lines
        assert lines[0].startswith("kitti_prep: building it needs a Rust toolchain (cargo")
        assert "https://rustup.rs" in lines[0]
    # With cargo on PATH the hooks are maturin's.
    (tmp_path / "cargo").write_text("#!/bin/sh\n")
    (tmp_path / "cargo").chmod(0o755)
    p = subprocess.run([sys.executable, "-c", "import kitti_prep_build as b; b.get_requires_for_build_wheel()"],
                       env=env, capture_output=True, text=True)
    assert "maturin was called" in p.stderr

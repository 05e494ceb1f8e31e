"""The training-loop example of docs/python.md runs as written."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from conftest import REPO


def test_the_training_loop_example_runs_as_written():
    pytest.importorskip("torch", reason="torch is not installed: the docs example needs it")
    text = (REPO / "docs" / "python.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert "kitti_prep.Dataset" in code and "kitti_prep.evaluate" in code
    lines = [l for l in code.splitlines() if l.strip()]
    assert len(lines) <= 26, len(lines)
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    out = p.stdout.splitlines()
    assert len(out) == 2 and out[1].startswith("1 "), p.stdout

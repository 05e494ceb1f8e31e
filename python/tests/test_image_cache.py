"""Dataset(image_cache=...) against the PNGs: kitti-prep cache-images'
file serves the same images, a changed PNG is refused, a bad file raises."""

from __future__ import annotations

import json
import os
import shutil
import struct

import numpy as np
import pytest

import kitti_prep
from conftest import FIXTURES, run_cli


def cache_of(root, split, out, force=False):
    """The package's cache_images (the command's code)."""
    info = kitti_prep.cache_images(root, split, out, force=force)
    assert info["file_bytes"] == out.stat().st_size
    return out


def copy_root(tmp_path):
    root = tmp_path / "kitti"
    shutil.copytree(FIXTURES, root)
    return root


def test_cached_items_equal_decoded_items_and_the_layout_is_as_documented(tmp_path):
    cache = cache_of(FIXTURES, "trainval", tmp_path / "trainval.kpimg")
    plain = kitti_prep.Dataset(FIXTURES, "trainval")
    cached = kitti_prep.Dataset(FIXTURES, "trainval", image_cache=cache)
    assert cached.image_cache == str(cache)
    for i in range(len(plain)):
        for params in (None, {"flip": True, "scale": 0.8, "shift": (40.0, -10.0)}):
            a, ta, _ = plain.sample(i, params)
            b, tb, _ = cached.sample(i, params)
            assert a.dtype == np.float32 and np.array_equal(a, b), (i, params)
            for k in ta:
                assert np.array_equal(ta[k], tb[k]), k
    # The layout of docs/formats.md, read independently.
    data = cache.read_bytes()
    assert data[:8] == b"KPIMGC\x00\x01"
    version, n = struct.unpack_from("<II", data, 8)
    m_at, m_len, data_at, file_len = struct.unpack_from("<QQQQ", data, 16)
    assert (version, n, file_len) == (1, 6, len(data))
    assert m_at == 64 + 24 * n and data_at % 4096 == 0 and m_at + m_len <= data_at
    manifest = json.loads(data[m_at:m_at + m_len])
    assert [f["id"] for f in manifest["frames"]] == list(plain.ids)
    end = data_at
    for k, rec in enumerate(manifest["frames"]):
        off, w, h, length = struct.unpack_from("<QIIQ", data, 64 + 24 * k)
        png = FIXTURES / "training" / "image_2" / f"{rec['id']}.png"
        assert (w, h) == (rec["width"], rec["height"]) and length == 3 * w * h
        assert off >= end and off % 64 == 0
        assert rec["source_bytes"] == png.stat().st_size
        assert rec["source_mtime_ns"] == png.stat().st_mtime_ns
        # The PNG's IHDR size.
        assert struct.unpack(">II", png.read_bytes()[16:24]) == (w, h)
        end = off + length
        # A frame's pixels are not blank: the image, row-major RGB.
        px = np.frombuffer(data, np.uint8, length, off).reshape(h, w, 3)
        assert px.std() > 10
    # Random augmentation from the cache draws the same samples too.
    r1 = kitti_prep.Dataset(FIXTURES, "trainval", augment=True, seed=3)
    r2 = kitti_prep.Dataset(FIXTURES, "trainval", augment=True, seed=3, image_cache=cache)
    for i in range(len(r1)):
        assert np.array_equal(r1[i][0], r2[i][0])


def test_a_touched_or_changed_png_is_refused(tmp_path):
    root = copy_root(tmp_path)
    cache = cache_of(root, "trainval", tmp_path / "c.kpimg")
    ds = kitti_prep.Dataset(root, "trainval", image_cache=cache)
    ds[2]
    png = root / "training" / "image_2" / "000002.png"
    st = png.stat()
    os.utime(png, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    with pytest.raises(ValueError, match=r"000002\.png: changed since .* refused rather than served stale"):
        ds[2]
    ds[1]  # the other frames are still served
    with pytest.raises(ValueError, match=r"000002\.png: changed since"):
        kitti_prep.Dataset(root, "trainval", image_cache=cache)
    # Another image under the same name, its mtime put back: the size differs.
    shutil.copy(FIXTURES / "training" / "image_2" / "000004.png", png)
    os.utime(png, ns=(st.st_atime_ns, st.st_mtime_ns))
    with pytest.raises(ValueError, match="changed since"):
        ds[2]
    # Written anew, it serves the new image.
    with pytest.raises(ValueError, match="exists"):
        cache_of(root, "trainval", tmp_path / "c.kpimg")
    cache_of(root, "trainval", tmp_path / "c.kpimg", force=True)
    fresh = kitti_prep.Dataset(root, "trainval", image_cache=cache)
    assert np.array_equal(fresh[2][0], kitti_prep.Dataset(root, "trainval")[2][0])


def test_bad_cache_files_raise_clearly(tmp_path):
    cache = cache_of(FIXTURES, "trainval", tmp_path / "c.kpimg")
    with pytest.raises(FileNotFoundError):
        kitti_prep.Dataset(FIXTURES, "trainval", image_cache=tmp_path / "none.kpimg")
    cut = tmp_path / "cut.kpimg"
    cut.write_bytes(cache.read_bytes()[:-100])
    with pytest.raises(ValueError, match=r"cut\.kpimg: not a usable kitti-prep image cache: .*cut short"):
        kitti_prep.Dataset(FIXTURES, "trainval", image_cache=cut)
    junk = tmp_path / "junk.kpimg"
    junk.write_bytes(b"\x89PNG" + b"\0" * 100)
    with pytest.raises(ValueError, match="magic"):
        kitti_prep.Dataset(FIXTURES, "trainval", image_cache=junk)
    # A cache of another split lacks frames of this one.
    ids = tmp_path / "two.txt"
    ids.write_text("000000\n000001\n")
    small = cache_of(FIXTURES, str(ids), tmp_path / "two.kpimg")
    with pytest.raises(ValueError, match="frame 000002 is not in the image cache"):
        kitti_prep.Dataset(FIXTURES, "trainval", image_cache=small)
    with pytest.raises(ValueError, match="inside the input"):
        kitti_prep.cache_images(FIXTURES, "trainval", FIXTURES / "training" / "image_2" / "x.kpimg")
    with pytest.raises(ValueError, match="load_images=True"):
        kitti_prep.Dataset(FIXTURES, "trainval", image_cache=cache, load_images=False)


def test_the_command_guards_its_output(cli, tmp_path):
    root = copy_root(tmp_path)
    inside = root / "training" / "image_2" / "c.kpimg"
    p = run_cli(cli, "cache-images", root, "--split", "trainval", "--out", inside, ok=(2,))
    assert "inside the input" in p.stderr and not inside.exists()
    out = tmp_path / "c.kpimg"
    run_cli(cli, "cache-images", root, "--split", "trainval", "--out", out)
    p = run_cli(cli, "cache-images", root, "--split", "trainval", "--out", out, ok=(2,))
    assert "exists" in p.stderr
    (root / "training" / "image_2" / "000005.png").unlink()
    p = run_cli(cli, "cache-images", root, "--split", "trainval", "--out", tmp_path / "d.kpimg",
                ok=(2,))
    assert "000005.png: no image for frame 000005" in p.stderr
    assert not (tmp_path / "d.kpimg").exists()
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".d.kpimg")]
    p = run_cli(cli, "cache-images", FIXTURES, "--split", "trainval", "--out", tmp_path / "e.kpimg",
                "--format", "json")
    doc = json.loads(p.stdout)
    assert doc["frames"] == 6 and doc["file_bytes"] == (tmp_path / "e.kpimg").stat().st_size

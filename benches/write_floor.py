#!/usr/bin/env python3
"""The kernel's floor under any fix-boxes run: create the same files with
the same bytes and nothing else.

usage: write_floor.py SRC_DIR OUT_DIR [--atomic]

Reads every file of SRC_DIR (a `fix-boxes --out` folder) into memory first,
then times only creating OUT_DIR/<name> for each with one write: plain
create-write-close, or with --atomic a temporary name renamed into place (what
kitti-prep's guarantee costs when done the portable way). OUT_DIR must not
exist. Prints the seconds to standard output.
"""
import os
import sys
import time


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    atomic = "--atomic" in sys.argv
    src, out = args
    files = []
    for name in sorted(os.listdir(src)):
        with open(os.path.join(src, name), "rb") as f:
            files.append((name, f.read()))
    os.mkdir(out)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
    t0 = time.perf_counter()
    for name, data in files:
        path = os.path.join(out, name)
        tmp = path + ".tmp" if atomic else path
        fd = os.open(tmp, flags, 0o644)
        os.write(fd, data)
        os.close(fd)
        if atomic:
            os.rename(tmp, path)
    dt = time.perf_counter() - t0
    print(f"{dt:.3f}")


if __name__ == "__main__":
    main()

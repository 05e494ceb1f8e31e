#!/usr/bin/env bash
# The speed check of `kitti-prep submit` (docs/benchmarks.md, "submit"):
# 7518 result files of 20 detections each (the test set's size), checked
# and zipped, five times; then `validate --results` (the checks alone).
#
# usage: benches/submit_bench.sh PATH/TO/release/kitti-prep [WORK_DIR]
set -euo pipefail
bin=$1
work=${2:-/tmp/kitti-prep-submit-bench}
mkdir -p "$work/results"
# The files of tests/it/submit.rs's round-trip test: boxes and scores vary
# with the line's number k.
python3 - "$work/results" <<'PY'
import os, sys
out = sys.argv[1]
def line(k):
    x1 = 10.0 + (k % 50) * 10.0
    cls = ["Car", "Pedestrian", "Cyclist"][k % 3]
    return "%s -1 -1 0.30 %.2f 150.00 %.2f 210.00 1.50 1.60 3.90 1.00 1.70 20.00 0.40 %.4f\n" % (
        cls, x1, x1 + 60.0, (k % 97) / 97.0)
for i in range(7518):
    with open(os.path.join(out, "%06d.txt" % i), "w") as f:
        f.write("".join(line(i * 20 + j) for j in range(20)))
PY
uptime
for i in 1 2 3 4 5; do
    rm -f "$work/out.zip"
    /usr/bin/time -f "submit: %e s wall, %U s user, %S s system, %M KB" \
        "$bin" submit "$work/results" --out "$work/out.zip" >/dev/null
done
ls -l "$work/out.zip"
for i in 1 2 3; do
    /usr/bin/time -f "validate --results: %e s wall, %U s user, %S s system" \
        "$bin" validate --results "$work/results" >/dev/null
done

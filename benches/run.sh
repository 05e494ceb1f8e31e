#!/usr/bin/env bash
# Reproducible benchmarks of kitti-prep on the full shared KITTI data.
# usage: benches/run.sh [SHARED_KITTI] [PYTHON_WITH_NUMPY]
# Prints one line per measurement (best and median of 5 runs, warm cache).
set -euo pipefail
cd "$(dirname "$0")/.."
KITTI="${1:-../shared/kitti}"
PY="${2:-python3}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/kitti-prep/target}"
cargo build --release --quiet --bin kitti-prep --example projection_bench
BIN="$CARGO_TARGET_DIR/release/kitti-prep"
SIZES="--image-sizes $KITTI/image_sizes_derived.tsv"
OUT="$(mktemp -d)"
trap 'rm -rf "$OUT"' EXIT

# summarise NAME: best and median of the times (seconds) on stdin.
summarise() {
    sort -g | awk -v n="$1" '{a[NR]=$1} END {printf "%-40s best %.3f s  median %.3f s\n", n, a[1], a[int((NR+1)/2)]}'
}

# time_runs NAME PREP CMD...: PREP runs before each timed run (untimed).
time_runs() {
    local name="$1" prep="$2"; shift 2
    local times=()
    for _ in 1 2 3 4 5; do
        eval "$prep"
        local t0 t1
        t0=$(date +%s.%N)
        "$@" >/dev/null 2>&1
        t1=$(date +%s.%N)
        times+=("$(echo "$t1 - $t0" | bc)")
    done
    printf '%s\n' "${times[@]}" | summarise "$name"
}

echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), $(uname -r)"
"$BIN" validate "$KITTI" $SIZES >/dev/null  # warm the page cache
time_runs "validate (7481 frames)" ":" "$BIN" validate "$KITTI" $SIZES
time_runs "fix-boxes (7481 frames, fresh out)" "rm -rf $OUT/fix" "$BIN" fix-boxes "$KITTI" --out "$OUT/fix" -q $SIZES
time_runs "python reference (7481 frames)" "rm -rf $OUT/py" "$PY" benches/fix_boxes_reference.py "$KITTI" "$OUT/py" $SIZES
# The floor under both: creating the same 7481 files with the same bytes
# (those of the last timed fix-boxes run, still in $OUT/fix).
for mode in plain atomic; do
    flag=(); [ "$mode" = atomic ] && flag=(--atomic)
    for _ in 1 2 3 4 5; do
        rm -rf "$OUT/floor"
        "$PY" benches/write_floor.py "$OUT/fix" "$OUT/floor" "${flag[@]}"
    done | summarise "file creation floor ($mode)"
done
rm -rf "$OUT/floor"
"$CARGO_TARGET_DIR/release/examples/projection_bench" "$KITTI" "$KITTI/image_sizes_derived.tsv"
"$PY" benches/fix_boxes_reference.py "$KITTI" "$OUT/unused" $SIZES --project-only
time_runs "targets train (3712 frames)" "rm -rf $OUT/tg" "$BIN" targets "$KITTI" --split train --out "$OUT/tg" $SIZES
time_runs "targets train --maps" "rm -rf $OUT/tg" "$BIN" targets "$KITTI" --split train --out "$OUT/tg" $SIZES --maps
rm -rf "$OUT/tg"
/usr/bin/time -f "targets train --maps peak RSS: %M KB" "$BIN" targets "$KITTI" --split train --out "$OUT/tg" $SIZES --maps 2>&1 >/dev/null | tail -1
echo "machine load after: $(cut -d' ' -f1-3 /proc/loadavg)"

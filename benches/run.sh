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
    printf '%s\n' "${times[@]}" | sort -g | awk -v n="$name" '{a[NR]=$1} END {printf "%-40s best %.3f s  median %.3f s\n", n, a[1], a[3]}'
}

echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), $(uname -r)"
"$BIN" validate "$KITTI" $SIZES >/dev/null  # warm the page cache
time_runs "validate (7481 frames)" ":" "$BIN" validate "$KITTI" $SIZES
time_runs "fix-boxes (7481 frames, fresh out)" "rm -rf $OUT/fix" "$BIN" fix-boxes "$KITTI" --out "$OUT/fix" -q $SIZES
time_runs "python reference (7481 frames)" "rm -rf $OUT/py" "$PY" benches/fix_boxes_reference.py "$KITTI" "$OUT/py" $SIZES
# The floor under both: creating the same 7481 files with the same bytes.
"$BIN" fix-boxes "$KITTI" --out "$OUT/fix" -q $SIZES >/dev/null 2>&1 || true
for mode in plain atomic; do
    floor=()
    for _ in 1 2 3 4 5; do
        rm -rf "$OUT/floor"
        floor+=("$("$PY" benches/write_floor.py "$OUT/fix" "$OUT/floor" --$mode)")
    done
    printf '%s\n' "${floor[@]}" | sort -g | awk -v n="file creation floor ($mode)" '{a[NR]=$1} END {printf "%-40s best %.3f s  median %.3f s\n", n, a[1], a[3]}'
done
rm -rf "$OUT/floor"
"$CARGO_TARGET_DIR/release/examples/projection_bench" "$KITTI" "$KITTI/image_sizes_derived.tsv"
"$PY" benches/fix_boxes_reference.py "$KITTI" "$OUT/unused" $SIZES --project-only
time_runs "targets train (3712 frames)" "rm -rf $OUT/tg" "$BIN" targets "$KITTI" --split train --out "$OUT/tg" $SIZES
time_runs "targets train --maps" "rm -rf $OUT/tg" "$BIN" targets "$KITTI" --split train --out "$OUT/tg" $SIZES --maps
rm -rf "$OUT/tg"
/usr/bin/time -f "targets train --maps peak RSS: %M KB" "$BIN" targets "$KITTI" --split train --out "$OUT/tg" $SIZES --maps 2>&1 >/dev/null | tail -1
echo "machine load after: $(cut -d' ' -f1-3 /proc/loadavg)"

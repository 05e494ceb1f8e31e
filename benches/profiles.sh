#!/usr/bin/env bash
# Per-frame time of validate, fix-boxes and targets under each built-in
# profile against kitti on the same frames (docs/benchmarks.md, "Dataset
# profiles"):
#
#     benches/profiles.sh ../shared/kitti [RUNS]
#
# Writes the shared labels in each profile's dialect (benches/dialect_roots.py),
# builds the release binary, and prints the best and median of RUNS
# (default 5) wall times of each command on each root, with the load
# average before and after.
set -euo pipefail
SHARED=$(cd "$1" && pwd)
RUNS=${2:-5}
cd "$(dirname "$0")/.."
cargo build --release --quiet --bin kitti-prep
BIN=${CARGO_TARGET_DIR:-target}/release/kitti-prep
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
python3 benches/dialect_roots.py "$SHARED/training" "$WORK/roots" > /dev/null
SIZES="$SHARED/image_sizes_derived.tsv"
TRAIN="$SHARED/ImageSets/train.txt"
# "best/median" of the times on stdin.
stats() { sort -n | awk '{a[NR]=$1} END {printf "%.3f/%.3f", a[1], a[int((NR+1)/2)]}'; }
timed() {
    for _ in $(seq "$RUNS"); do
        rm -rf "$WORK/out"
        local t0 t1
        t0=$(date +%s.%N)
        "$@" > /dev/null 2>&1 || true
        t1=$(date +%s.%N)
        echo "$t1 - $t0" | bc
    done | stats
}
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%-10s %14s %14s %14s\n' profile validate fix-boxes targets
for name in kitti nuscenes waymo kitti360 rope3d dair-v2x; do
    if [ "$name" = kitti ]; then root="$SHARED"; else root="$WORK/roots/$name"; fi
    v=$(timed "$BIN" validate "$root" --dataset "$name" --image-sizes "$SIZES")
    f=$(timed "$BIN" fix-boxes "$root" --dataset "$name" --image-sizes "$SIZES" --out "$WORK/out" -q)
    t=$(timed "$BIN" targets "$root" --dataset "$name" --image-sizes "$SIZES" --split "$TRAIN" --out "$WORK/out")
    printf '%-10s %14s %14s %14s\n' "$name" "$v" "$f" "$t"
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"

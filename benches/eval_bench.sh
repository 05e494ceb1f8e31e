#!/usr/bin/env bash
# Wall time of `kitti-prep eval` on the full val split, three classes, all
# metrics, both IoUs and both samplings, and of the official devkit on the
# same input right after it (same machine, same page cache).
#
# usage: benches/eval_bench.sh KITTI_PREP DEVKIT_BIN PRED_DIR [RUNS]
#   KITTI_PREP  release binary (target/release/kitti-prep)
#   DEVKIT_BIN  devkit built under /tmp with its I/O adapted to
#               GT_DIR RESULT_DIR SPLIT_FILE OUT_DIR (see docs/eval.md)
#   PRED_DIR    result folder
set -euo pipefail
bin=$1; devkit=$2; pred=$3; runs=${4:-5}
gt=../shared/kitti/training/label_2
split=../shared/kitti/ImageSets/val.txt
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

wall() { /usr/bin/time -f %e "$@" 2>&1 >/dev/null | tail -1; }

"$bin" eval --gt "$gt" --pred "$pred" --split "$split" --format json >/dev/null # warm the cache
times=()
for _ in $(seq "$runs"); do
  times+=("$(wall "$bin" eval --gt "$gt" --pred "$pred" --split "$split" --format json)")
done
ours=$(printf '%s\n' "${times[@]}" | sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}')
echo "kitti-prep eval: runs ${times[*]} s, median $ours s"
dk=$(wall "$devkit" "$gt" "$pred" "$split" "$out")
echo "devkit: $dk s"
awk -v a="$dk" -v b="$ours" 'BEGIN {printf "ratio devkit / kitti-prep: %.1fx\n", a / b}'

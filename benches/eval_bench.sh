#!/usr/bin/env bash
# Wall and CPU time of `kitti-prep eval` on the full val split (three
# classes, 2D / AOS / BEV / 3D, both IoUs, AP|R40 and AP|R11), then of the
# official devkit on the same input right after it (same machine, same page
# cache). The devkit computes one IoU set and one sampling per run; the
# ratio is against that single run (kitti-prep does four times the work).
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

# "wall cpu" in seconds (cpu = user + system).
measure() { /usr/bin/time -f '%e %U %S' "$@" 2>&1 >/dev/null | tail -1 | awk '{printf "%s %.2f\n", $1, $2 + $3}'; }
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }

"$bin" eval --gt "$gt" --pred "$pred" --split "$split" --format json >/dev/null # warm the cache
walls=(); cpus=()
for _ in $(seq "$runs"); do
  read -r w c < <(measure "$bin" eval --gt "$gt" --pred "$pred" --split "$split" --format json)
  walls+=("$w"); cpus+=("$c")
done
ours=$(printf '%s\n' "${walls[@]}" | median)
ours_cpu=$(printf '%s\n' "${cpus[@]}" | median)
echo "kitti-prep eval: wall ${walls[*]} s (median $ours), cpu median $ours_cpu s"
read -r dk dk_cpu < <(measure "$devkit" "$gt" "$pred" "$split" "$out")
echo "devkit: wall $dk s, cpu $dk_cpu s"
awk -v a="$dk" -v b="$ours" -v c="$dk_cpu" -v d="$ours_cpu" \
  'BEGIN {printf "ratio devkit / kitti-prep: wall %.1fx, cpu %.1fx\n", a / b, c / d}'

#!/usr/bin/env bash
# Wall and CPU time of `kitti-prep depth-eval` and `kitti-prep eval
# --oracle` / `--depth-ranges` on the full val split (docs/depth_eval.md),
# each after one warm-up run, with the plain `eval` beside them for scale.
#
# usage: benches/depth_eval_bench.sh KITTI_PREP PRED_DIR [RUNS]
#   KITTI_PREP  release binary (target/release/kitti-prep)
#   PRED_DIR    result folder (../shared/kitti/predictions/pointgnn_car_val)
set -euo pipefail
bin=$1; pred=$2; runs=${3:-7}
gt=../shared/kitti/training/label_2

# "wall cpu" in seconds (cpu = user + system).
measure() { /usr/bin/time -f '%e %U %S' "$@" 2>&1 >/dev/null | tail -1 | awk '{printf "%s %.2f\n", $1, $2 + $3}'; }
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }

bench() {
  local name=$1; shift
  "$bin" "$@" >/dev/null 2>&1 # warm the cache
  local walls=() cpus=() w c
  for _ in $(seq "$runs"); do
    read -r w c < <(measure "$bin" "$@")
    walls+=("$w"); cpus+=("$c")
  done
  echo "$name: wall ${walls[*]} s (median $(printf '%s\n' "${walls[@]}" | median)), cpu median $(printf '%s\n' "${cpus[@]}" | median) s"
}

echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
common=(--gt "$gt" --pred "$pred" --split val --format json)
bench "depth-eval, Car" depth-eval "${common[@]}" --classes Car
bench "depth-eval, 3 classes" depth-eval "${common[@]}"
bench "eval, Car" eval "${common[@]}" --classes Car
bench "eval --oracle depth,dims, Car" eval "${common[@]}" --classes Car --oracle depth,dims
bench "eval --oracle depth,dims, 3 classes" eval "${common[@]}" --oracle depth,dims
bench "eval --depth-ranges 0-15,0-30, Car" eval "${common[@]}" --classes Car --depth-ranges 0-15,0-30
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"

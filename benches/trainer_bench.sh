#!/usr/bin/env bash
# kitti-train speed on this machine: milliseconds per training step at
# 1280x384 with batch 2 (default width 32; the geometry module on and off),
# and images per second of predict, on the six fixture frames.
#
#   cargo build --release -p kitti-prep -p kitti-train
#   benches/trainer_bench.sh target/release     # or $CARGO_TARGET_DIR/release
#   FIT_FLAGS=--cuda benches/trainer_bench.sh target/release   # on the GPU (a --features cuda build)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN="${1:-target/release}"
STEPS="${STEPS:-6}"
W="$(mktemp -d)"
trap 'rm -rf "$W"' EXIT
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
"$BIN/kitti-prep" targets fixtures/kitti --split trainval --out "$W/targets"
for geo in full none; do
    echo "fit --geo $geo, batch 2, $STEPS steps:"
    "$BIN/kitti-train" fit --targets "$W/targets/trainval" --images fixtures/kitti \
        --out "$W/run_$geo" --batch 2 --max-steps "$STEPS" --geo "$geo" ${FIT_FLAGS:-} 2>&1 | tail -1
done
for i in 1 2 3; do
    "$BIN/kitti-train" predict --ckpt "$W/run_full/model.safetensors" --root fixtures/kitti \
        --split trainval --out "$W/pred" ${FIT_FLAGS:-} 2>&1 | tail -1
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"

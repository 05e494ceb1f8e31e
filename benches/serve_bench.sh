#!/usr/bin/env bash
# kitti-prep serve on the full shared data: the time to read trainval's
# labels and the val detections, the answer times of filters, sorts and
# frame pictures (curl, best of 5), and the resident memory.
#
#   benches/serve_bench.sh BIN ../shared/kitti
set -euo pipefail
BIN=${1:?the kitti-prep binary}
ROOT=${2:?the shared KITTI root}
PRED="$ROOT/predictions/pointgnn_car_val"
OUT=$(mktemp)
echo "load before: $(uptime)"
"$BIN" serve "$ROOT" --split trainval --pred "$PRED" \
    --image-sizes "$ROOT/image_sizes_derived.tsv" --port 0 --stop-after 300 >"$OUT" 2>/dev/null &
PID=$!
trap 'kill $PID 2>/dev/null || true; rm -f "$OUT"' EXIT
for _ in $(seq 600); do
    grep -q http "$OUT" && break
    sleep 0.1
done
head -1 "$OUT"
URL=$(grep -o 'http://[0-9.:]*' "$OUT" | head -1)
best() {
    local b=999
    for _ in 1 2 3 4 5; do
        t=$(curl -s -o /dev/null -w '%{time_total}' "$URL$1")
        b=$(python3 -c "print(min($b, $t))")
    done
    printf '%-90s %6.1f ms\n' "$1" "$(python3 -c "print($b * 1000)")"
}
best "/"
best "/static/app.js"
best "/api/meta"
best "/api/objects"
best "/api/objects?class=Car&depth=40-inf&sort=-score&page=0&size=100"
best "/api/objects?source=pointgnn_car_val&status=fp&score=0.5-inf&sort=-score"
best "/api/objects?sort=-repair_shift"
best "/api/objects?sort=frame&size=1000"
best "/api/objects?source=gt&difficulty=moderate&repair_shift=5-inf&depth=40-inf"
best "/api/objects?source=gt&vs=pointgnn_car_val&metric=3d&status=fn&sort=-depth"
best "/api/nav?source=pointgnn_car_val&sort=-score&at=500"
best "/api/frame/000006"
best "/img/frame/000006.png"
best "/img/frame/000006.png?pred=pointgnn_car_val&bev=1"
best "/img/frame/000001.png?pred=pointgnn_car_val&bev=1"
best "/img/frame/000001.png?augment=flip,scale=0.8"
best "/api/summary"
echo "resident memory: $(grep VmRSS /proc/$PID/status) (peak $(grep VmHWM /proc/$PID/status | awk '{print $2, $3}'))"
echo "load after: $(uptime)"

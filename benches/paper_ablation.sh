#!/usr/bin/env bash
# The seed paper's ablation tables end to end: for every row, kitti-prep
# targets (heatmap centre and 2D box source of the row), kitti-train fit
# (depth loss and depth branch of the row), kitti-train predict on the
# validation split, kitti-prep eval; then the tables in the paper's layout
# (Car AP|R40, 3D and BEV, easy / moderate / hard), with the paper's own
# figures under each row.
#
#   benches/paper_ablation.sh IMAGES_ROOT        # KITTI root: training/{image_2,label_2,calib}, ImageSets/
#
# Tables reproduced (rows one flag apart):
#   enhanced baseline:  Original baseline (L1 depth, 2D box centre, annotated boxes)
#                       + Uncertainty (--depth-loss laplacian), + Center3d (targets --center 3d),
#                       + Projected box (targets --boxes projected) = Enhanced baseline
#   variants:           Baseline (--geo none), + 3D-CAT (cat3d), + Geo-SV1 (v1), + Geo-SV2 (v2),
#                       Ours (full model) (full)
#   modules:            Baseline, Pointwise MLP (--geo pointwise), Ours
#   uncertainty (supplementary): the enhancements with or without uncertainty and the geometry module
# Runs shared by several rows are trained once (11 fits).
#
# Environment (defaults: the paper's recipe on full KITTI, a GPU job):
#   BIN=target/release (kitti-prep and kitti-train), OUT=work folder (default: a new temporary one, kept),
#   TRAIN=train VAL=val RES=1280x384 EPOCHS=140 BATCH=8 WIDTH=32 LR=1.25e-4 LR_STEPS=90,120
#   GEO_WARMUP=5 RECALL_POINTS=devkit FIT_FLAGS= (e.g. --cuda) PREDICT_FLAGS= (e.g. --cuda)
#   SMOKE=1: a smoke test on a small root such as fixtures/kitti: TRAIN=VAL=trainval, 320x96,
#            3 epochs of batch 6, width 8, exact recall points. Its numbers are meaningless (six
#            frames, three steps); it only shows that every row runs.
set -euo pipefail
ROOT="${1:?usage: benches/paper_ablation.sh IMAGES_ROOT}"
HERE="$(cd "$(dirname "$0")/.." && pwd)"
BIN="${BIN:-$HERE/target/release}"
if [[ "${SMOKE:-0}" == 1 ]]; then
    : "${TRAIN:=trainval}" "${VAL:=trainval}" "${RES:=320x96}" "${EPOCHS:=3}" "${BATCH:=6}"
    : "${WIDTH:=8}" "${LR:=2e-3}" "${LR_STEPS:=1000}" "${GEO_WARMUP:=1}" "${RECALL_POINTS:=exact}"
fi
TRAIN="${TRAIN:-train}" VAL="${VAL:-val}" RES="${RES:-1280x384}" EPOCHS="${EPOCHS:-140}"
BATCH="${BATCH:-8}" WIDTH="${WIDTH:-32}" LR="${LR:-1.25e-4}" LR_STEPS="${LR_STEPS:-90,120}"
GEO_WARMUP="${GEO_WARMUP:-5}" RECALL_POINTS="${RECALL_POINTS:-devkit}"
OUT="${OUT:-$(mktemp -d -t paper_ablation.XXXXXX)}"
mkdir -p "$OUT"
if [[ -d "$ROOT/training/label_2" ]]; then GT="$ROOT/training/label_2"; else GT="$ROOT/label_2"; fi
echo "paper_ablation: root $ROOT, train $TRAIN, val $VAL, $RES, $EPOCHS epochs of batch $BATCH, width $WIDTH; work in $OUT"

# Targets: name, then the targets flags of the heatmap centre and the 2D boxes.
targets() {
    local name="$1"; shift
    [[ -f "$OUT/targets_$name/$TRAIN/manifest.json" ]] && return
    "$BIN/kitti-prep" targets "$ROOT" --split "$TRAIN" --resolution "$RES" \
        --out "$OUT/targets_$name" "$@" 2>&1 | tail -1
}
targets c2d_annotated --center 2d --boxes annotated
targets c3d_annotated --center 3d --boxes annotated
targets c3d_projected --center 3d --boxes projected

# Runs: name, targets, depth loss, depth branch.
RUNS=(
    "original   c2d_annotated l1        none"
    "uncert     c2d_annotated laplacian none"
    "center3d   c3d_annotated laplacian none"
    "enhanced   c3d_projected laplacian none"
    "cat3d      c3d_projected laplacian cat3d"
    "sv1        c3d_projected laplacian v1"
    "sv2        c3d_projected laplacian v2"
    "full       c3d_projected laplacian full"
    "pointwise  c3d_projected laplacian pointwise"
    "enh_l1     c3d_projected l1        none"
    "full_l1    c3d_projected l1        full"
)
for spec in "${RUNS[@]}"; do
    read -r name tg loss geo <<<"$spec"
    run="$OUT/run_$name"
    if [[ ! -f "$OUT/eval_$name.json" ]]; then
        echo "== $name: targets $tg, --depth-loss $loss, --geo $geo"
        # shellcheck disable=SC2086
        "$BIN/kitti-train" fit --targets "$OUT/targets_$tg/$TRAIN" --images "$ROOT" --out "$run" \
            --epochs "$EPOCHS" --batch "$BATCH" --width "$WIDTH" --lr "$LR" --lr-steps "$LR_STEPS" \
            --geo-warmup "$GEO_WARMUP" --depth-loss "$loss" --geo "$geo" ${FIT_FLAGS:-} 2>&1 | tail -1
        # shellcheck disable=SC2086
        "$BIN/kitti-train" predict --ckpt "$run/model.safetensors" --root "$ROOT" --split "$VAL" \
            --out "$run/pred_$VAL" ${PREDICT_FLAGS:-} 2>&1 | tail -1
        "$BIN/kitti-prep" eval --gt "$GT" --pred "$run/pred_$VAL" --split "$VAL" --classes Car \
            --recall-points "$RECALL_POINTS" --format json >"$OUT/eval_$name.json.tmp"
        mv "$OUT/eval_$name.json.tmp" "$OUT/eval_$name.json"
    fi
done

python3 - "$OUT" "$VAL" <<'EOF'
import json, sys
out, val = sys.argv[1], sys.argv[2]
def ap(name, metric):
    doc = json.load(open(f"{out}/eval_{name}.json"))
    return doc["Car"][metric]["0.7"]["ap40"]
# The paper's figures (KITTI val, Car AP|R40): 3D easy/mod/hard, BEV easy/mod/hard.
PAPER = {
    "original": [12.78, 9.83, 8.27, 18.32, 14.18, 12.11],
    "uncert": [15.40, 11.10, 9.58, 22.33, 16.53, 14.18],
    "center3d": [16.22, 12.88, 10.94, 22.61, 17.89, 16.17],
    "enhanced": [16.54, 13.37, 11.15, 23.62, 19.19, 16.70],
    "cat3d": [15.87, 11.80, 10.33, 21.85, 16.90, 14.51],
    "sv1": [17.25, 13.38, 11.29, 24.33, 18.57, 16.06],
    "sv2": [17.10, 13.22, 11.13, 25.02, 18.62, 16.48],
    "full": [18.45, 14.48, 12.87, 27.15, 21.17, 18.35],
}
# The module table's own runs of the same rows.
PAPER_MODULES = {
    "enhanced": [16.54, 13.37, 11.15, 23.62, 19.19, 16.70],
    "pointwise": [17.09, 13.12, 11.05, 23.79, 18.20, 16.26],
    "full": [18.79, 14.53, 12.77, 26.48, 20.75, 18.04],
}
def table(title, rows, paper):
    print(f"\n{title}")
    print(f"{'':<26}|{'3D Detection':^27}|{'BEV':^27}")
    print(f"{'description':<26}|" + "".join(f"{h:>9}" for h in ["Easy", "Mod.", "Hard"] * 2))
    print("-" * 80)
    for label, name in rows:
        v = ap(name, "3d") + ap(name, "bev")
        print(f"{label:<26}|" + "".join(f"{x:9.2f}" for x in v))
        if name in paper:
            print(f"{'  (paper)':<26}|" + "".join(f"{x:9.2f}" for x in paper[name]))
print(f"\nCar AP|R40 on {val}, IoU 0.7 (each row: this run, then the paper's figure)")
table("Enhanced baseline (each row adds a component to the row above)", [
    ("Original baseline", "original"), ("+ Uncertainty", "uncert"),
    ("+ Center3d", "center3d"), ("+ Projected box", "enhanced"),
    ("Enhanced baseline", "enhanced")], PAPER)
table("Variants", [
    ("Baseline", "enhanced"), ("+ 3D-CAT", "cat3d"), ("+ Geo-SV1", "sv1"),
    ("+ Geo-SV2", "sv2"), ("Ours (full model)", "full")], PAPER)
table("Modules", [
    ("Baseline", "enhanced"), ("Pointwise MLP", "pointwise"), ("Ours", "full")], PAPER_MODULES)
print("\nUncertainty and geometric modelling (moderate; all other enhancements on)")
print(f"{'Uncertainty':<13}{'Geometric Module':<18}{'3D Detection':>14}{'BEV':>9}{'paper 3D':>10}{'paper BEV':>10}")
for unc, geo, name, paper in [("", "", "enh_l1", (11.81, 17.51)), ("", "x", "full_l1", (14.44, 19.77)),
                              ("x", "", "enhanced", (13.37, 19.19)), ("x", "x", "full", (14.48, 21.17))]:
    print(f"{unc:^11}  {geo:^16}  {ap(name, '3d')[1]:>12.2f}{ap(name, 'bev')[1]:>9.2f}{paper[0]:>10.2f}{paper[1]:>10.2f}")
EOF

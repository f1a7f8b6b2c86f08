#!/usr/bin/env bash
# Build a shipped sensor model (cslam/models/<PROFILE>_default) from scratch.
#
#   scripts/make_default_ann.sh [WORK_DIR] [PROFILE]
#       WORK_DIR default out/ann_default (lds01) or out/ann_<PROFILE>; PROFILE default lds01
#       (~10 min on 2 cores for lds01, ~4 min for a rig-only profile)
#
# lds01 (cslam/models/lds01_default):
# 1. training data: calibration rig (16 units) + robots driving lab and office (4 units each), seed 11;
# 2. held-out test data: other units (seed 12) on the rig and in worlds never trained on (loop, maze);
# 3. train with Levenberg-Marquardt (validation on whole held-out training units, early stopping);
# 4. evaluate on the held-out units and worlds; figures in WORK_DIR/eval_*/metrics.json.
# Any other profile (e.g. lds01_worst -> cslam/models/lds01_worst_default): the same
# rig data, seeds, training and evaluation, but no route data, since `gen-data --mode
# route` always drives the env's default sensor (lds01); the rig covers the same
# ranges (0.12-3.5 m), reflectivities and incidence angles.
set -euo pipefail
cd "$(dirname "$0")/.."
PROFILE="${2:-lds01}"
if [[ "$PROFILE" == "lds01" ]]; then
    W="${1:-out/ann_default}"
else
    W="${1:-out/ann_$PROFILE}"
fi
MODEL="cslam/models/${PROFILE}_default"
if [[ ! -f "robots/sensors/$PROFILE.yaml" ]]; then
    echo "make_default_ann.sh: no sensor profile robots/sensors/$PROFILE.yaml" >&2
    exit 2
fi
mkdir -p "$W"

cslam gen-data --mode rig --profile "$PROFILE" --units 16 --samples 15000 --seed 11 --out "$W/train_rig"
cslam gen-data --mode rig --profile "$PROFILE" --units 6 --samples 10000 --seed 12 --out "$W/test_rig"
TRAIN=("$W/train_rig")
if [[ "$PROFILE" == "lds01" ]]; then
    cslam gen-data --mode route --worlds lab,office --units 4 --samples 12000 --seed 11 --out "$W/train_route"
    cslam gen-data --mode route --worlds loop,maze --units 3 --samples 10000 --seed 12 --out "$W/test_route"
    TRAIN+=("$W/train_route")
fi

cslam train-ann "${TRAIN[@]}" --algo lm --hidden 16,16 --seed 0 --out "$MODEL"
rm -f "$MODEL/metrics.json"   # the same figures are in config.json; keep the shipped folder small
mv "$MODEL/learning_curve.png" "$W/learning_curve_lm.png"

cslam eval-ann "$MODEL" "$W/test_rig" --out "$W/eval_test_rig"
if [[ "$PROFILE" == "lds01" ]]; then
    cslam eval-ann "$MODEL" "$W/test_route" --out "$W/eval_test_route"
    cslam eval-ann "$MODEL" "$W/test_route" "$W/test_rig" --out "$W/eval_test_all"
fi

#!/usr/bin/env bash
# Build the shipped LDS-01 sensor model (cslam/models/lds01_default) from scratch.
#
#   scripts/make_default_ann.sh [WORK_DIR]        (default out/ann_default; ~10 min on 2 cores)
#
# 1. training data: calibration rig (16 units) + robots driving lab and office (4 units each), seed 11;
# 2. held-out test data: other units (seed 12) on the rig and in worlds never trained on (loop, maze);
# 3. train with Levenberg-Marquardt (validation on whole held-out training units, early stopping);
# 4. evaluate on the held-out units and worlds; figures in WORK_DIR/eval_*/metrics.json.
set -euo pipefail
cd "$(dirname "$0")/.."
W="${1:-out/ann_default}"
MODEL=cslam/models/lds01_default
mkdir -p "$W"

cslam gen-data --mode rig   --units 16 --samples 15000 --seed 11 --out "$W/train_rig"
cslam gen-data --mode route --worlds lab,office --units 4 --samples 12000 --seed 11 --out "$W/train_route"
cslam gen-data --mode rig   --units 6 --samples 10000 --seed 12 --out "$W/test_rig"
cslam gen-data --mode route --worlds loop,maze --units 3 --samples 10000 --seed 12 --out "$W/test_route"

cslam train-ann "$W/train_rig" "$W/train_route" --algo lm --hidden 16,16 --seed 0 --out "$MODEL"
rm -f "$MODEL/metrics.json"   # the same figures are in config.json; keep the shipped folder small
mv "$MODEL/learning_curve.png" "$W/learning_curve_lm.png"

cslam eval-ann default "$W/test_route" --out "$W/eval_test_route"
cslam eval-ann default "$W/test_rig"   --out "$W/eval_test_rig"
cslam eval-ann default "$W/test_route" "$W/test_rig" --out "$W/eval_test_all"

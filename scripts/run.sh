#!/usr/bin/env bash
# Set up and run the main job with its defaults: `cslam run` on the built-in
# `lab` world, 2 robots. Results go to runs/quickstart (or the folder given).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
OUT="${1:-runs/quickstart}"
cslam run --out "$OUT"
echo "results in $OUT (metrics.json, summary.png, maps)"

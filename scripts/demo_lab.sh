#!/usr/bin/env bash
# Headless demo: 2 robots drive their routes through the `lab` world.
# Writes out/demo_lab/{topdown.png,scans.npz,metrics.json} and, with --record
# passed through, per-robot ROS 2 bags and CARMEN logs.
# Usage: scripts/demo_lab.sh [extra cslam sim-demo options, e.g. --record --seed 3]
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -f .venv/bin/activate ]; then source .venv/bin/activate; fi
exec cslam sim-demo --world lab --robots 2 --seed 0 --out out/demo_lab "$@"

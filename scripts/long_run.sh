#!/usr/bin/env bash
# A long run outside CI (issue: reliability): 4 robots, one hour of simulated
# time in the `loop` world (the routes driven lap after lap), the kinematic
# fast mode, each robot's RBPF in its own process. metrics.json's "run" section
# reports resident memory (this process + SLAM workers) at the start, the end,
# the maximum and at every map exchange, so a leak shows as a rising series.
#   bash scripts/long_run.sh [OUT_DIR] [extra cslam run options]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh >/dev/null
. .venv/bin/activate
OUT="${1:-runs/long_run}"
shift || true
cslam run --world loop --robots 4 --fast --particles 30 --laps 30 --duration 3600 \
    --merge-every 60 --seed 0 --out "$OUT" "$@"
python - "$OUT/metrics.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
r = m["run"]
print(f"long run: {r['sim_time_s']:.0f} s simulated in {r['wall_s']:.0f} s wall; "
      f"RSS start {r['rss_mb_start']:.0f} MB, end {r['rss_mb_end']:.0f} MB, max {r['rss_mb_max']:.0f} MB")
for a, x in m["robots"].items():
    print(f"  {a}: map err {x.get('map_err_mean_m', float('nan')):.3f} m, ATE {x.get('ate_rmse_m', float('nan')):.3f} m, "
          f"scans {x.get('scans_processed')} / {x.get('scans_read')}")
PY

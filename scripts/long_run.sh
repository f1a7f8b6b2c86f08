#!/usr/bin/env bash
# A long run outside CI (issue: reliability): 4 robots, one hour of simulated
# time in the `loop` world (the routes driven lap after lap), the kinematic
# fast mode, each robot's RBPF in its own process. metrics.json's "run" section
# reports resident memory (this process + SLAM workers) at the start, the first
# exchange, the end, the maximum, its growth per hour after start-up (also for the
# anonymous part alone, which is where a leak shows: file pages come and go), and at every
# map exchange ("memory_samples": per process, with each filter's map tiles,
# trajectory-tree nodes and per-reading bytes), so a leak shows as a rising series.
#   bash scripts/long_run.sh [OUT_DIR] [extra cslam run options, e.g. --duration 120]
# BENCHMARKS.md reports a two-hour run: bash scripts/long_run.sh runs/long_run_2h --duration 7200 --laps 60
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
print(f"  after start-up: RSS {r['rss_mb_first_exchange']:.0f} MB at the first exchange, "
      f"growth {r['rss_growth_mb_per_h']:.1f} MB per simulated hour; anonymous part "
      f"{r['anon_rss_mb_first_exchange']:.0f} MB, growth {r['anon_rss_growth_mb_per_h']:.1f} MB per hour")
mem = r["memory_samples"]
k0 = 1 if len(mem["t_s"]) > 1 else 0
print(f"  this process: RSS {mem['rss_mb_main'][k0]:.0f} -> {mem['rss_mb_main'][-1]:.0f} MB, "
      f"anonymous {mem['anon_rss_mb_main'][k0]:.0f} -> {mem['anon_rss_mb_main'][-1]:.0f} MB")
for a, x in m["robots"].items():
    s = mem.get(a, {})
    def first_last(k):
        v = [u for u in s.get(k, []) if u is not None]
        return f"{v[0]} -> {v[-1]}" if v else "?"
    print(f"  {a}: map err {x.get('map_err_mean_m', float('nan')):.3f} m, ATE {x.get('ate_rmse_m', float('nan')):.3f} m, "
          f"scans {x.get('scans_processed')} / {x.get('scans_read')}; worker RSS {first_last('rss_mb')} MB "
          f"(anonymous {first_last('anon_rss_mb')}), "
          f"tiles in use {first_last('tiles_in_use')} (pool {first_last('pool_tiles')}), "
          f"tree nodes {first_last('tree_nodes')}, per-reading {first_last('per_reading_mb')} MB")
PY

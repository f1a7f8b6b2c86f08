# ANN effect on SLAM, loop world, shipped LDS-01 profile (EXPERIMENTS.md, "ANN effect on SLAM").
#   cslam sweep scripts/experiments/ann_effect_loop.yaml --out runs/ann_effect_sweep_loop --workers 2
# Rows carry the raster map error only; for the surface figures run `cslam run ... --out DIR`
# per point and scripts/experiments/ann_effect_score.py DIR... (the commands are in EXPERIMENTS.md).
name: ann_effect_loop
worlds: [loop]
robots: [2]
particles: [30]
ann: [on, off]
seeds: [0, 1, 2]
run:
  kinematic: true
  merge_every_s: 10.0
  max_duration_s: 240.0

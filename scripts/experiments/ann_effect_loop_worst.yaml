# As ann_effect_loop.yaml with the lds01_worst sensor profile (bias at ~80 % of the datasheet
# band); `on` is then cslam/models/lds01_worst_default (cslam.runner.default_model_for_sensor).
#   cslam sweep scripts/experiments/ann_effect_loop_worst.yaml --out runs/ann_effect_sweep_loop_worst --workers 2
name: ann_effect_loop_worst
worlds: [loop]
robots: [2]
particles: [30]
ann: [on, off]
seeds: [0, 1, 2]
run:
  kinematic: true
  merge_every_s: 10.0
  max_duration_s: 240.0
  env_cfg: {sensor: lds01_worst}

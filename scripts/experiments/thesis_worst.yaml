# The thesis design's loop rows with the lds01_worst sensor profile: a unit whose
# bias uses ~80 % of the LDS-01 datasheet band, still in spec (the shipped lds01
# unit's bias is too small for the ANN to matter in the loop; EXPERIMENTS.md).
# `on` is then cslam/models/lds01_worst_default. 80 runs; 600 particles take
# most of the time (about 40 min of the ~75 on 2 idle cores).
#   cslam sweep scripts/experiments/thesis_worst.yaml --out runs/thesis_worst
name: thesis_worst
worlds: [loop]
robots: [2]
particles: [30, 100, 300, 600]
ann: [on, off]
trials: 10
run:
  kinematic: true
  merge_every_s: 10.0
  max_duration_s: 240.0
  env_cfg: {sensor: lds01_worst}

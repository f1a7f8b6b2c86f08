# The part of the thesis grid that issue 6's loop target names: loop, 2 robots,
# 30 and 100 particles, ANN on/off, 10 trials (40 runs; ~17 min on 2 idle cores).
#   cslam sweep scripts/experiments/thesis_loop_le100.yaml --out runs/thesis_loop_le100 --workers 1
name: thesis_loop_le100
worlds: [loop]
robots: [2]
particles: [30, 100]
ann: [on, off]
trials: 10
run:
  kinematic: true
  merge_every_s: 10.0
  max_duration_s: 240.0

# The research's headline cell: loop, 2 robots, 600 particles, ANN on/off, 10 trials
# (20 runs; ~2.3 min each on 2 idle cores, one numba thread per robot worker).
#   cslam sweep scripts/experiments/thesis_loop_600.yaml --out runs/thesis_loop_600 --workers 1
name: thesis_loop_600
worlds: [loop]
robots: [2]
particles: [600]
ann: [on, off]
trials: 10
run:
  kinematic: true
  merge_every_s: 10.0
  max_duration_s: 240.0

# A reduced thesis grid that fits a short session on 2 cores (loop only, 3 trials).
#   cslam sweep scripts/experiments/thesis_quick.yaml --out runs/thesis_quick
name: thesis_quick
worlds: [loop]
robots: [2]
particles: [30, 100]
ann: [on, off]
trials: 3
run:
  kinematic: true
  merge_every_s: 10.0
  max_duration_s: 240.0

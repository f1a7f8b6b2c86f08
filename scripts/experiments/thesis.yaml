# The research's design: particles x ANN on/off x 10 trials, 2 robots, loop (and office).
#   cslam sweep scripts/experiments/thesis.yaml --out runs/thesis
# Re-running the same command resumes (finished rows in results.csv are kept).
name: thesis
worlds: [loop, office]
robots: [2]
particles: [30, 100, 300, 600]
ann: [on, off]
trials: 10
run:
  kinematic: true        # the simulator's fast mode: same sensor, noise and odometry
  merge_every_s: 10.0
  max_duration_s: 240.0

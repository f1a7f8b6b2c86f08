# The SLAM floor for ann_effect_loop.yaml: the same runs with a noise-free sensor.
#   cslam sweep scripts/experiments/ann_effect_loop_noisefree.yaml --out runs/ann_effect_sweep_noisefree --workers 2
name: ann_effect_loop_noisefree
worlds: [loop]
robots: [2]
particles: [30]
ann: [off]
seeds: [0, 1, 2]
run:
  kinematic: true
  noise: false
  merge_every_s: 10.0
  max_duration_s: 240.0

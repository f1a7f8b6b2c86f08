# Issue 6 experiment (not a shipped default): the turtlebot3 profile with the improved
# proposal of Grisetti et al. 2007 proper: each particle is drawn from the Gaussian fitted
# to the scan likelihood around its match, instead of being put on the optimum. In the
# loop world's 1.3 m corridors the match is flat along the corridor; sampling keeps
# particles spread along it, so a particle with the right along-track history is still
# there when the robot comes back to its start.
#   cslam run --world loop --robots 2 --fast --particles 100 --profile scripts/experiments/loops_gaussian.yaml
# Update thresholds, particles, 0.05 m cells and max_urange 3.0 stay as in turtlebot3.
profile: turtlebot3
matcher: {proposal: gaussian}

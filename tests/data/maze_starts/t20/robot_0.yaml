image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -0.8253681942820545
- -0.89997700532731
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

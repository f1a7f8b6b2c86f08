image: robot_1.pgm
mode: trinary
resolution: 0.05
origin:
- -3.024521281197667
- -0.7999937720099286
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -3.0739441033452746
- -0.7500049058685363
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

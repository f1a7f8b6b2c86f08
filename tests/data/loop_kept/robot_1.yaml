image: robot_1.pgm
mode: trinary
resolution: 0.05
origin:
- -3.025131323561072
- -0.7998180910479267
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

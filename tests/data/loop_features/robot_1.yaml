image: robot_1.pgm
mode: trinary
resolution: 0.05
origin:
- -3.0249434664845465
- -0.749967248433677
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

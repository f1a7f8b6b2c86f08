image: robot_1.pgm
mode: trinary
resolution: 0.05
origin:
- -3.025343583151698
- -0.7499377085696324
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

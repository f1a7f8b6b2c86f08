image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -1.2745599552989013
- -7.549855227870285
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

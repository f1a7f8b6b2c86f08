image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -3.0243671268224714
- -0.7999381478119165
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -3.0761448744684454
- -0.8000768133177178
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

image: robot_2.png
mode: trinary
resolution: 0.05
origin:
- -7.074239682778716
- -7.54994261345637
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

image: robot_1.pgm
mode: trinary
resolution: 0.05
origin:
- -3.074231509491801
- -0.8499247472806015
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

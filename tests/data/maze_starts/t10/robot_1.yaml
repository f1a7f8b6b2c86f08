image: robot_1.pgm
mode: trinary
resolution: 0.05
origin:
- -0.8257948126643893
- -0.8500053718845262
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

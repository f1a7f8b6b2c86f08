image: robot_1.pgm
mode: trinary
resolution: 0.05
origin:
- -1.2245212811976671
- -1.2999937720099304
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

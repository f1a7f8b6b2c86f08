image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -3.124559955298901
- -0.7998552278702835
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

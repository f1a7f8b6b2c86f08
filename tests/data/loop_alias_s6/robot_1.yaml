image: robot_1.pgm
mode: trinary
resolution: 0.05
origin:
- -3.025024830549955
- -0.8498548376606774
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

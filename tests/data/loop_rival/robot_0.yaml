image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -3.1251212839037183
- -0.8001166431684386
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

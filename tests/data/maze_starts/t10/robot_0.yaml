image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -0.8753681942820553
- -0.8499770053273092
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

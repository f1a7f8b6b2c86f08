image: robot_0.png
mode: trinary
resolution: 0.05
origin:
- -1.3253681942820545
- -7.64997700532731
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

image: robot_0.pgm
mode: trinary
resolution: 0.05
origin:
- -3.0248315345495937
- -0.8001117999709084
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

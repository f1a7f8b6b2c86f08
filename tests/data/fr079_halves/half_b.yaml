image: half_b.png
mode: trinary
resolution: 0.05
origin:
- -16.449999999999996
- -9.649999999999999
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

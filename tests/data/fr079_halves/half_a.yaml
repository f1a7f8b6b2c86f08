image: half_a.png
mode: trinary
resolution: 0.05
origin:
- -24.5
- -8.200000000000003
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

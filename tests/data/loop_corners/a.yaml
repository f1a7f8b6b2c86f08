image: a.png
mode: trinary
resolution: 0.05
origin:
- -3.0257948126643894
- -0.8000053718845255
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

"""sim: the PyBullet world of the cooperative SLAM lab.

Thin modules, one concept each: `urdf` (robot description), `robot`
(differential drive and wheel odometry), `noise` (LDS-01 error model, pure
numpy), `lds` (ray casting), `worlds` (world files, rasters, routes; no
pybullet), `world` (building a world in PyBullet), `env` (the PettingZoo
parallel env). `sim` never imports `cslam`.
"""

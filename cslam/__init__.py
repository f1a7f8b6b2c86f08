"""cslam: cooperative SLAM for many cheap robots.

Per-robot Rao-Blackwellized particle filter SLAM, an ANN sensor model that
corrects low-cost laser ranges, and map merging without known start poses.
Nothing in this package imports pybullet: it runs on recorded logs as well as
on the simulator's observations.
"""

__version__ = "0.1.0"

# A cluttered maze: 5 x 5 cells of 1.6 m (corridors 1.5 m), 8 x 8 m, with
# cycles (so routes can close loops) and a dead end, walls of mixed colours and
# bins, boxes and posts in the cells' corners. Routes run along the cells'
# centre lines. Schema: see worlds/README.md.
name: maze
description: "8 x 8 m maze of 1.6 m cells with loops, a dead end and clutter in the corners"
bounds: [-0.05, -0.05, 8.05, 8.05]
defaults:
  wall: {thickness: 0.1, height: 0.5, reflectivity: 0.8}
  box: {height: 0.4, reflectivity: 0.3}
  cylinder: {height: 0.4, reflectivity: 0.5}
walls:
  - {points: [[0, 0], [8, 0], [8, 8], [0, 8]], closed: true, reflectivity: 0.85}
  - {start: [1.6, 4.8], end: [1.6, 6.4], reflectivity: 0.9}
  - {start: [1.6, 1.6], end: [4.8, 1.6], reflectivity: 0.4}
  - {start: [3.2, 1.6], end: [3.2, 4.8], reflectivity: 0.75}
  - {start: [0.0, 3.2], end: [1.6, 3.2], reflectivity: 0.25}
  - {start: [4.8, 3.2], end: [6.4, 3.2], reflectivity: 0.6}
  - {start: [4.8, 3.2], end: [4.8, 6.4], reflectivity: 0.9}
  - {start: [1.6, 4.8], end: [3.2, 4.8], reflectivity: 0.4}
  - {start: [6.4, 4.8], end: [8.0, 4.8], reflectivity: 0.75}
  - {start: [6.4, 1.6], end: [6.4, 3.2], reflectivity: 0.25}
  - {start: [1.6, 6.4], end: [3.2, 6.4], reflectivity: 0.6}
  - {start: [4.8, 6.4], end: [6.4, 6.4], reflectivity: 0.9}
boxes:
  - {center: [2.9, 1.3], size: [0.22, 0.22], yaw_deg: 30, reflectivity: 0.9}
  - {center: [7.7, 1.9], size: [0.25, 0.25], reflectivity: 0.2}
  - {center: [4.5, 7.7], size: [0.25, 0.25], reflectivity: 0.15}
  - {center: [1.9, 1.9], size: [0.25, 0.25], reflectivity: 0.45}
  - {center: [6.1, 2.9], size: [0.25, 0.25], reflectivity: 0.35}
  - {center: [0.3, 4.5], size: [0.25, 0.25], reflectivity: 0.7}
  - {center: [2.0, 6.1], size: [0.4, 0.3], reflectivity: 0.2}
cylinders:
  - {center: [0.3, 0.3], radius: 0.12, reflectivity: 0.3}
  - {center: [3.5, 0.3], radius: 0.1, reflectivity: 0.6}
  - {center: [5.1, 4.5], radius: 0.12, reflectivity: 0.8}
  - {center: [7.7, 7.7], radius: 0.12, reflectivity: 0.4}
  - {center: [0.3, 5.1], radius: 0.12, reflectivity: 0.5}
  - {center: [4.5, 3.5], radius: 0.15, reflectivity: 0.95}
  - {center: [7.7, 6.1], radius: 0.12, reflectivity: 0.2}
  - {center: [5.1, 6.7], radius: 0.12, reflectivity: 0.6}
spawns:
  - {xy: [0.8, 0.8], yaw_deg: 0}
  - {xy: [7.2, 7.2], yaw_deg: 180}
  - {xy: [0.8, 7.2], yaw_deg: 0}
  - {xy: [2.4, 5.6], yaw_deg: 0}
routes:
  # the long loop: east along the south, up the east side, west along the north, down the west
  - [[7.2, 0.8], [7.2, 4.0], [5.6, 4.0], [5.6, 5.6], [7.2, 5.6], [7.2, 7.2], [0.8, 7.2], [0.8, 4.0], [2.4, 4.0], [2.4, 2.4], [0.8, 2.4], [0.8, 0.8]]
  # the east loop, through the maze's middle column
  - [[4.0, 7.2], [4.0, 2.4], [5.6, 2.4], [5.6, 0.8], [7.2, 0.8], [7.2, 4.0], [5.6, 4.0], [5.6, 5.6], [7.2, 5.6], [7.2, 7.2]]
  # the west loop, through the middle column the other way
  - [[4.0, 7.2], [4.0, 2.4], [5.6, 2.4], [5.6, 0.8], [0.8, 0.8], [0.8, 2.4], [2.4, 2.4], [2.4, 4.0], [0.8, 4.0], [0.8, 7.2]]
  # from the dead end: a figure-eight of the eastern half
  - [[4.0, 5.6], [4.0, 7.2], [7.2, 7.2], [7.2, 5.6], [5.6, 5.6], [5.6, 4.0], [7.2, 4.0], [7.2, 0.8], [5.6, 0.8], [5.6, 2.4], [4.0, 2.4], [4.0, 5.6], [2.4, 5.6]]

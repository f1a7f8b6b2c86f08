# A corridor loop around a central block: 12 x 8 m outside, corridor 1.3 m wide,
# a 34 m lap. Long straight runs with few features let odometry drift, so closing
# the loop is hard; pilasters and posts at irregular spacing keep something in the
# laser's 3.5 m range everywhere. Schema: see worlds/README.md.
name: loop
description: "12 x 8 m corridor loop (1.3 m wide) around a 9.2 x 5.2 m block; 34.4 m lap"
bounds: [-0.05, -0.05, 12.05, 8.05]
defaults:
  wall: {thickness: 0.1, height: 0.6, reflectivity: 0.9}
  box: {height: 0.6, reflectivity: 0.2}
  cylinder: {height: 0.5, reflectivity: 0.5}
walls:
  # outer walls, one colour per side
  - {start: [0, 0], end: [12, 0], reflectivity: 0.9}
  - {start: [12, 0], end: [12, 8], reflectivity: 0.85}
  - {start: [12, 8], end: [0, 8], reflectivity: 0.8}
  - {start: [0, 8], end: [0, 0], reflectivity: 0.9}
  # the central block (hollow: only its faces are walls)
  - {start: [1.4, 1.4], end: [10.6, 1.4], reflectivity: 0.5}
  - {start: [10.6, 1.4], end: [10.6, 6.6], reflectivity: 0.3}
  - {start: [10.6, 6.6], end: [1.4, 6.6], reflectivity: 0.6}
  - {start: [1.4, 6.6], end: [1.4, 1.4], reflectivity: 0.45}
boxes:
  # pilasters protruding 0.15 m into the corridor
  - {center: [2.2, 0.1], size: [0.3, 0.2], reflectivity: 0.2}
  - {center: [6.8, 0.1], size: [0.3, 0.2], reflectivity: 0.95}
  - {center: [4.5, 1.3], size: [0.3, 0.2], reflectivity: 0.9}
  - {center: [9.0, 1.3], size: [0.3, 0.2], reflectivity: 0.15}
  - {center: [11.9, 2.0], size: [0.2, 0.3], reflectivity: 0.25}
  - {center: [11.9, 5.5], size: [0.2, 0.3], reflectivity: 0.9}
  - {center: [10.7, 4.0], size: [0.2, 0.3], reflectivity: 0.2}
  - {center: [9.5, 7.9], size: [0.3, 0.2], reflectivity: 0.3}
  - {center: [5.0, 7.9], size: [0.3, 0.2], reflectivity: 0.95}
  - {center: [1.8, 7.9], size: [0.3, 0.2], reflectivity: 0.2}
  - {center: [7.5, 6.7], size: [0.3, 0.2], reflectivity: 0.85}
  - {center: [3.0, 6.7], size: [0.3, 0.2], reflectivity: 0.25}
  - {center: [0.1, 3.5], size: [0.2, 0.3], reflectivity: 0.3}
  - {center: [1.3, 5.5], size: [0.2, 0.3], reflectivity: 0.9}
  - {center: [1.3, 2.5], size: [0.2, 0.3], reflectivity: 0.15}
cylinders:
  # bins in two of the four outer corners (the corners must not all look alike)
  - {center: [0.22, 0.22], radius: 0.12, reflectivity: 0.8}
  - {center: [11.78, 7.78], radius: 0.12, reflectivity: 0.25}
spawns:
  - {xy: [3.0, 0.7], yaw_deg: 0}
  - {xy: [11.3, 3.0], yaw_deg: 90}
  - {xy: [9.0, 7.3], yaw_deg: 180}
  - {xy: [0.7, 5.0], yaw_deg: -90}
routes:
  # every robot drives one counter-clockwise lap along the corridor's centre line
  - [[11.3, 0.7], [11.3, 7.3], [0.7, 7.3], [0.7, 0.7]]
  - [[11.3, 7.3], [0.7, 7.3], [0.7, 0.7], [11.3, 0.7]]
  - [[0.7, 7.3], [0.7, 0.7], [11.3, 0.7], [11.3, 7.3]]
  - [[0.7, 0.7], [11.3, 0.7], [11.3, 7.3], [0.7, 7.3]]

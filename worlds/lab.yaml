# The default world: a small 5 x 5 m lab arena with a few pieces of furniture.
# Schema: see worlds/README.md. Lengths in metres, angles in degrees.
name: lab
description: "5 x 5 m arena, white walls, a dark desk, a cabinet, a metal bin and a short partition"
bounds: [-0.05, -0.05, 5.05, 5.05]
defaults:
  wall: {thickness: 0.1, height: 0.5, reflectivity: 0.9}   # white painted walls
walls:
  - {points: [[0, 0], [5, 0], [5, 5], [0, 5]], closed: true}
  # a short grey partition standing out from the east wall
  - {start: [5.0, 2.5], end: [4.0, 2.5], reflectivity: 0.55}
boxes:
  - {center: [1.55, 3.4], size: [0.8, 0.5], yaw_deg: 17, height: 0.75, reflectivity: 0.15}  # dark desk
  - {center: [2.0, 1.5], size: [0.5, 0.4], height: 0.6, reflectivity: 0.35}                # grey cabinet
cylinders:
  - {center: [2.95, 3.4], radius: 0.12, height: 0.6, reflectivity: 0.6}                   # metal bin
  - {center: [1.1, 1.2], radius: 0.12, height: 0.4, reflectivity: 0.25}                   # dark plant pot
  - {center: [3.9, 1.25], radius: 0.15, height: 0.5, reflectivity: 0.95}                  # white post
spawns:
  - {xy: [0.6, 0.6], yaw_deg: 0}
  - {xy: [4.4, 4.4], yaw_deg: 180}
  - {xy: [0.6, 4.4], yaw_deg: -90}
  - {xy: [4.4, 0.6], yaw_deg: 90}
routes:
  # counter-clockwise lap of the arena, passing west of the partition
  - [[3.4, 0.6], [3.4, 3.5], [4.4, 3.5], [4.4, 4.4], [0.6, 4.4]]
  # clockwise lap
  - [[3.4, 4.4], [3.4, 0.6], [0.6, 0.6], [0.6, 4.4]]
  # small loop round the desk
  - [[0.6, 2.4], [2.5, 2.4], [2.5, 4.4]]
  # round the white post, then a lap of the arena
  - [[4.4, 1.9], [3.4, 1.9], [3.4, 4.4], [0.6, 4.4], [0.6, 0.6]]

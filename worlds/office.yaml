# An office floor, 20 x 15 m: a 1.9 m corridor along the middle, four rooms to the
# south and three to the north, 1.0 m doors, doors between neighbouring rooms so
# that each route is a loop (corridor -> room -> room -> corridor).
# Rooms are at most 5 x 6.5 m and furnished, so the 3.5 m laser always sees
# something. Schema: see worlds/README.md.
name: office
description: "20 x 15 m office: corridor, 7 furnished rooms, 1.0 m doors; routes loop through two rooms each"
bounds: [-0.05, -0.05, 20.05, 15.05]
defaults:
  wall: {thickness: 0.1, height: 0.8, reflectivity: 0.85}
  box: {height: 0.75, reflectivity: 0.2}
  cylinder: {height: 0.6, reflectivity: 0.5}
walls:
  - {points: [[0, 0], [20, 0], [20, 15], [0, 15]], closed: true, reflectivity: 0.9}
  # south corridor wall, doors centred at x = 2.5, 7.5, 12.5, 17.5
  - {start: [0, 6.5], end: [1.95, 6.5]}
  - {start: [3.05, 6.5], end: [6.95, 6.5]}
  - {start: [8.05, 6.5], end: [11.95, 6.5]}
  - {start: [13.05, 6.5], end: [16.95, 6.5]}
  - {start: [18.05, 6.5], end: [20, 6.5]}
  # north corridor wall, doors centred at x = 3.5, 10, 16.5
  - {start: [0, 8.5], end: [2.95, 8.5], reflectivity: 0.75}
  - {start: [4.05, 8.5], end: [9.45, 8.5], reflectivity: 0.75}
  - {start: [10.55, 8.5], end: [15.95, 8.5], reflectivity: 0.75}
  - {start: [17.05, 8.5], end: [20, 8.5], reflectivity: 0.75}
  # south partitions; doors at y = 3 in x = 5 and x = 15, none in x = 10
  - {start: [5, 0], end: [5, 2.45], reflectivity: 0.7}
  - {start: [5, 3.55], end: [5, 6.5], reflectivity: 0.7}
  - {start: [10, 0], end: [10, 6.5], reflectivity: 0.6}
  - {start: [15, 0], end: [15, 2.45], reflectivity: 0.7}
  - {start: [15, 3.55], end: [15, 6.5], reflectivity: 0.7}
  # north partitions; doors at y = 12 (the one at x = 13 is dark wood panelling)
  - {start: [7, 8.5], end: [7, 11.45], reflectivity: 0.7}
  - {start: [7, 12.55], end: [7, 15], reflectivity: 0.7}
  - {start: [13, 8.5], end: [13, 11.45], reflectivity: 0.3}
  - {start: [13, 12.55], end: [13, 15], reflectivity: 0.3}
boxes:
  # south room 0 (x 0..5)
  - {center: [1.2, 1.0], size: [1.4, 0.7], reflectivity: 0.15}
  - {center: [4.3, 5.6], size: [0.6, 0.45], height: 1.2, reflectivity: 0.4}
  - {center: [4.6, 1.2], size: [0.4, 1.6], height: 1.8, reflectivity: 0.3}
  # south room 1 (x 5..10)
  - {center: [8.8, 1.2], size: [1.4, 0.7], yaw_deg: 90, reflectivity: 0.15}
  - {center: [6.0, 5.6], size: [0.8, 0.5], reflectivity: 0.15}
  # south room 2 (x 10..15)
  - {center: [11.2, 1.2], size: [1.4, 0.7], reflectivity: 0.2}
  - {center: [11.0, 5.4], size: [0.5, 0.9], height: 1.2, reflectivity: 0.45}
  # south room 3 (x 15..20)
  - {center: [18.8, 1.5], size: [1.4, 0.7], yaw_deg: 90, reflectivity: 0.15}
  - {center: [16.2, 5.5], size: [0.9, 0.6], height: 0.45, reflectivity: 0.2}
  # north room 0 (x 0..7)
  - {center: [2.0, 13.6], size: [2.2, 1.0], reflectivity: 0.25}
  - {center: [5.8, 10.0], size: [0.6, 1.2], height: 1.2, reflectivity: 0.5}
  # north room 1 (x 7..13)
  - {center: [8.5, 14.0], size: [1.4, 0.7], reflectivity: 0.15}
  - {center: [11.5, 14.0], size: [1.4, 0.7], reflectivity: 0.15}
  - {center: [12.3, 9.5], size: [0.6, 0.6], height: 1.2, reflectivity: 0.4}
  # north room 2 (x 13..20)
  - {center: [18.5, 13.5], size: [1.5, 2.0], height: 0.45, reflectivity: 0.3}
  - {center: [14.5, 14.2], size: [1.4, 0.7], yaw_deg: 8, reflectivity: 0.2}
  - {center: [14.2, 9.6], size: [0.6, 0.8], height: 1.2, reflectivity: 0.85}
  # corridor: a water cooler against the north wall
  - {center: [12.0, 8.25], size: [0.4, 0.3], height: 1.0, reflectivity: 0.9}
cylinders:
  - {center: [1.0, 4.8], radius: 0.25, reflectivity: 0.2}
  - {center: [8.7, 4.8], radius: 0.4, reflectivity: 0.5}
  - {center: [14.2, 5.2], radius: 0.2, reflectivity: 0.9}
  - {center: [19.0, 5.0], radius: 0.3, reflectivity: 0.35}
  - {center: [1.0, 10.0], radius: 0.2, reflectivity: 0.8}
  - {center: [8.0, 9.8], radius: 0.25, reflectivity: 0.6}
  - {center: [19.0, 9.5], radius: 0.3, reflectivity: 0.7}
  - {center: [19.6, 7.5], radius: 0.15, reflectivity: 0.3}
  - {center: [0.4, 8.1], radius: 0.15, reflectivity: 0.3}
spawns:
  - {xy: [1.2, 7.5], yaw_deg: 0}
  - {xy: [18.8, 7.5], yaw_deg: 180}
  - {xy: [6.0, 7.5], yaw_deg: 180}
  - {xy: [14.0, 7.5], yaw_deg: 0}
routes:
  # south rooms 0 and 1
  - [[2.5, 7.5], [2.5, 3.0], [7.5, 3.0], [7.5, 7.5]]
  # south rooms 3 and 2
  - [[17.5, 7.5], [17.5, 3.0], [12.5, 3.0], [12.5, 7.5]]
  # north rooms 0 and 1
  - [[3.5, 7.5], [3.5, 12.0], [10.0, 12.0], [10.0, 7.5]]
  # north rooms 2 and 1
  - [[16.5, 7.5], [16.5, 12.0], [10.0, 12.0], [10.0, 7.5]]

%YAML:1.0
# A straight corridor, 2.4 m wide and 20 m long, with door windows on the
# south wall and posters (real photographs from opencv-doc) on the north wall.
name: corridor
ceiling_height: 2.6
start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
floor: { pattern: checker, colour: [95, 100, 105], colour2: [120, 125, 130], scale_m: 1.0 }
ceiling: { colour: [215, 215, 210] }
walls:
  - { name: north, from: [-1.0, 1.2], to: [21.0, 1.2], surface: { pattern: noise, colour: [165, 175, 180], scale_m: 1.5 } }
  - { name: south, from: [-1.0, -1.2], to: [21.0, -1.2], surface: { pattern: noise, colour: [160, 170, 175], scale_m: 1.5 } }
  - { name: east, from: [21.0, -1.2], to: [21.0, 1.2], surface: { pattern: stripes, colour: [120, 140, 150], colour2: [90, 100, 110], scale_m: 0.4 } }
  - { name: west, from: [-1.0, 1.2], to: [-1.0, -1.2], surface: { colour: [150, 150, 150] } }
rectangles:
  - { name: poster-building, wall: north, side: right, u: 3.0, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/building.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-fruits, wall: north, side: right, u: 7.5, z: 1.1, width: 0.6, height: 0.45, image: /usr/share/doc/opencv-doc/examples/data/fruits.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-starry, wall: north, side: right, u: 12.0, z: 1.0, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/starry_night.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-baboon, wall: north, side: right, u: 16.5, z: 1.05, width: 0.5, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/baboon.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-window-1, wall: south, side: left, u: 4.5, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: door-window-2, wall: south, side: left, u: 9.5, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: door-window-3, wall: south, side: left, u: 14.5, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: notice-board, wall: east, side: right, u: 0.8, z: 0.9, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/home.jpg, border_m: 0.04, border_colour: [30, 60, 120] }
patches:
  - { name: red-sign, wall: north, side: right, u: 5.5, z: 1.8, width: 0.25, height: 0.25, colour: [30, 30, 210] }
  - { name: green-sign, wall: south, side: left, u: 7.0, z: 1.7, width: 0.25, height: 0.25, colour: [40, 180, 40] }
  - { name: blue-sign, wall: north, side: right, u: 10.0, z: 1.75, width: 0.25, height: 0.25, colour: [200, 60, 20] }
# The guide's route (tools/nomad-sim/guide.hpp): down the middle of the
# corridor, looking ahead; it stops at each marked waypoint to press MARK.
# Waypoints are [x, y] or { at: [x, y], turret_deg: D } (the turret's world
# heading on the way there; default: along the travel); marks name a
# waypoint by its index.
routes:
  - name: main
    start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
    speed_mps: 0.4
    waypoints: [[2.0, 0.0], [5.0, 0.0], [10.0, 0.0], [15.0, 0.0], [19.0, 0.0]]
    marks:
      - { name: lab-door, waypoint: 1 }
      - { name: kitchen, waypoint: 2 }
      - { name: corridor-end, waypoint: 4 }

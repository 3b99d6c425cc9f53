%YAML:1.0
# An L-shaped corridor with a 90-degree left turn: the paper's hard case,
# where the markers of one leg leave the view before those of the next appear.
name: l_corner
ceiling_height: 2.6
start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
floor: { pattern: checker, colour: [100, 95, 90], colour2: [125, 120, 115], scale_m: 1.0 }
ceiling: { colour: [210, 215, 215] }
walls:
  - { name: south, from: [-1.0, -1.2], to: [10.0, -1.2], surface: { pattern: noise, colour: [170, 170, 160], scale_m: 1.5 } }
  - { name: outer, from: [10.0, -1.2], to: [10.0, 12.0], surface: { pattern: noise, colour: [160, 175, 170], scale_m: 1.5 } }
  - { name: inner-south, from: [-1.0, 1.2], to: [7.6, 1.2], surface: { pattern: noise, colour: [175, 170, 165], scale_m: 1.5 } }
  - { name: inner-west, from: [7.6, 1.2], to: [7.6, 12.0], surface: { pattern: noise, colour: [165, 165, 175], scale_m: 1.5 } }
  - { name: far-end, from: [10.0, 12.0], to: [7.6, 12.0], surface: { pattern: stripes, colour: [130, 140, 150], colour2: [95, 100, 110], scale_m: 0.4 } }
  - { name: start-end, from: [-1.0, 1.2], to: [-1.0, -1.2], surface: { colour: [150, 150, 150] } }
rectangles:
  - { name: poster-building, wall: inner-south, side: right, u: 2.5, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/building.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-window-a, wall: south, side: left, u: 4.0, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-corner, wall: outer, side: left, u: 0.6, z: 1.0, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/starry_night.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-window-b, wall: outer, side: left, u: 5.0, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-fruits, wall: inner-west, side: right, u: 4.0, z: 1.1, width: 0.6, height: 0.45, image: /usr/share/doc/opencv-doc/examples/data/fruits.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-baboon, wall: outer, side: left, u: 9.0, z: 1.05, width: 0.5, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/baboon.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: notice-end, wall: far-end, side: left, u: 0.8, z: 0.9, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/home.jpg, border_m: 0.04, border_colour: [30, 60, 120] }
patches:
  - { name: red-sign, wall: inner-south, side: right, u: 6.0, z: 1.8, width: 0.25, height: 0.25, colour: [30, 30, 210] }
  - { name: green-sign, wall: outer, side: left, u: 2.5, z: 1.7, width: 0.25, height: 0.25, colour: [40, 180, 40] }
# The guide's route (tools/nomad-sim/guide.hpp): down the first leg, a stop
# at the corner to steer and turn the turret through 90 degrees, up the
# second leg. Waypoints are [x, y] or { at: [x, y], turret_deg: D }; marks
# name a waypoint by its index.
routes:
  - name: main
    start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
    speed_mps: 0.4
    waypoints: [[4.0, 0.0], [8.8, 0.0], [8.8, 5.0], [8.8, 10.5]]
    marks:
      - { name: door-a, waypoint: 0 }
      - { name: corner, waypoint: 1 }
      - { name: door-b, waypoint: 2 }
      - { name: far-end, waypoint: 3 }

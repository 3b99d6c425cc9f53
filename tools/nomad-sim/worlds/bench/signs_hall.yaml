%YAML:1.0
# navbench rect's hall of markers the route worlds lack: colour signs about
# as bright as their wall in grey (grey steps of 1 to 12 levels, colour steps
# of 60 or more in one channel), beside a few with a clear grey step, and
# posters in thick frames (7 to 9 cm, several pixels at any distance) whose
# frame's two outlines are one marker. A benchmark's scene, kept out of
# worlds/ itself so that teaching and repeating figures on the three route
# worlds stay as they are. Every wall runs so that its right side faces in.
name: signs_hall
ceiling_height: 2.6
start: { x: 1.0, y: 0.0, heading_deg: 0.0 }
floor: { pattern: checker, colour: [95, 100, 105], colour2: [120, 125, 130], scale_m: 1.0 }
ceiling: { colour: [215, 215, 210] }
walls:
  - { name: north, from: [0.0, 2.0], to: [9.0, 2.0], surface: { pattern: noise, colour: [165, 175, 180], scale_m: 1.5 } }
  - { name: east, from: [9.0, 2.0], to: [9.0, -2.0], surface: { pattern: noise, colour: [120, 130, 140], scale_m: 1.5 } }
  - { name: south, from: [9.0, -2.0], to: [0.0, -2.0], surface: { pattern: noise, colour: [160, 170, 175], scale_m: 1.5 } }
  - { name: west, from: [0.0, -2.0], to: [0.0, 2.0], surface: { pattern: noise, colour: [120, 130, 140], scale_m: 1.5 } }
rectangles:
  # North wall (grey about 175): orange, pink, light green, cyan; a yellow
  # sign with a grey step of about 15.
  - { name: orange-sign, wall: north, side: right, u: 1.5, z: 1.2, width: 0.45, height: 0.35, colour: [60, 160, 255] }
  - { name: pink-sign, wall: north, side: right, u: 3.0, z: 0.9, width: 0.4, height: 0.4, colour: [200, 135, 250] }
  - { name: green-sign, wall: north, side: right, u: 4.5, z: 1.3, width: 0.5, height: 0.3, colour: [120, 210, 100] }
  - { name: cyan-sign, wall: north, side: right, u: 6.0, z: 1.0, width: 0.35, height: 0.45, colour: [230, 190, 90] }
  - { name: yellow-sign, wall: north, side: right, u: 7.5, z: 1.15, width: 0.45, height: 0.35, colour: [40, 200, 230] }
  # East wall (grey about 132): purple, teal, rust.
  - { name: purple-sign, wall: east, side: right, u: 0.8, z: 1.1, width: 0.45, height: 0.35, colour: [200, 90, 210] }
  - { name: teal-sign, wall: east, side: right, u: 2.0, z: 0.95, width: 0.4, height: 0.4, colour: [160, 150, 40] }
  - { name: rust-sign, wall: east, side: right, u: 3.2, z: 1.2, width: 0.4, height: 0.3, colour: [40, 110, 200] }
  # South wall: thick-framed posters, and a sign of each kind.
  - { name: framed-building, wall: south, side: right, u: 1.5, z: 1.0, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/building.jpg, border_m: 0.08, border_colour: [40, 60, 90] }
  - { name: framed-fruits, wall: south, side: right, u: 3.3, z: 1.05, width: 0.7, height: 0.55, image: /usr/share/doc/opencv-doc/examples/data/fruits.jpg, border_m: 0.07, border_colour: [30, 30, 30] }
  - { name: lilac-sign, wall: south, side: right, u: 5.0, z: 1.2, width: 0.45, height: 0.35, colour: [235, 150, 200] }
  - { name: framed-baboon, wall: south, side: right, u: 6.6, z: 1.0, width: 0.6, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/baboon.jpg, border_m: 0.09, border_colour: [225, 225, 220] }
  - { name: lime-sign, wall: south, side: right, u: 8.0, z: 1.1, width: 0.4, height: 0.4, colour: [60, 215, 140] }
  # West wall (grey about 132): a blue-violet sign and a brown one.
  - { name: violet-sign, wall: west, side: right, u: 1.2, z: 1.1, width: 0.45, height: 0.35, colour: [230, 100, 150] }
  - { name: olive-sign, wall: west, side: right, u: 2.8, z: 1.0, width: 0.4, height: 0.4, colour: [50, 150, 130] }

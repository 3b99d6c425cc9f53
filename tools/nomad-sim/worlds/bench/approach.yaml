%YAML:1.0
# A 3 m approach toward a wall (navbench track's approach set and the SSD
# approach tests): a short corridor ending in the wall "end" at x = 6 with a
# photograph on it, driven at from 4.5 m to 1.5 m so its image grows 3x.
name: approach
ceiling_height: 2.6
start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
floor: { pattern: checker, colour: [95, 100, 105], colour2: [120, 125, 130], scale_m: 1.0 }
ceiling: { colour: [215, 215, 210] }
walls:
  - { name: north, from: [-1.0, 1.2], to: [6.0, 1.2], surface: { pattern: noise, colour: [165, 175, 180], scale_m: 1.5 } }
  - { name: south, from: [-1.0, -1.2], to: [6.0, -1.2], surface: { pattern: noise, colour: [160, 170, 175], scale_m: 1.5 } }
  - { name: end, from: [6.0, -1.2], to: [6.0, 1.2], surface: { pattern: noise, colour: [150, 160, 165], scale_m: 1.5 } }
  - { name: west, from: [-1.0, 1.2], to: [-1.0, -1.2], surface: { colour: [150, 150, 150] } }
rectangles:
  - { name: poster, wall: end, side: left, u: 0.6, z: 0.75, width: 1.2, height: 0.9, image: /usr/share/doc/opencv-doc/examples/data/building.jpg, border_m: 0.03, border_colour: [25, 25, 25] }

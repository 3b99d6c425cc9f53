%YAML:1.0
# navbench predict's scene, after the paper's prediction experiment: a lab
# seen from one end, with a back wall 10 m ahead and two freestanding
# partitions at 6 m and 7.5 m, posters and textured surfaces at heights well
# above and below the camera's (1.05 m). The robot starts at the origin
# facing +x, moves 0.91 m to its left, then 3.05 m forward. A benchmark's
# scene, kept out of worlds/ itself so that the benchmarks and tests that take
# every shipped world (rect, render, teaching) do not take it.
name: predict_lab
ceiling_height: 2.7
start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
floor: { pattern: checker, colour: [95, 100, 105], colour2: [120, 125, 130], scale_m: 1.0 }
ceiling: { colour: [215, 215, 210] }
walls:
  - { name: back, from: [10.0, 4.0], to: [10.0, -4.0], surface: { pattern: noise, colour: [150, 165, 175], contrast: 0.5, scale_m: 1.2 } }
  - { name: left, from: [-1.0, 4.0], to: [10.0, 4.0], surface: { pattern: noise, colour: [165, 175, 180], scale_m: 1.5 } }
  - { name: right, from: [10.0, -4.0], to: [-1.0, -4.0], surface: { pattern: noise, colour: [160, 170, 175], scale_m: 1.5 } }
  - { name: rear, from: [-1.0, -4.0], to: [-1.0, 4.0], surface: { colour: [150, 150, 150] } }
  - { name: partition-a, from: [6.0, 1.9], to: [6.0, 0.5], height: 2.3, surface: { pattern: noise, colour: [120, 140, 160], contrast: 0.6, scale_m: 0.8 } }
  - { name: partition-b, from: [7.5, -0.4], to: [7.5, -1.9], height: 1.9, surface: { pattern: noise, colour: [170, 150, 120], contrast: 0.6, scale_m: 0.8 } }
rectangles:
  - { name: poster-building, wall: back, side: right, u: 2.2, z: 1.7, width: 0.9, height: 0.65, image: /usr/share/doc/opencv-doc/examples/data/building.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-fruits, wall: back, side: right, u: 3.6, z: 0.25, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/fruits.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-starry, wall: back, side: right, u: 5.0, z: 1.75, width: 1.0, height: 0.75, image: /usr/share/doc/opencv-doc/examples/data/starry_night.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-baboon, wall: partition-a, side: right, u: 0.3, z: 1.45, width: 0.6, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/baboon.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-messi, wall: partition-a, side: right, u: 0.5, z: 0.15, width: 0.55, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/messi5.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-home, wall: partition-b, side: right, u: 0.3, z: 1.35, width: 0.8, height: 0.45, image: /usr/share/doc/opencv-doc/examples/data/home.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: poster-graf, wall: partition-b, side: right, u: 0.4, z: 0.1, width: 0.7, height: 0.55, image: /usr/share/doc/opencv-doc/examples/data/graf1.png, border_m: 0.03, border_colour: [25, 25, 25] }

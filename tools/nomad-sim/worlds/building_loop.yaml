%YAML:1.0
# A building loop: four rooms in a 18.4 x 14.4 m floor, with corridors
# around them and through the middle. The middle corridors meet the loop in
# four T-junctions and cross each other at (8, 6): divergences and
# convergences for map building.
name: building_loop
ceiling_height: 2.6
start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
floor: { pattern: checker, colour: [98, 98, 104], colour2: [122, 122, 128], scale_m: 1.0 }
ceiling: { colour: [212, 212, 208] }
walls:
  - { name: outer-0, from: [-1.2, -1.2], to: [17.2, -1.2], surface: { pattern: noise, colour: [170, 170, 160], scale_m: 1.5 } }
  - { name: outer-1, from: [17.2, -1.2], to: [17.2, 13.2], surface: { pattern: noise, colour: [160, 175, 170], scale_m: 1.5 } }
  - { name: outer-2, from: [17.2, 13.2], to: [-1.2, 13.2], surface: { pattern: noise, colour: [175, 170, 165], scale_m: 1.5 } }
  - { name: outer-3, from: [-1.2, 13.2], to: [-1.2, -1.2], surface: { pattern: noise, colour: [165, 165, 175], scale_m: 1.5 } }
  - { name: room0-0, from: [1.2, 1.2], to: [6.8, 1.2], surface: { pattern: noise, colour: [170, 170, 160], scale_m: 1.5 } }
  - { name: room0-1, from: [6.8, 1.2], to: [6.8, 4.8], surface: { pattern: noise, colour: [160, 175, 170], scale_m: 1.5 } }
  - { name: room0-2, from: [6.8, 4.8], to: [1.2, 4.8], surface: { pattern: noise, colour: [175, 170, 165], scale_m: 1.5 } }
  - { name: room0-3, from: [1.2, 4.8], to: [1.2, 1.2], surface: { pattern: noise, colour: [165, 165, 175], scale_m: 1.5 } }
  - { name: room1-0, from: [9.2, 1.2], to: [14.8, 1.2], surface: { pattern: noise, colour: [160, 175, 170], scale_m: 1.5 } }
  - { name: room1-1, from: [14.8, 1.2], to: [14.8, 4.8], surface: { pattern: noise, colour: [175, 170, 165], scale_m: 1.5 } }
  - { name: room1-2, from: [14.8, 4.8], to: [9.2, 4.8], surface: { pattern: noise, colour: [165, 165, 175], scale_m: 1.5 } }
  - { name: room1-3, from: [9.2, 4.8], to: [9.2, 1.2], surface: { pattern: noise, colour: [168, 160, 172], scale_m: 1.5 } }
  - { name: room2-0, from: [1.2, 7.2], to: [6.8, 7.2], surface: { pattern: noise, colour: [175, 170, 165], scale_m: 1.5 } }
  - { name: room2-1, from: [6.8, 7.2], to: [6.8, 10.8], surface: { pattern: noise, colour: [165, 165, 175], scale_m: 1.5 } }
  - { name: room2-2, from: [6.8, 10.8], to: [1.2, 10.8], surface: { pattern: noise, colour: [168, 160, 172], scale_m: 1.5 } }
  - { name: room2-3, from: [1.2, 10.8], to: [1.2, 7.2], surface: { pattern: noise, colour: [170, 170, 160], scale_m: 1.5 } }
  - { name: room3-0, from: [9.2, 7.2], to: [14.8, 7.2], surface: { pattern: noise, colour: [165, 165, 175], scale_m: 1.5 } }
  - { name: room3-1, from: [14.8, 7.2], to: [14.8, 10.8], surface: { pattern: noise, colour: [168, 160, 172], scale_m: 1.5 } }
  - { name: room3-2, from: [14.8, 10.8], to: [9.2, 10.8], surface: { pattern: noise, colour: [170, 170, 160], scale_m: 1.5 } }
  - { name: room3-3, from: [9.2, 10.8], to: [9.2, 7.2], surface: { pattern: noise, colour: [160, 175, 170], scale_m: 1.5 } }
rectangles:
  - { name: poster-outer-0, wall: outer-0, side: left, u: 5.78, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/building.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-outer-0, wall: outer-0, side: left, u: 12.05, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-outer-1, wall: outer-1, side: left, u: 4.45, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/fruits.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-outer-1, wall: outer-1, side: left, u: 9.38, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-outer-2, wall: outer-2, side: left, u: 5.78, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/starry_night.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-outer-2, wall: outer-2, side: left, u: 12.05, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-outer-3, wall: outer-3, side: left, u: 4.45, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/baboon.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-outer-3, wall: outer-3, side: left, u: 9.38, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room0-0, wall: room0-0, side: right, u: 1.52, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/home.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room0-0, wall: room0-0, side: right, u: 3.51, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room0-1, wall: room0-1, side: right, u: 0.85, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/messi5.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room0-1, wall: room0-1, side: right, u: 2.18, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room0-2, wall: room0-2, side: right, u: 1.52, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/graf1.png, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room0-2, wall: room0-2, side: right, u: 3.51, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room0-3, wall: room0-3, side: right, u: 0.85, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/box.png, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room0-3, wall: room0-3, side: right, u: 2.18, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room1-0, wall: room1-0, side: right, u: 1.52, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/aero1.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room1-0, wall: room1-0, side: right, u: 3.51, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room1-1, wall: room1-1, side: right, u: 0.85, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/leuvenA.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room1-1, wall: room1-1, side: right, u: 2.18, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room1-2, wall: room1-2, side: right, u: 1.52, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/pic1.png, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room1-2, wall: room1-2, side: right, u: 3.51, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room1-3, wall: room1-3, side: right, u: 0.85, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/smarties.png, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room1-3, wall: room1-3, side: right, u: 2.18, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room2-0, wall: room2-0, side: right, u: 1.52, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/board.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room2-0, wall: room2-0, side: right, u: 3.51, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room2-1, wall: room2-1, side: right, u: 0.85, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/stuff.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room2-1, wall: room2-1, side: right, u: 2.18, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room2-2, wall: room2-2, side: right, u: 1.52, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/apple.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room2-2, wall: room2-2, side: right, u: 3.51, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room2-3, wall: room2-3, side: right, u: 0.85, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/building.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room2-3, wall: room2-3, side: right, u: 2.18, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room3-0, wall: room3-0, side: right, u: 1.52, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/fruits.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room3-0, wall: room3-0, side: right, u: 3.51, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room3-1, wall: room3-1, side: right, u: 0.85, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/starry_night.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room3-1, wall: room3-1, side: right, u: 2.18, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room3-2, wall: room3-2, side: right, u: 1.52, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/baboon.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room3-2, wall: room3-2, side: right, u: 3.51, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  - { name: poster-room3-3, wall: room3-3, side: right, u: 0.85, z: 1.0, width: 0.7, height: 0.5, image: /usr/share/doc/opencv-doc/examples/data/home.jpg, border_m: 0.03, border_colour: [25, 25, 25] }
  - { name: door-room3-3, wall: room3-3, side: right, u: 2.18, z: 1.1, width: 0.45, height: 0.65, colour: [60, 55, 50], border_m: 0.06, border_colour: [235, 235, 230] }
  # Notice boards where the loop's legs (and the middle corridor from the
  # south) end, so that a robot driving a leg sees a marker ahead to the end.
  - { name: notice-se, wall: outer-1, side: left, u: 0.8, z: 0.9, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/butterfly.jpg, border_m: 0.04, border_colour: [30, 60, 120] }
  - { name: notice-ne, wall: outer-2, side: left, u: 0.8, z: 0.9, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/HappyFish.jpg, border_m: 0.04, border_colour: [30, 60, 120] }
  - { name: notice-n-middle, wall: outer-2, side: left, u: 8.8, z: 0.9, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/aero3.jpg, border_m: 0.04, border_colour: [30, 60, 120] }
  - { name: notice-nw, wall: outer-3, side: left, u: 0.8, z: 0.9, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/blox.jpg, border_m: 0.04, border_colour: [30, 60, 120] }
  - { name: notice-sw, wall: outer-0, side: left, u: 0.8, z: 0.9, width: 0.8, height: 0.6, image: /usr/share/doc/opencv-doc/examples/data/ellipses.jpg, border_m: 0.04, border_colour: [30, 60, 120] }
patches:
  - { name: sign-room0-0, wall: room0-0, side: right, u: 2.80, z: 1.8, width: 0.25, height: 0.25, colour: [30, 30, 210] }
  - { name: sign-room0-1, wall: room0-1, side: right, u: 1.80, z: 1.8, width: 0.25, height: 0.25, colour: [40, 180, 40] }
  - { name: sign-room0-2, wall: room0-2, side: right, u: 2.80, z: 1.8, width: 0.25, height: 0.25, colour: [200, 60, 20] }
  - { name: sign-room0-3, wall: room0-3, side: right, u: 1.80, z: 1.8, width: 0.25, height: 0.25, colour: [20, 200, 220] }
  - { name: sign-room1-0, wall: room1-0, side: right, u: 2.80, z: 1.8, width: 0.25, height: 0.25, colour: [30, 30, 210] }
  - { name: sign-room1-1, wall: room1-1, side: right, u: 1.80, z: 1.8, width: 0.25, height: 0.25, colour: [40, 180, 40] }
  - { name: sign-room1-2, wall: room1-2, side: right, u: 2.80, z: 1.8, width: 0.25, height: 0.25, colour: [200, 60, 20] }
  - { name: sign-room1-3, wall: room1-3, side: right, u: 1.80, z: 1.8, width: 0.25, height: 0.25, colour: [20, 200, 220] }
  - { name: sign-room2-0, wall: room2-0, side: right, u: 2.80, z: 1.8, width: 0.25, height: 0.25, colour: [30, 30, 210] }
  - { name: sign-room2-1, wall: room2-1, side: right, u: 1.80, z: 1.8, width: 0.25, height: 0.25, colour: [40, 180, 40] }
  - { name: sign-room2-2, wall: room2-2, side: right, u: 2.80, z: 1.8, width: 0.25, height: 0.25, colour: [200, 60, 20] }
  - { name: sign-room2-3, wall: room2-3, side: right, u: 1.80, z: 1.8, width: 0.25, height: 0.25, colour: [20, 200, 220] }
  - { name: sign-room3-0, wall: room3-0, side: right, u: 2.80, z: 1.8, width: 0.25, height: 0.25, colour: [30, 30, 210] }
  - { name: sign-room3-1, wall: room3-1, side: right, u: 1.80, z: 1.8, width: 0.25, height: 0.25, colour: [40, 180, 40] }
  - { name: sign-room3-2, wall: room3-2, side: right, u: 2.80, z: 1.8, width: 0.25, height: 0.25, colour: [200, 60, 20] }
  - { name: sign-room3-3, wall: room3-3, side: right, u: 1.80, z: 1.8, width: 0.25, height: 0.25, colour: [20, 200, 220] }
# The guide's routes (tools/nomad-sim/guide.hpp). Corridor centre lines: the
# loop at y = 0 and 12, x = 0 and 16; the middle corridors at x = 8 and
# y = 6, crossing at (8, 6). `loop` goes round counter-clockwise and, back
# at its start, turns east again and drives on over its own first metres:
# teaching meets its start again (a convergence). `shortcut` starts on the
# loop, follows it east, leaves it north through the middle corridor at
# (8, 0) (a divergence) and rejoins it westbound at (8, 12) (a convergence
# with `loop`). Waypoints are [x, y] or { at: [x, y], turret_deg: D }; marks
# name a waypoint by its index.
routes:
  - name: loop
    start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
    speed_mps: 0.45
    waypoints: [[8.0, 0.0], [16.0, 0.0], [16.0, 6.0], [16.0, 12.0], [8.0, 12.0], [0.0, 12.0], [0.0, 6.0], [0.0, 0.0], [3.0, 0.0]]
    marks:
      - { name: mail-room, waypoint: 0 }
      - { name: east-hall, waypoint: 2 }
      - { name: library, waypoint: 4 }
      - { name: west-hall, waypoint: 6 }
      - { name: home, waypoint: 8 }
  - name: shortcut
    start: { x: 3.0, y: 0.0, heading_deg: 0.0 }
    speed_mps: 0.45
    waypoints: [[8.0, 0.0], [8.0, 6.0], [8.0, 12.0], [3.0, 12.0]]
    marks:
      - { name: crossing, waypoint: 1 }
      - { name: reading-room, waypoint: 3 }
  # The demo's loop (tools/demo.sh), 31 m so that teaching and a repeat of
  # every place fit in its 3 minutes: round room0 counter-clockwise, east
  # along y = 0, north through the middle corridor at x = 8, west along the
  # middle corridor at y = 6, south down x = 0, and east again over its own
  # first 3 m (a convergence, as `loop`).
  - name: west_loop
    start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
    speed_mps: 0.45
    waypoints: [[8.0, 0.0], [8.0, 6.0], [0.0, 6.0], [0.0, 0.0], [3.0, 0.0]]
    marks:
      - { name: mail-room, waypoint: 0 }
      - { name: crossing, waypoint: 1 }
      - { name: west-hall, waypoint: 2 }
      - { name: home, waypoint: 4 }

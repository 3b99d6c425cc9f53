%YAML:1.0
# navd against nomad-sim (tools/demo.sh): the robot link is the simulator's
# pty and the camera is its rendered frame stream, both reached through the
# paths the demo asks nomad-sim to use.
# The camera at 15 fps, as the e2e tests and navbench run it (what the
# Teacher's and Repeater's frame counts are tuned for; nomad-sim's stream
# default is 30). Grey: the Repeater tracks grey SSD patches only.
camera:
  source: sim
  device: /tmp/navd-demo/camera.sock
  fps: 15
robot:
  port: /tmp/navd-demo/robot.pty
  baud: 38400
  motion_timeout_s: 2
control:
  socket: /tmp/navd-demo/control.sock
map:
  file: /tmp/navd-demo/map.navmap
lock_memory: false

%YAML:1.0
# navd against nomad-sim (tools/demo.sh): the robot link is the simulator's
# pty and the camera is its rendered frame stream, both reached through the
# paths the demo asks nomad-sim to use.
camera:
  source: sim
  device: /tmp/navd-demo/camera.sock
robot:
  port: /tmp/navd-demo/robot.pty
  baud: 38400
  motion_timeout_s: 2
control:
  socket: /tmp/navd-demo/control.sock
map:
  file: /tmp/navd-demo/map.navmap
lock_memory: false

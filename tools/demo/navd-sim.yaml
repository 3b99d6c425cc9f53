%YAML:1.0
# navd against nomad-sim (tools/demo.sh): the robot link is the simulator's
# pty, reached through the symlink the demo asks nomad-sim to make.
camera:
  source: synthetic
robot:
  port: /tmp/navd-demo/robot.pty
  baud: 38400
  motion_timeout_s: 2.0
control:
  socket: /tmp/navd-demo/control.sock
lock_memory: false

%YAML:1.0
# navd's default configuration. Every key is checked: an unknown key or a
# value out of range stops navd with a message naming the key and this file.
# Comments go on lines of their own: OpenCV's YAML reader keeps a trailing
# comment as part of an unquoted string.
camera:
  # synthetic | v4l2 | sequence | sim
  source: synthetic
  # v4l2: /dev/video0 or an index; sequence: an image directory or a video;
  # sim: nomad-sim's camera socket
  device: ""
  # v4l2 pixel format (YUYV, MJPG, ...); empty: the driver's choice
  fourcc: ""
  # gray | bgr
  format: gray
  width: 640
  height: 480
  fps: 30
  pool_slots: 8
  stall_timeout_s: 1.0
# Per loop: rate, CPU (-1: any), SCHED_FIFO priority (0: normal), and
# spin_us: spin that long before each deadline instead of sleeping (for
# machines whose idle wake-up is slow; costs that much CPU per cycle).
tracking:
  rate_hz: 30
  cpu: -1
  fifo_priority: 60
  spin_us: 0
predictor:
  rate_hz: 10
  cpu: -1
  fifo_priority: 40
  spin_us: 0
servo:
  rate_hz: 20
  cpu: -1
  fifo_priority: 70
  spin_us: 0
robot:
  # e.g. /dev/ttyS0; empty = dry run without a robot
  port: ""
  baud: 9600
  motion_timeout_s: 2.0
  max_trans_mps: 0.508
  max_steer_radps: 0.785
  max_turret_radps: 0.785
  command_stale_s: 0.5
control:
  socket: /run/navd/control.sock
log:
  level: info
lock_memory: true

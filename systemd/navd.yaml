%YAML:1.0
# navd's default configuration. Every key is checked: an unknown key or a
# value out of range stops navd with a message naming the key and this file.
# A key may appear once; a comment may follow a value after a space.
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
  # no frame for this long is a stalled camera: a moving robot stops
  stall_timeout_s: 1.0
  # the capture thread's CPU (-1: any) and SCHED_FIFO priority (0: normal)
  cpu: -1
  fifo_priority: 50
  # OpenCV calibration YAML with the turret mount (mount_height_m,
  # mount_forward_m, tilt_deg); empty: the Nomad camera's nominal values
  calibration: ""
# The map store: one file, journaled as teaching happens (systemd's
# StateDirectory)
map:
  file: /var/lib/navd/map.navmap
# Teaching: a marker appears after appear_frames tracked frames and
# disappears after disappear_frames lost ones (flicker makes no key scene);
# a convergence the map builder proposes merges only when the operator
# confirms it (navctl junction accept), or unasked at or above
# auto_confirm_score (off: never)
teach:
  appear_frames: 3
  disappear_frames: 3
  auto_confirm_score: off
# Marker search while teaching: colour_rectangles also finds rectangles on
# colour edges (colour signs with little grey contrast; needs camera.format
# bgr), tracked and re-found on colour; off: grey edges only
search:
  colour_rectangles: false
# Repeating: the robot is held (blocked until stopped) when its odometry
# strays further than max_off_trail_m from the taught trail (0: never; not
# 0.3: at 7.5 Hz the base still drives 0.62 m off on some repeats and would
# be held there for good); short of it, it slows so that it can stop
repeat:
  max_off_trail_m: 0.75
  # A next marker set found by a search is refused when the odometry (or
  # the trail frame, once enough views placed it) puts its key scene
  # further than this from the robot (a repeating texture looks right from
  # the wrong place); handoffs while moving begin up to 0.51 m short
  refind_max_apart_m: 0.75
  # A repeat servoing with the robot still by its odometry (5 cm, 1 degree
  # of turret) and no key scene passed for this long fails, the note saying
  # so (a law standing short of its tolerance never ends by itself); as
  # long as a blocked search may last, 30-600 (a goal's final phase may
  # stand that still through its 25 s settle)
  no_progress_s: 30
# Per loop: rate, CPU (-1: any), SCHED_FIFO priority (0: normal), and
# spin_us: spin that long before each deadline instead of sleeping (for
# machines whose idle wake-up is slow; costs that much CPU per cycle).
tracking:
  rate_hz: 30
  cpu: -1
  fifo_priority: 60
  spin_us: 0
# The predictor runs at the tracking loop's rate: at 10 Hz against 15 fps
# its answers are 1-3 frames old when a frame uses them, and in the
# simulator two frames old lost building_loop's home repeat (8 handoffs
# after gaps failed). A step costs 20-40 us.
predictor:
  rate_hz: 30
  cpu: -1
  fifo_priority: 40
  spin_us: 0
# servo.rate_hz is left out on purpose: navd then picks the fastest of 20,
# 15, 10 or 5 Hz at which one exchange (vm command plus state reply, 10 bits
# a byte at robot.baud) fills at most 65% of the period: 10 Hz at 9600 baud
# with the sonars, 20 Hz at 38400. A rate the line cannot carry is refused.
servo:
  cpu: -1
  fifo_priority: 70
  spin_us: 0
robot:
  # e.g. /dev/ttyS0; empty = dry run without a robot
  port: ""
  baud: 9600
  # the robot's own stop (conf_tm) when navd falls silent: whole seconds >= 1
  motion_timeout_s: 2
  max_trans_mps: 0.508
  max_steer_radps: 0.785
  max_turret_radps: 0.785
  max_trans_accel: 0.762
  max_steer_accel: 1.57
  max_turret_accel: 1.57
  # robot.reply_timeout_ms is left out: the wire time plus 20 ms (or 30%)
  # the tracking loop's command older than this stops the robot (< motion timeout).
  # A stalled camera stops the robot this long after its last frame: 0.15 s meets
  # the 200 ms stop bound (measured 172 ms, tests/e2e/test_repeat_faults.cpp) and
  # rides out one late frame at 15 fps. The built-in default is 0.5 s.
  command_stale_s: 0.15
  # no good exchange for this long: link lost, fault latched (< motion timeout);
  # single losses only lower the link quality (status) and are ridden out
  link_lost_s: 1.5
  # hold while a sonar sees something within obstacle_margin_m + v^2/2a in the
  # direction of travel; resume after obstacle_clear_s clear. The sonars
  # lengthen the state packet (see servo.rate_hz above).
  sonar_hold: true
  obstacle_margin_m: 0.35
  obstacle_clear_s: 1.0
control:
  socket: /run/navd/control.sock
log:
  level: info
lock_memory: true
# Operator input: evdev devices, best by their stable names
# (/dev/input/by-id/usb-...-event-kbd for a button box or keypad,
# ...-event-joystick for a gamepad; `evtest` shows the codes). Empty: none.
# Both are read through the whole map, so a button may sit on either; a
# device that goes away stops teleop and is reopened when it comes back.
input:
  device: ""
  gamepad: ""
  # a code, a KEY_/BTN_ name (KEY_SPACE, BTN_SOUTH, ...) or none
  keys:
    teach: KEY_T
    mark: KEY_M
    repeat: KEY_R
    stop: KEY_SPACE
    # teleop only while this is held
    deadman: BTN_TL
  # full deflection gives `scale` (m/s, rad/s; negative reverses the stick),
  # nothing inside `deadzone` (a fraction of half the travel); min and max
  # only for a device that cannot report its range
  axes:
    trans:
      code: ABS_Y
      scale: -0.3
      deadzone: 0.15
    steer:
      code: ABS_X
      scale: -0.5
      deadzone: 0.15
    turret:
      code: ABS_RX
      scale: -0.5
      deadzone: 0.15

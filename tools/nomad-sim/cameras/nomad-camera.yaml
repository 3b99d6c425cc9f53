%YAML:1.0
# The turret camera, in OpenCV's calibration layout (what
# opencv_interactive-calibration writes), plus its mount on the turret.
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
  rows: 3
  cols: 3
  dt: d
  data: [ 520.0, 0.0, 319.5, 0.0, 520.0, 239.5, 0.0, 0.0, 1.0 ]
distortion_coefficients: !!opencv-matrix
  rows: 1
  cols: 5
  dt: d
  data: [ -0.08, 0.02, 0.0, 0.0, 0.0 ]
mount_height_m: 1.05
mount_forward_m: 0.12
tilt_deg: 0.0

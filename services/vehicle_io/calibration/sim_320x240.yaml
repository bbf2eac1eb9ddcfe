# The simulator's camera (config camera: 320x240, hfov 90 deg) as a ROS camera_calibration file:
# fx = fy = 160, zero distortion. ROS and OpenCV put pixel centres at integer coordinates, so the
# image centre is cx = 159.5, cy = 119.5 here (common.camera.Intrinsics: 160, 120).
image_width: 320
image_height: 240
camera_name: skyservo_sim
camera_matrix:
  rows: 3
  cols: 3
  data: [160.0, 0.0, 159.5, 0.0, 160.0, 119.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [160.0, 0.0, 159.5, 0.0, 0.0, 160.0, 119.5, 0.0, 0.0, 0.0, 1.0, 0.0]

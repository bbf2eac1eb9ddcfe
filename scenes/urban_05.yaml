# Dense urban scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: urban_05
description: 'Dense urban scatter, start facing away: 12 blocks of 10-22 m, 20-80 m tall, turned 0-90 deg; start
  yaw 180 deg (the goal is behind the vehicle). Free path: the checker''s shortest 10 m wide corridor runs via (29,
  -13), (61, -16), (88, -32) (134 m); the widest start-goal corridor is 43 m, via (2, -68), (61, -98), (130, -88).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 180.0
goal:
  position: [120, -30, 10.0]
  radius: 3.0
time_limit_s: 200
buildings:
- center: [79.2, 39.0]
  size: [11.2, 16.1, 49.0]
  yaw_deg: 19.0
  color: [0.74, 0.69, 0.52]
  texture: glass
- center: [72.3, 9.4]
  size: [12.4, 13.2, 73.0]
  yaw_deg: 29.0
  color: [0.62, 0.62, 0.61]
  texture: glass
- center: [57.3, -34.6]
  size: [12.6, 18.7, 28.0]
  yaw_deg: 34.0
  color: [0.6, 0.64, 0.61]
  texture: glass
- center: [81.0, -49.4]
  size: [13.1, 16.7, 58.0]
  yaw_deg: 15.0
  color: [0.66, 0.66, 0.58]
  texture: brick
- center: [27.7, 27.0]
  size: [15.9, 15.1, 28.0]
  yaw_deg: 23.0
  color: [0.53, 0.65, 0.68]
  texture: brick
- center: [26.0, -45.3]
  size: [13.3, 20.1, 76.0]
  yaw_deg: 28.0
  color: [0.47, 0.6, 0.76]
  texture: glass
- center: [106.1, -3.4]
  size: [12.5, 17.0, 52.0]
  yaw_deg: 59.0
  color: [0.76, 0.72, 0.57]
  texture: office
- center: [45.8, -65.3]
  size: [21.6, 15.5, 22.0]
  yaw_deg: 67.0
  color: [0.42, 0.55, 0.54]
  texture: office
- center: [108.0, 35.2]
  size: [12.6, 14.2, 50.0]
  yaw_deg: 3.0
  color: [0.67, 0.43, 0.31]
  texture: brick
- center: [109.4, -62.4]
  size: [20.6, 13.7, 57.0]
  yaw_deg: 82.0
  color: [0.43, 0.5, 0.59]
  texture: brick
- center: [82.0, -15.4]
  size: [14.3, 18.4, 28.0]
  yaw_deg: 49.0
  color: [0.54, 0.66, 0.73]
  texture: brick
- center: [40.4, 3.0]
  size: [15.2, 20.7, 54.0]
  yaw_deg: 21.0
  color: [0.67, 0.59, 0.54]
  texture: glass

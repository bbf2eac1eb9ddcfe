# Dense urban scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: urban_03
description: 'Dense urban scatter: 10 blocks of 10-22 m, 20-80 m tall, turned 0-90 deg, over the start-goal corridor.
  Free path: the checker''s shortest 10 m wide corridor runs via (18, -41), (60, -50), (102, -35) (190 m); the widest
  start-goal corridor is 37 m, via (14, 56), (66, 74), (118, 53).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [130, 0, 10.0]
  radius: 3.0
time_limit_s: 200
buildings:
- center: [56.6, -24.8]
  size: [12.2, 20.3, 51.0]
  yaw_deg: 9.0
  color: [0.64, 0.6, 0.51]
  texture: concrete
- center: [70.9, 21.6]
  size: [15.3, 21.5, 37.0]
  yaw_deg: 28.0
  color: [0.6, 0.54, 0.56]
  texture: glass
- center: [85.2, -27.3]
  size: [10.4, 20.2, 45.0]
  yaw_deg: 19.0
  color: [0.71, 0.64, 0.49]
  texture: glass
- center: [102.0, 1.0]
  size: [21.8, 12.2, 44.0]
  yaw_deg: 11.0
  color: [0.67, 0.6, 0.53]
  texture: brick
- center: [31.7, 27.2]
  size: [15.6, 21.9, 34.0]
  yaw_deg: 77.0
  color: [0.57, 0.59, 0.69]
  texture: office
- center: [92.8, 35.7]
  size: [16.5, 14.4, 30.0]
  yaw_deg: 8.0
  color: [0.49, 0.62, 0.67]
  texture: glass
- center: [32.5, -34.6]
  size: [16.1, 15.0, 76.0]
  yaw_deg: 20.0
  color: [0.61, 0.58, 0.53]
  texture: glass
- center: [112.7, -43.9]
  size: [20.5, 13.7, 54.0]
  yaw_deg: 45.0
  color: [0.58, 0.63, 0.61]
  texture: glass
- center: [41.8, 2.1]
  size: [21.9, 18.1, 46.0]
  yaw_deg: 25.0
  color: [0.75, 0.68, 0.56]
  texture: brick
- center: [54.2, 43.1]
  size: [12.9, 21.8, 28.0]
  yaw_deg: 26.0
  color: [0.55, 0.66, 0.67]
  texture: brick

# Dense urban scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: urban_02
description: 'Dense urban grid turned 20 deg: 12 blocks 22 x 20 m (25-80 m tall), streets 14-16 m wide along and
  across the turned grid; start yaw -20 deg, the goal lies across the grid''s streets, so the path must change streets.
  Free path: the checker''s shortest 10 m wide corridor runs via (33, -22), (70, -13), (108, -2) (167 m); the widest
  start-goal corridor is 31 m, via (30, -51), (85, -65), (136, -40).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: -20.0
goal:
  position: [145, 5, 10.0]
  radius: 3.0
time_limit_s: 200
buildings:
- center: [57.9, -36.4]
  size: [22, 20, 49.0]
  yaw_deg: 20.0
  color: [0.65, 0.6, 0.62]
  texture: office
- center: [46.3, -4.4]
  size: [22, 20, 57.0]
  yaw_deg: 20.0
  color: [0.72, 0.43, 0.39]
  texture: brick
- center: [34.7, 27.5]
  size: [22, 20, 28.0]
  yaw_deg: 20.0
  color: [0.6, 0.61, 0.52]
  texture: office
- center: [23.1, 59.5]
  size: [22, 20, 31.0]
  yaw_deg: 20.0
  color: [0.49, 0.54, 0.53]
  texture: glass
- center: [91.8, -24.1]
  size: [22, 20, 55.0]
  yaw_deg: 20.0
  color: [0.48, 0.46, 0.57]
  texture: brick
- center: [80.1, 7.9]
  size: [22, 20, 65.0]
  yaw_deg: 20.0
  color: [0.64, 0.59, 0.48]
  texture: concrete
- center: [68.5, 39.8]
  size: [22, 20, 69.0]
  yaw_deg: 20.0
  color: [0.52, 0.62, 0.77]
  texture: office
- center: [56.9, 71.8]
  size: [22, 20, 54.0]
  yaw_deg: 20.0
  color: [0.42, 0.46, 0.54]
  texture: glass
- center: [125.6, -11.8]
  size: [22, 20, 52.0]
  yaw_deg: 20.0
  color: [0.58, 0.63, 0.62]
  texture: concrete
- center: [114.0, 20.2]
  size: [22, 20, 39.0]
  yaw_deg: 20.0
  color: [0.48, 0.59, 0.69]
  texture: concrete
- center: [102.3, 52.1]
  size: [22, 20, 67.0]
  yaw_deg: 20.0
  color: [0.78, 0.66, 0.55]
  texture: glass
- center: [90.7, 84.1]
  size: [22, 20, 56.0]
  yaw_deg: 20.0
  color: [0.6, 0.63, 0.65]
  texture: brick

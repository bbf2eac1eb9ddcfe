# Dense urban scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: urban_04
description: 'Dense urban rows turned 10 deg: two rows of four 20 x 20 m blocks leave a 12 m wide alley along the
  10 deg bearing, the goal lies at its far end; one more block south-west of the start. Free path: the checker''s
  shortest 10 m wide corridor runs via (32, 5), (63, 11), (94, 16) (134 m); the widest start-goal corridor is 19
  m, via (21, 41), (67, 48), (112, 56).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [125, 22, 10.0]
  radius: 3.0
time_limit_s: 200
buildings:
- center: [42.2, -8.8]
  size: [20, 20, 64.0]
  yaw_deg: 10.0
  color: [0.65, 0.38, 0.33]
  texture: concrete
- center: [36.6, 22.7]
  size: [20, 20, 63.0]
  yaw_deg: 10.0
  color: [0.76, 0.67, 0.55]
  texture: office
- center: [65.8, -4.6]
  size: [20, 20, 36.0]
  yaw_deg: 10.0
  color: [0.68, 0.45, 0.37]
  texture: concrete
- center: [60.2, 26.9]
  size: [20, 20, 28.0]
  yaw_deg: 10.0
  color: [0.52, 0.61, 0.7]
  texture: concrete
- center: [89.4, -0.5]
  size: [20, 20, 65.0]
  yaw_deg: 10.0
  color: [0.63, 0.6, 0.62]
  texture: concrete
- center: [83.9, 31.0]
  size: [20, 20, 56.0]
  yaw_deg: 10.0
  color: [0.67, 0.58, 0.49]
  texture: glass
- center: [113.1, 3.7]
  size: [20, 20, 63.0]
  yaw_deg: 10.0
  color: [0.65, 0.62, 0.55]
  texture: glass
- center: [107.5, 35.2]
  size: [20, 20, 64.0]
  yaw_deg: 10.0
  color: [0.66, 0.44, 0.34]
  texture: concrete
- center: [18, -40]
  size: [16, 16, 40.0]
  yaw_deg: 0.0
  color: [0.68, 0.42, 0.34]
  texture: brick

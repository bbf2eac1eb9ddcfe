# Dense urban scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: urban_01
description: 'Dense urban grid: 9 blocks 22 x 22 m (25-80 m tall) on a 38 m pitch, axis-aligned, the middle row''s
  3 blocks (y -11..11) on the line; streets 16 m wide run east-west at y -27..-11 and 11..27 and north-south between
  the columns. Free path: the checker''s shortest 10 m wide corridor runs via (33, 16), (72, 16), (111, 16) (157
  m); the widest start-goal corridor is 32 m, via (16, -59), (77, -65), (140, -59).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [140, 0, 10.0]
  radius: 3.0
time_limit_s: 200
buildings:
- center: [40.0, -38.0]
  size: [22, 22, 42.0]
  yaw_deg: 0.0
  color: [0.77, 0.69, 0.52]
  texture: concrete
- center: [40.0, 0.0]
  size: [22, 22, 45.0]
  yaw_deg: 0.0
  color: [0.48, 0.49, 0.61]
  texture: glass
- center: [40.0, 38.0]
  size: [22, 22, 62.0]
  yaw_deg: 0.0
  color: [0.76, 0.68, 0.49]
  texture: office
- center: [78.0, -38.0]
  size: [22, 22, 70.0]
  yaw_deg: 0.0
  color: [0.45, 0.49, 0.55]
  texture: concrete
- center: [78.0, 0.0]
  size: [22, 22, 50.0]
  yaw_deg: 0.0
  color: [0.68, 0.41, 0.3]
  texture: brick
- center: [78.0, 38.0]
  size: [22, 22, 44.0]
  yaw_deg: 0.0
  color: [0.55, 0.65, 0.74]
  texture: office
- center: [116.0, -38.0]
  size: [22, 22, 62.0]
  yaw_deg: 0.0
  color: [0.71, 0.39, 0.35]
  texture: glass
- center: [116.0, 0.0]
  size: [22, 22, 79.0]
  yaw_deg: 0.0
  color: [0.47, 0.49, 0.56]
  texture: brick
- center: [116.0, 38.0]
  size: [22, 22, 35.0]
  yaw_deg: 0.0
  color: [0.76, 0.67, 0.54]
  texture: brick

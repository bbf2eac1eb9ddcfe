# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_05
description: 'Wide facade with competing towers behind: a 56 m wide brick block (x 41-59, y -32..24, 70 m), then
  a glass tower north-behind (x 82-102, y 20-44) and an office tower south-behind (x 88-104, y -40..-20). Start
  yaw -10 deg. Free path: around the north end (y > 24) then down the 23 m gap between the facade and the north
  tower, or around the south end (y < -32) through the 29 m gap to the south tower; both join the 40 m gap (y -20..20)
  between the rear towers that leads to the goal. Checker: widest start-goal corridor 69 m (the 10 m corridor''s
  grid path is 152 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: -10.0
goal:
  position: [130, 5, 10.0]
  radius: 3.0
time_limit_s: 190
buildings:
- center: [50, -4]
  size: [18, 56, 70.0]
  yaw_deg: 0.0
  color: [0.72, 0.46, 0.36]
  texture: brick
- center: [92, 32]
  size: [20, 24, 65.0]
  yaw_deg: 0.0
  color: [0.52, 0.62, 0.72]
  texture: glass
- center: [96, -30]
  size: [16, 20, 55.0]
  yaw_deg: 0.0
  color: [0.62, 0.58, 0.52]
  texture: office

# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_07
description: 'Rotated blocks: a 30 x 14 m glass block turned 45 deg straddles the line 37 m ahead (centre (52, 0));
  a brick block turned -30 deg sits north-behind at (92, 22). Free path: around either end of the rotated block
  (south is open; north leaves a 20 m gap to the second block), then straight to the goal. Checker: widest start-goal
  corridor 51 m (the 10 m corridor''s grid path is 137 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [120, 0, 10.0]
  radius: 3.0
time_limit_s: 180
buildings:
- center: [52, 0]
  size: [30, 14, 66.0]
  yaw_deg: 45.0
  color: [0.5, 0.66, 0.74]
  texture: glass
- center: [92, 22]
  size: [24, 12, 58.0]
  yaw_deg: -30.0
  color: [0.68, 0.42, 0.34]
  texture: brick

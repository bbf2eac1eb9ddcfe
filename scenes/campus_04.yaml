# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_04
description: 'A building covering most of the view: one 76 m wide, 20 m deep, 80 m tall block (x 45-65, y -32..44)
  45 m ahead spans about 80 deg of the camera''s field. Free path: around its south end (y < -32, open), 12 m closer
  to the line than the north end (y > 44, open). Checker: widest start-goal corridor 80 m (the 10 m corridor''s
  grid path is 156 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [125, 0, 10.0]
  radius: 3.0
time_limit_s: 190
buildings:
- center: [55, 6]
  size: [20, 76, 80.0]
  yaw_deg: 0.0
  color: [0.66, 0.64, 0.6]
  texture: concrete

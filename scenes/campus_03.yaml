# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_03
description: 'Offset narrow passage, approach at an angle: two towers x 47-65, north y 13..57 (78 m), south y -48..1
  (72 m) leave a 12 m wide passage at y 1..13, north of the straight line; start yaw 15 deg. Free path: the 12 m
  passage (centre y = 7, 18 m long), or around the north end (y > 57) or south end (y < -48), both open. Checker:
  widest start-goal corridor 80 m (the 10 m corridor''s grid path is 118 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 15.0
goal:
  position: [115, 8, 10.0]
  radius: 3.0
time_limit_s: 180
buildings:
- center: [56, 35]
  size: [18, 44, 78.0]
  yaw_deg: 0.0
  color: [0.7, 0.66, 0.58]
  texture: office
- center: [56, -23.5]
  size: [18, 49, 72.0]
  yaw_deg: 0.0
  color: [0.4, 0.52, 0.66]
  texture: glass

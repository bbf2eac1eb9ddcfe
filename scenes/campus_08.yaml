# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_08
description: 'Rotated pair, start not facing the goal: two 40 x 14 m towers turned 22 deg (centres (48, 36) and
  (56, 4)) form a 19 m wide diagonal passage along the start-goal bearing (22 deg); start yaw 60 deg, 38 deg off
  the bearing. Free path: the 19 m passage, or around the north-west tower''s north side or the south-east tower''s
  south side (both open). Checker: widest start-goal corridor 66 m (the 10 m corridor''s grid path is 117 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 60.0
goal:
  position: [100, 40, 10.0]
  radius: 3.0
time_limit_s: 180
buildings:
- center: [48, 36]
  size: [40, 14, 70.0]
  yaw_deg: 22.0
  color: [0.62, 0.58, 0.52]
  texture: office
- center: [56, 4]
  size: [40, 14, 64.0]
  yaw_deg: 22.0
  color: [0.46, 0.56, 0.68]
  texture: glass

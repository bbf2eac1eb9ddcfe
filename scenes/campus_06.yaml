# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_06
description: 'Offset block: a 26 m wide tower offset north (x 40-56, y -3..23) clips the straight line by 3 m; a
  second tower south-behind (x 79-93, y -23..-5). Free path: slip south of the first tower (y < -3, open to the
  south) and north of the second (y > -5): the 23 m gap between them; north of both is open too. Checker: widest
  start-goal corridor 41 m (the 10 m corridor''s grid path is 117 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [110, 0, 10.0]
  radius: 3.0
time_limit_s: 170
buildings:
- center: [48, 10]
  size: [16, 26, 55.0]
  yaw_deg: 0.0
  color: [0.58, 0.6, 0.5]
  texture: office
- center: [86, -14]
  size: [14, 18, 62.0]
  yaw_deg: 0.0
  color: [0.62, 0.62, 0.6]
  texture: concrete

# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_09
description: 'Slalom: three towers alternate across the line: x 33-47 y -17..5, then (72, 10) 26 m wide turned 10
  deg, then (104, -8) turned -10 deg. Free path: weave north of the first, south of the second, north of the third;
  gaps between consecutive towers are 18 m and 17 m; going round them all on the south (y < -25) is open too. Checker:
  widest start-goal corridor 49 m (the 10 m corridor''s grid path is 157 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [135, 0, 10.0]
  radius: 3.0
time_limit_s: 200
buildings:
- center: [40, -6]
  size: [14, 22, 50.0]
  yaw_deg: 0.0
  color: [0.62, 0.62, 0.6]
  texture: concrete
- center: [72, 10]
  size: [14, 26, 68.0]
  yaw_deg: 10.0
  color: [0.64, 0.56, 0.48]
  texture: office
- center: [104, -8]
  size: [14, 22, 60.0]
  yaw_deg: -10.0
  color: [0.68, 0.42, 0.34]
  texture: brick

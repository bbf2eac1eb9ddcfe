# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_02
description: 'Narrow passage between two skyscrapers: 34 m long facades x 50-66, north tower y 7..41 (80 m), south
  tower y -41..-7 (75 m). Free path: straight through the 14 m wide passage on the line (y -7..7, 16 m long), or
  the long way round either tower (|y| > 41, open). Checker: widest start-goal corridor 80 m (the 10 m corridor''s
  grid path is 120 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [120, 0, 10.0]
  radius: 3.0
time_limit_s: 180
buildings:
- center: [58, 24]
  size: [16, 34, 80.0]
  yaw_deg: 0.0
  color: [0.52, 0.62, 0.72]
  texture: glass
- center: [58, -24]
  size: [16, 34, 75.0]
  yaw_deg: 0.0
  color: [0.62, 0.62, 0.6]
  texture: concrete

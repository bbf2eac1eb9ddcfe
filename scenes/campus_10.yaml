# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_10
description: 'Four towers turned 38 deg, goal north-east (bearing 38 deg), start yaw 90 deg (52 deg off the bearing).
  Towers (18 x 18 m, 14 x 14 m) at (40, 30), (62, 58), (70, 18), (30, 62); the line of attack hits the (40, 30)
  tower. Free path: pass that tower on its north-west side through the 15 m gap to the (30, 62) tower, turn south-east
  through the 17 m gap between (40, 30) and (62, 58), then pass south-east of (62, 58) to the goal; or go round
  the whole group. The (40, 30)-(70, 18) gap (11 m) and the (62, 58)-(30, 62) gap (10 m) are too tight to count.
  Checker: widest start-goal corridor 60 m (the 10 m corridor''s grid path is 144 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 90.0
goal:
  position: [95, 75, 10.0]
  radius: 3.0
time_limit_s: 190
buildings:
- center: [40, 30]
  size: [18, 18, 62.0]
  yaw_deg: 38.0
  color: [0.52, 0.62, 0.72]
  texture: glass
- center: [62, 58]
  size: [18, 18, 74.0]
  yaw_deg: 38.0
  color: [0.62, 0.58, 0.52]
  texture: office
- center: [70, 18]
  size: [16, 16, 52.0]
  yaw_deg: 38.0
  color: [0.68, 0.42, 0.34]
  texture: brick
- center: [30, 62]
  size: [14, 14, 45.0]
  yaw_deg: 38.0
  color: [0.62, 0.62, 0.6]
  texture: concrete

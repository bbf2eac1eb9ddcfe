# Campus scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: campus_01
description: 'Line of attack with competing towers behind: a 24 m wide, 60 m tall office tower across the line (x
  44-56, y -10..14) 44 m ahead, two taller towers behind it off either side (north x 76-92, y 16-32; south x 75-89,
  y -34..-20). Free path: around either end of the first tower, then back to the line through the 36 m gap (y -20..16)
  between the rear towers; the south end (y < -10) is the shorter way, open for > 40 m. Checker: widest start-goal
  corridor 61 m (the 10 m corridor''s grid path is 127 m).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [115, 0, 10.0]
  radius: 3.0
time_limit_s: 170
buildings:
- center: [50, 2]
  size: [12, 24, 60.0]
  yaw_deg: 0.0
  color: [0.62, 0.58, 0.52]
  texture: office
- center: [84, 24]
  size: [16, 16, 75.0]
  yaw_deg: 0.0
  color: [0.45, 0.58, 0.7]
  texture: glass
- center: [82, -27]
  size: [14, 14, 48.0]
  yaw_deg: 0.0
  color: [0.68, 0.42, 0.34]
  texture: brick

# Dense urban scene of the public suite (issue 3). Checked by `skyservo scenes check` / tests/test_scenes.py.
name: urban_06
description: 'Dense urban, long diagonal: 15 blocks of 10-22 m, 20-80 m tall, turned 0-90 deg, between the start
  and a goal 150 m to the north-east. Free path: the checker''s shortest 10 m wide corridor runs via (54, 0), (95,
  25), (123, 60) (214 m); the widest start-goal corridor is 46 m, via (62, -15), (127, -6), (138, 57).'
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start:
  position: [0.0, 0.0, 10.0]
  yaw_deg: 0.0
goal:
  position: [106, 106, 10.0]
  radius: 3.0
time_limit_s: 200
buildings:
- center: [108.3, 18.8]
  size: [11.5, 15.6, 32.0]
  yaw_deg: 12.0
  color: [0.59, 0.56, 0.48]
  texture: concrete
- center: [75.4, 21.5]
  size: [21.7, 11.8, 39.0]
  yaw_deg: 27.0
  color: [0.64, 0.57, 0.52]
  texture: brick
- center: [39.7, 54.8]
  size: [11.1, 11.0, 73.0]
  yaw_deg: 63.0
  color: [0.66, 0.54, 0.51]
  texture: office
- center: [45.8, 109.4]
  size: [20.7, 20.6, 45.0]
  yaw_deg: 22.0
  color: [0.42, 0.5, 0.58]
  texture: brick
- center: [81.8, 91.8]
  size: [10.2, 14.4, 77.0]
  yaw_deg: 59.0
  color: [0.48, 0.55, 0.52]
  texture: glass
- center: [106.9, 50.4]
  size: [16.8, 14.8, 35.0]
  yaw_deg: 60.0
  color: [0.55, 0.61, 0.72]
  texture: office
- center: [71.2, 59.9]
  size: [13.8, 15.5, 52.0]
  yaw_deg: 87.0
  color: [0.63, 0.67, 0.6]
  texture: concrete
- center: [27.4, 31.0]
  size: [11.4, 19.9, 51.0]
  yaw_deg: 7.0
  color: [0.47, 0.52, 0.61]
  texture: concrete
- center: [102.0, 74.4]
  size: [11.5, 20.8, 39.0]
  yaw_deg: 84.0
  color: [0.59, 0.64, 0.61]
  texture: glass
- center: [21.7, 82.7]
  size: [14.1, 13.0, 31.0]
  yaw_deg: 8.0
  color: [0.55, 0.65, 0.7]
  texture: glass
- center: [15.1, 108.5]
  size: [20.4, 13.0, 24.0]
  yaw_deg: 35.0
  color: [0.48, 0.65, 0.77]
  texture: office
- center: [48.6, 17.1]
  size: [20.2, 14.6, 45.0]
  yaw_deg: 70.0
  color: [0.66, 0.42, 0.3]
  texture: office
- center: [48.9, 83.0]
  size: [15.9, 18.5, 66.0]
  yaw_deg: 16.0
  color: [0.4, 0.52, 0.61]
  texture: brick
- center: [15.1, 55.4]
  size: [11.6, 13.2, 53.0]
  yaw_deg: 30.0
  color: [0.55, 0.58, 0.74]
  texture: glass
- center: [58.8, 39.1]
  size: [10.6, 13.4, 71.0]
  yaw_deg: 25.0
  color: [0.44, 0.52, 0.55]
  texture: brick

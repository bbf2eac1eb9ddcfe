# The street that goes nowhere: reaching the goal is the dead-ends issue's job, here the vehicle must
# stop, hold or leave safely (issue 23's dead-end test).
name: dead_end
description: >-
  A 12 m wide street between two 50 m long, 50 m tall blocks (x 10-60 m), closed at its far end by a
  wall across it (x 62-66 m, y -16..16 m); the goal 30 m beyond the wall, on the street's line.
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start: {position: [0.0, 0.0, 10.0], yaw_deg: 0.0}
goal: {position: [95.0, 0.0, 10.0], radius: 3.0}
time_limit_s: 60  # the end wall is reached at about 15 s: several approaches and retreats
buildings:
  - {center: [35.0, 11.0], size: [50.0, 10.0, 50.0], yaw_deg: 0.0, color: [0.60, 0.55, 0.50], texture: concrete}
  - {center: [35.0, -11.0], size: [50.0, 10.0, 50.0], yaw_deg: 0.0, color: [0.50, 0.58, 0.62], texture: glass}
  - {center: [64.0, 0.0], size: [4.0, 32.0, 50.0], yaw_deg: 0.0, color: [0.66, 0.60, 0.52], texture: concrete}

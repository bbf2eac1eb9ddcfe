# A start at a wall: 1.5 m from a long facade, facing it (issue 23's near-wall test).
name: near_wall
description: >-
  One 40 m wide, 10 m deep, 40 m tall block whose near facade is at x = 1.5 m, y -20..20 m; the vehicle
  starts at the origin facing it; the goal 30 m beyond the block, off its southern end.
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start: {position: [0.0, 0.0, 10.0], yaw_deg: 0.0}
goal: {position: [30.0, -30.0, 10.0], radius: 3.0}
time_limit_s: 120
buildings:
  - {center: [6.5, 0.0], size: [10.0, 40.0, 40.0], yaw_deg: 0.0, color: [0.62, 0.58, 0.52], texture: concrete}

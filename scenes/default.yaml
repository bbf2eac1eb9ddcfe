# Main demo: one wide high-rise square across the straight line from start to goal.
name: default
description: >-
  One wide high-rise (40 m across the flight line, 10 m deep, 60 m tall) stands 45-55 m
  east of the start, squarely between start and goal (100 m east), at 10 m flight
  altitude: too tall to climb over. Free path: around either end; the south end
  (y = -17 m) is 6 m closer to the straight line than the north end (y = +23 m).
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start: {position: [0.0, 0.0, 10.0], yaw_deg: 0.0}
goal: {position: [100.0, 0.0, 10.0], radius: 3.0}
time_limit_s: 150
buildings:
  - {center: [50.0, 3.0], size: [10.0, 40.0, 60.0], yaw_deg: 0.0, color: [0.62, 0.58, 0.52], texture: office}

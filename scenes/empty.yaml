# Sanity check: no obstacles, the goal straight ahead.
name: empty
description: >-
  No buildings. The goal is 40 m straight ahead (east) at the start altitude of 10 m.
  Free path: the whole straight line.
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start: {position: [0.0, 0.0, 10.0], yaw_deg: 0.0}
goal: {position: [40.0, 0.0, 10.0], radius: 3.0}
time_limit_s: 60
buildings: []

# A narrower tower head on: the mask is nearly symmetric, the controller must pick a side.
name: head_on
description: >-
  One 16 m wide, 12 m deep, 50 m tall tower centred on the straight line, 29-41 m east
  of the start; goal 70 m east at 10 m altitude. Free path: around either side
  (|y| > 8 m, keep a few metres more for clearance); neither side is shorter.
origin: {lat: 47.3769, lon: 8.5417, alt: 408.0}
start: {position: [0.0, 0.0, 10.0], yaw_deg: 0.0}
goal: {position: [70.0, 0.0, 10.0], radius: 3.0}
time_limit_s: 120
buildings:
  - {center: [35.0, 0.0], size: [12.0, 16.0, 50.0], yaw_deg: 0.0, color: [0.55, 0.62, 0.70], texture: glass}

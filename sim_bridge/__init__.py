"""Simulator bridge: box-city scenes, pybullet world, camera, airframes, episode records.

The modules here are pure (no Zenoh): scene (load/validate scene files), world (pybullet
DIRECT world with textured buildings), camera (TinyRenderer RGB / metric depth / building
labels at the body's attitude), vehicle (the kinematic 4-DoF point), airframe and
flight_controller (the rigid multirotor and its PX4-like cascade) and episode (goal / collision /
timeout checks and the trajectory.csv / result.json / scene.yaml outputs).
"""

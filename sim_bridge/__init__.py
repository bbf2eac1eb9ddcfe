"""Simulator bridge: box-city scenes, pybullet world, camera, kinematic quadrotor, episode records.

The modules here are pure (no Zenoh): scene (load/validate scene files), world (pybullet
DIRECT world with textured buildings), camera (TinyRenderer RGB / metric depth / building
labels), vehicle (4-DoF velocity-tracking quadrotor) and episode (goal / collision /
timeout checks and the trajectory.csv / result.json / scene.yaml outputs).
"""

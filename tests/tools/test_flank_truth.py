"""The flank study's truth: a level view's per-pixel depth ray-cast onto a scene's boxes and the ground."""
import math

import numpy as np
import pytest

from common.camera import Intrinsics
from deploy.studies.flank_truth import level_view_truth
from sim_bridge.scene import scene_from_dict


def _scene(buildings):
    return scene_from_dict({"name": "t", "origin": {"lat": 47.0, "lon": 8.0, "alt": 400.0},
                            "start": {"position": [0.0, 0.0, 10.0], "yaw_deg": 0.0},
                            "goal": {"position": [50.0, 0.0, 10.0], "radius": 3.0}, "time_limit_s": 60.0,
                            "buildings": buildings})


def test_a_box_ahead_the_ground_below_and_the_sky_above():
    intr = Intrinsics.from_hfov(64, 48, 90.0)
    # a face 20 m ahead (east), 30 m tall, 40 m wide; the camera 10 m up looking east
    scene = _scene([{"center": [25.0, 0.0], "size": [10.0, 40.0, 30.0], "yaw_deg": 0.0}])
    inv, kind = level_view_truth(intr, scene, (0.0, 0.0, 10.0), 0.0)
    cy, cx = intr.h // 2, intr.w // 2
    assert kind[cy, cx] == 2 and inv[cy, cx] == pytest.approx(1 / 20.0, rel=1e-6)  # depth along the axis
    assert inv[cy, 0] == pytest.approx(1 / 20.0, rel=1e-6)  # a plane facing the camera: one depth
    y = intr.normalized_grid()[1]
    r = intr.h - 1  # the bottom row sees the ground at Z = height / y, nearer than the face
    assert kind[r, cx] == 1 and inv[r, cx] == pytest.approx(y[r, cx] / 10.0, rel=1e-6)
    assert kind[0, cx] == 2  # the top row looks 37 deg up and meets the 30 m face 25 m up
    empty = _scene([])
    inv0, kind0 = level_view_truth(intr, empty, (0.0, 0.0, 10.0), 0.0)
    assert kind0[0, cx] == 0 and inv0[0, cx] == 0.0  # the sky: no depth


def test_a_turned_view_sees_the_box_at_its_side():
    intr = Intrinsics.from_hfov(64, 48, 90.0)
    scene = _scene([{"center": [25.0, 0.0], "size": [10.0, 80.0, 30.0], "yaw_deg": 0.0}])
    # heading north (yaw 90 deg): the face is to the right; the ray at x meets it 20 m east, 20 / x north
    inv, kind = level_view_truth(intr, scene, (0.0, 0.0, 10.0), math.pi / 2)
    x = intr.normalized_grid()[0]
    cy = intr.h // 2 - 1  # above the horizon: no ground
    right = int(np.argmax(x[cy]))
    assert kind[cy, right] == 2 and inv[cy, right] == pytest.approx(x[cy, right] / 20.0, rel=1e-6)
    assert kind[cy, intr.w // 2] == 0  # straight ahead, north: nothing

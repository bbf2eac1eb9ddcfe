"""Rectification to a level camera: the same building under any attitude, and no flow from rotation."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.camera import Intrinsics
from services.control.interaction import yaw_flow
from services.perception.flow import FlowEstimator
from services.perception.rectify import Rectifier
from sim_bridge.camera import Camera
from sim_bridge.scene import load_scene
from sim_bridge.world import World

SCENES = Path(__file__).resolve().parents[3] / "scenes"
INTR = Intrinsics.from_hfov(320, 240, 90.0)
ROTATION_FLOW_PX = 0.5  # the bound on what a pure rotation leaves, median over the building, px


@pytest.fixture(scope="module")
def world():
    w = World(load_scene(SCENES / "default.yaml"))
    yield w
    w.close()


def _view(world, roll=0.0, pitch=0.0, dyaw=0.0):
    sc = world.scene
    return Camera(INTR).render(world, sc.start.position, sc.start.yaw_rad + dyaw, roll, pitch)


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_a_level_camera_passes_untouched():
    r = Rectifier(INTR)
    img = np.zeros((240, 320, 3), np.uint8)
    assert r.homography(0.0, 0.0) is None and r.warp(img, None) is img and r.valid(None) is None
    assert r.homography(0.1, 0.0) is not None and Rectifier(INTR, 0.2).homography(0.0, 0.0) is not None


@pytest.mark.parametrize("roll,pitch", [(0.0, -0.35), (0.0, 0.2), (0.25, 0.0), (-0.2, -0.45)])
def test_the_rectified_view_shows_the_building_where_the_level_view_does(world, roll, pitch):
    _, _, level = _view(world)
    _, _, tilted = _view(world, roll, pitch)
    r = Rectifier(INTR)
    H = r.homography(roll, pitch)
    seen = r.valid(H)
    assert 0.4 < seen.mean() < 1.0  # a wedge of the level view was out of the tilted camera's sight
    rect = r.warp(tilted, H, nearest=True)
    assert _iou((rect > 0) & seen, (level > 0) & seen) > 0.97
    assert _iou(tilted > 0, level > 0) < 0.93  # unrectified, the mask would be somewhere else
    # and its depth, measured along the level axis, is the level camera's
    _, depth_level, _ = _view(world)
    depth = r.depth(_view(world, roll, pitch)[1], roll, pitch)
    on = (rect > 0) & (level > 0) & seen
    assert np.median(np.abs(depth[on] - depth_level[on]) / depth_level[on]) < 0.005


@pytest.mark.parametrize("axis", ["roll", "pitch", "yaw", "all"])
def test_a_pure_rotation_leaves_no_flow_once_rectified_and_derotated(world, axis):
    """Two frames from one place, 0.1 s apart, turned about one axis (0.08 rad: 0.8 rad/s): after
    rectifying both by their attitudes and removing the yaw's flow (control's derotation by the yaw
    rate), what is left on the building is below ROTATION_FLOW_PX; before, it is many pixels."""
    a = {"roll": 0.05, "pitch": -0.10, "dyaw": 0.0}
    b = dict(a)
    for k in (("roll", "pitch", "dyaw") if axis == "all" else ("dyaw" if axis == "yaw" else axis,)):
        b[k] += 0.08
    r = Rectifier(INTR)
    flow, raw = FlowEstimator("medium"), FlowEstimator("medium")
    frames, unrectified = [], None
    for att in (a, b):
        rgb, _, labels = _view(world, att["roll"], att["pitch"], att["dyaw"])
        H = r.homography(att["roll"], att["pitch"])
        frames.append((r.warp(rgb, H), r.warp(labels, H, nearest=True), r.valid(H)))
        unrectified = raw(rgb)
    flow(frames[0][0])
    f = flow(frames[1][0])
    # a yaw rate of -0.8 rad/s (FRD: left) over 0.1 s turned yaw_enu by +0.08
    f = f - yaw_flow(INTR, 0.1, -(b["dyaw"] - a["dyaw"]) / 0.1)
    on = (frames[1][1] > 0) & frames[0][2] & frames[1][2]
    on[:8], on[-8:], on[:, :8], on[:, -8:] = False, False, False, False
    assert on.mean() > 0.1
    residual = np.median(np.linalg.norm(f[on], axis=-1))
    assert residual < ROTATION_FLOW_PX, residual
    assert np.median(np.linalg.norm(unrectified[on], axis=-1)) > 3.0  # what the rotation was to the flow

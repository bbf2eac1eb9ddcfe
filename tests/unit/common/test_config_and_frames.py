"""Config layering and frame conventions."""
import math

import numpy as np
import pytest

from common import config
from common import geometry as g
from common.camera import Intrinsics


def test_config_layers(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("vehicle: alpha\ncamera: {width: 160}\n")
    env = {"SKYSERVO_VEHICLE": "beta", "SKYSERVO__VEHICLE_IO__WATCHDOG_S": "0.5"}
    cfg = config.load(str(f), ["camera.height=120"], env=env)
    assert cfg["vehicle"] == "beta"  # env beats file
    assert cfg["camera"]["width"] == 160 and cfg["camera"]["height"] == 120
    assert cfg["vehicle_io"]["watchdog_s"] == 0.5
    assert config.load(env={})["camera"]["width"] == 320  # defaults untouched by earlier loads


def test_config_rejects_unknown_keys_and_bad_mode(tmp_path):
    with pytest.raises(config.ConfigError, match="camera.widht"):
        config.load(None, ["camera.widht=3"], env={})
    with pytest.raises(config.ConfigError, match="timing.mode"):
        config.load(None, ["timing.mode=sometimes"], env={})


def test_body_enu_round_trip_and_heading():
    v = g.body_frd_to_enu(1.0, 0.0, 0.0, math.pi / 2)  # forward while heading north
    assert np.allclose(v, [0, 1, 0])
    v = g.body_frd_to_enu(0.0, 1.0, -1.0, 0.0)  # right while heading east = south, up
    assert np.allclose(v, [0, -1, 1])
    for yaw in (0.3, -2.0):
        assert np.allclose(g.enu_to_body_frd(g.body_frd_to_enu(0.5, -0.2, 0.1, yaw), yaw), [0.5, -0.2, 0.1])


def test_ned_and_geodetic():
    assert np.allclose(g.enu_to_ned([1, 2, 3]), [2, 1, -3])
    assert np.allclose(g.ned_to_enu(g.enu_to_ned([1, 2, 3])), [1, 2, 3])
    assert abs(g.yaw_enu_to_ned(0.0) - math.pi / 2) < 1e-12  # facing east = heading 90 deg
    lat, lon, alt = g.enu_to_geodetic([100.0, 200.0, 5.0], 47.0, 8.0, 400.0)
    assert lat > 47.0 and lon > 8.0 and alt == 405.0
    assert np.allclose(g.geodetic_to_enu(lat, lon, alt, 47.0, 8.0, 400.0), [100, 200, 5], atol=1e-6)


def test_world_to_camera_projects_a_point_ahead_and_right():
    intr = Intrinsics.from_hfov(320, 240, 90.0)
    assert abs(intr.fx - 160.0) < 1e-9
    # heading north, a point 10 m ahead and 2 m east (to the right) and 1 m up
    pc = g.world_to_camera(np.array([2.0, 10.0, 11.0]), np.array([0.0, 0.0, 10.0]), math.pi / 2)
    assert np.allclose(pc, [2.0, -1.0, 10.0])
    u, v = intr.project(pc)
    assert u > 160 and v < 120

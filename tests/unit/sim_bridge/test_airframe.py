"""The rigid airframe and its flight controller: responses, tilt limit, top speed, attitude signs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.airframe import GRAVITY, AirframeParams, RigidVehicle
from sim_bridge.vehicle import Vehicle

DT = 0.01


def _fly(v, cmd, seconds: float, probe):
    out = []
    for _ in range(round(seconds / DT)):
        v.step(cmd, DT)
        out.append(probe(v))
    return np.array(out)


def _rise(x: np.ndarray, target: float) -> float:
    """10 % to 90 % rise time of a step toward target, s."""
    return (np.argmax(x >= 0.9 * target) - np.argmax(x >= 0.1 * target)) * DT


def test_velocity_step_rises_without_overshoot_and_settles():
    v = RigidVehicle([0, 0, 10], 0.0)
    vx = _fly(v, (4.0, 0, 0, 0), 8.0, lambda b: b.velocity_frd[0])
    assert 0.4 <= _rise(vx, 4.0) <= 1.2  # the 4 m/s^2 setpoint slew alone takes 0.8 s
    assert vx.max() <= 4.0 * 1.05
    assert vx[-1] == pytest.approx(4.0, abs=0.02)  # the integrator takes the drag
    assert abs(v.position[2] - 10.0) < 0.1  # altitude held while it tilts


def test_yaw_rate_step():
    v = RigidVehicle([0, 0, 10], 0.0)
    r = _fly(v, (0, 0, 0, 1.0), 1.5, lambda b: b.yaw_rate)
    assert _rise(r, 1.0) <= 0.4
    assert r.max() <= 1.15
    assert r[-1] == pytest.approx(1.0, abs=0.01)
    assert v.yaw_enu < -1.0  # positive yaw rate turns right: clockwise, yaw_enu goes down


def test_it_tilts_the_way_it_accelerates():
    fwd = RigidVehicle([0, 0, 10], 0.0)
    fwd.step((4.0, 0, 0, 0), 0.3)
    roll, pitch, _ = fwd.attitude()
    assert pitch < -math.radians(10) and abs(roll) < 0.01  # forward: nose down
    right = RigidVehicle([0, 0, 10], 0.0)
    right.step((0, 3.0, 0, 0), 0.3)
    roll, pitch, _ = right.attitude()
    assert roll > math.radians(10) and abs(pitch) < 0.01  # rightward: right side down
    assert right.velocity[1] < 0  # right of east is south


def test_tilt_limit_and_drag_limited_top_speed():
    params = AirframeParams()
    v = RigidVehicle([0, 0, 50], 0.0, max_hspeed=40.0)
    tilt = _fly(v, (40.0, 0, 0, 0), 20.0, lambda b: math.degrees(math.acos(b.R[2, 2])))
    assert tilt.max() <= params.tilt_max_deg + 0.5
    assert tilt[-1] == pytest.approx(params.tilt_max_deg, abs=0.5)  # still asking for more
    assert v.airspeed == pytest.approx(params.top_speed, rel=0.05)
    assert abs(v.position[2] - 50.0) < 0.5  # the vertical part comes first


def test_the_stated_drag_numbers():
    p = AirframeParams()
    assert p.drag_quadratic == pytest.approx(0.0235, abs=5e-4)  # docs/airframe.md states it
    f = p.mass_kg * GRAVITY * math.tan(math.radians(p.tilt_max_deg))
    assert p.drag_linear * p.top_speed + p.drag_quadratic * p.top_speed ** 2 == pytest.approx(f)
    with pytest.raises(ValueError, match="drag_linear"):
        _ = AirframeParams(drag_linear=5.0).drag_quadratic


def test_hover_holds_and_garbage_commands_hover():
    v = RigidVehicle([0, 0, 10], 0.5)
    v.step((float("nan"), float("inf"), 0, 0), 3.0)
    assert np.allclose(v.position, (0, 0, 10), atol=1e-6) and v.yaw_enu == pytest.approx(0.5)


def test_same_interface_as_the_kinematic_model():
    for v in (RigidVehicle([1, 2, 10], 0.3), Vehicle([1, 2, 10], 0.3)):
        v.step((2.0, 0.5, -0.3, 0.2), 2.0)
        assert v.position.shape == (3,) and v.velocity_frd[0] > 1.5 and v.airspeed > 1.5
        assert len(v.attitude(tilt=True)) == 3 and v.limit((99, 0, 0, 0))[0] == v.max_hspeed

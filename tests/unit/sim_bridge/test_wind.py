"""Wind: the turbulence has its set statistics; the airframe holds a hover in it; drag is how it acts."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.airframe import RigidVehicle
from sim_bridge.wind import Wind, dryden_scales, vertical_ratio


def test_dryden_scales_at_low_altitude():
    l_uv, l_w = dryden_scales(10.0)
    assert l_w == pytest.approx(10.0, rel=1e-3)  # L_w = h
    assert l_uv == pytest.approx(67.2, rel=0.01)  # h / (0.177 + 0.000823 h)^1.2, h = 32.8 ft
    assert vertical_ratio(10.0) == pytest.approx(0.530, abs=0.005)


@pytest.mark.parametrize("speed", [0.0, 20.0])
def test_turbulence_has_its_sigma_and_time_scale(speed):
    """A long seeded run: each axis's sigma and correlation time within 10 % of what was set. At hover
    (speed 0) the time scale is L / MIN_SPEED, the frozen field's limit: 67 s, so the run holds only
    300 of them and the estimates get 25 %."""
    sigma, dt, n = 2.0, 0.1, 200_000
    w = Wind(5.0, 0.3, sigma, seed=4)
    pos, vel = np.array([0.0, 0.0, 10.0]), w.mean + np.array([speed, 0.0, 0.0])
    g = np.array([w.step(dt, pos, vel) - w.mean for _ in range(n)])
    l_uv, l_w = dryden_scales(10.0)
    v = max(speed, 1.0)
    for axis, (want_sigma, want_tau) in enumerate([(sigma, l_uv / v), (sigma, l_uv / v),
                                                   (sigma * vertical_ratio(10.0), l_w / v)]):
        x = g[:, axis] if axis == 2 else g[:, :2] @ (w._u[:2] if axis == 0 else w._v[:2])
        tol = 0.10 if want_tau < 20 else 0.25
        assert x.std() == pytest.approx(want_sigma, rel=tol)
        a = np.corrcoef(x[:-1], x[1:])[0, 1]
        assert -dt / math.log(a) == pytest.approx(want_tau, rel=tol)


def test_a_calm_wind_is_still_and_seeds_repeat():
    assert Wind().calm and np.allclose(Wind().step(1.0, [0, 0, 10], [3, 0, 0]), 0)
    a, b = Wind(4.0, 1.0, 1.5, seed=9), Wind(4.0, 1.0, 1.5, seed=9)
    for _ in range(50):
        assert np.array_equal(a.step(0.05, [0, 0, 10], [2, 0, 0]), b.step(0.05, [0, 0, 10], [2, 0, 0]))
    west = Wind(3.0, math.pi)  # from the west: blows toward the east
    assert np.allclose(west.mean, [3.0, 0.0, 0.0])


def _hover(sigma: float, seed: int) -> tuple[np.ndarray, RigidVehicle]:
    w, v = Wind(6.0, math.pi / 2, sigma, seed=seed), RigidVehicle([0, 0, 10], 0.0)  # a crosswind from the north
    pos = []
    for _ in range(1100):
        v.wind = w.step(0.01, v.position, v.velocity)
        v.step((0, 0, 0, 0), 0.01)
        pos.append(v.position.copy())
    return np.array(pos), v


def test_hover_in_a_6_mps_crosswind_drifts_under_a_metre():
    """Zero velocity setpoint for 10 s after a 1 s transient: within 1 m of where it was at 1 s; the
    vehicle leans into the wind to hold (drag, not a push on the body alone)."""
    pos, v = _hover(0.0, 0)
    drift = np.linalg.norm(pos[100:, :2] - pos[100, :2], axis=1)
    assert drift.max() <= 1.0
    roll, pitch, _ = v.attitude()
    assert math.degrees(math.acos(v.R[2, 2])) > 5.0  # tan(tilt) = drag(6 m/s) / weight
    assert v.R[1, 2] > 0  # the thrust leans north, into a wind from the north
    assert abs(v.velocity[1]) < 0.05  # the integrator took the steady wind
    for seed in range(3):  # gusts of 2 m/s: the spread stays bounded too
        pos, _ = _hover(2.0, seed)
        assert np.linalg.norm(pos[100:, :2] - pos[100, :2], axis=1).max() <= 1.5


def test_an_unset_wind_direction_is_drawn_per_scene_and_seed_so_a_suite_meets_every_wind():
    """The public scenes' routes nearly all run east: one direction per seed would give each the
    same relative wind. Drawn per scene, a suite sees head-, tail- and crosswinds; a flight repeats."""
    from pathlib import Path

    from common import config
    from sim_bridge.node import make_wind
    from sim_bridge.scene import load_scene

    cfg = config.resolve(env={}, world="gusty").cfg
    scenes = [load_scene(p) for p in sorted((Path(__file__).resolve().parents[3] / "scenes").glob("*.yaml"))]
    rel = np.array([make_wind(cfg, s)[1]["wind_from_relative_to_route_deg"] for s in scenes])
    assert len(scenes) >= 10
    assert (np.abs(rel) < 60).any() and (np.abs(rel) > 120).any() and ((np.abs(rel) > 60) & (np.abs(rel) < 120)).any()
    again = make_wind(cfg, scenes[0])[1]
    assert again["wind_from_relative_to_route_deg"] == rel[0] and again["wind_direction_drawn"]
    cfg["sim"]["seed"] = 1
    assert make_wind(cfg, scenes[0])[1]["wind_from_deg"] != make_wind(config.resolve(env={}, world="gusty").cfg,
                                                                     scenes[0])[1]["wind_from_deg"]

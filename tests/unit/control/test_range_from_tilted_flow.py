"""The BoC's distance from the flow of a tilting camera: rendered, rectified and flowed as the
vehicle does it. A take-off pitches the airframe by 2 degrees between two 20 Hz frames while it
moves 2.5 cm; what rectification and DIS leave of that rotation is larger than the tower's own
parallax, and once started a track from it read a wall 3-4 m away (the real-time stall of
docs/world.md). The flow's own error in the sigma, and no track started from an unsure measurement."""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from common.camera import Intrinsics
from common.settings import PolicySettings
from services.control.boc_range import BocRange, RangeSettings, measure
from services.control.flow_depth import FlowDepth
from services.control.inputs import POLICY_DT_S
from services.perception.flow import FlowEstimator
from services.perception.rectify import Rectifier
from sim_bridge.camera import Camera
from sim_bridge.scene import load_scene
from sim_bridge.world import World

HEAD_ON = Path(__file__).resolve().parents[3] / "scenes" / "head_on.yaml"
INTR = Intrinsics.from_hfov(320, 240, 90.0)
TOWER_M = 29.0  # the face ahead of the start


@pytest.fixture(scope="module")
def world():
    w = World(load_scene(HEAD_ON))
    yield w
    w.close()


def _measured(world, pitch_deg, x, v, dt):
    """((rho, sigma), settings, the sigma had every pixel agreed on rho) from the flow between two
    rectified renders, over the tower's level-view pixels."""
    cam, rect, flow = Camera(INTR), Rectifier(INTR), FlowEstimator("medium")
    for pitch, xi in zip(pitch_deg, x, strict=True):
        rgb, _, labels = cam.render(world, np.array([xi, 0.0, 10.0]), 0.0, 0.0, np.radians(pitch))
        H = rect.homography(0.0, np.radians(pitch))
        f, valid = flow(rect.warp(rgb, H)), rect.valid(H)
        mask = (rect.warp(labels, H, nearest=True) == 1) & (valid if valid is not None else True)
    fd, vel = FlowDepth(INTR, POLICY_DT_S), np.array([v, 0.0, 0.0])
    inv = fd.along(f * np.float32(POLICY_DT_S / dt), vel, 0.0)
    s, parallax = RangeSettings(PolicySettings().range_quantile), fd.parallax(vel, dt)
    rho, sigma = measure(inv, mask, s, parallax)
    agreed = measure(np.where(np.isfinite(inv), np.float32(rho), inv), mask, s, parallax)[1]
    return (rho, sigma), s, agreed


def test_a_take_offs_pitch_over_a_short_baseline_starts_no_track(world):
    (rho, sigma), s, agreed = _measured(world, (-16.4, -18.4), (0.03, 0.055), v=0.49, dt=0.051)
    assert 1 / rho < 8.0  # what the flow says: a wall near by
    # a guess, whatever the pixels' spread: the flight's learned mask had a tenth of this one's
    assert agreed > s.start_sigma and sigma >= agreed
    r = BocRange(s)
    assert r.update(0.0, 1, 0.49, (rho, sigma)) is None and r.unsure == 1


def test_a_longer_faster_baseline_measures_the_tower_and_starts_a_track(world):
    (rho, sigma), s, _ = _measured(world, (-10.0, -19.0), (0.03, 0.13), v=1.0, dt=0.1)
    assert sigma < s.start_sigma and 1 / rho == pytest.approx(TOWER_M, rel=0.25)
    dist, dist_sigma = BocRange(s).update(0.0, 1, 1.0, (rho, sigma))
    assert dist == pytest.approx(1 / rho) and abs(dist - TOWER_M) < 2 * dist_sigma


def test_a_started_track_still_takes_unsure_measurements():
    s = RangeSettings(0.5)
    r = BocRange(s)
    r.update(0.0, 1, 2.0, (1 / 30.0, 0.002))
    coast = copy.deepcopy(r)
    coast.update(0.05, 1, 2.0, None)
    r.update(0.05, 1, 2.0, (1 / 20.0, 2 * s.start_sigma))
    assert r.unsure == 0 and r.t_meas == 0.05 and coast.rho < r.rho


def test_parallax_is_pixels_of_flow_per_inverse_metre():
    fd = FlowDepth(INTR, POLICY_DT_S)
    x, y = INTR.normalized_grid()
    got = fd.parallax(np.array([2.0, 0.5, 0.0]), 0.05)
    want = INTR.fx * 0.05 * np.hypot(x * 2.0 - 0.5, y * 2.0)
    np.testing.assert_allclose(got, want, rtol=1e-5)

"""The episode judge (success, collision, min distance, length) on hand-computed flights."""
import math

import numpy as np
import pytest

from sim_bridge.episode import Episode
from sim_bridge.scene import scene_from_dict
from sim_bridge.world import World

# a 4 x 10 m block turned 45 deg about (30, 0); its corners are (30, 0) + R(45) (+-2, +-5)
ROTATED = {"name": "rot", "start": {"position": [0, 6, 10]}, "goal": {"position": [60, 6, 10], "radius": 3},
           "time_limit_s": 100, "buildings": [{"center": [30, 0], "size": [4, 10, 40], "yaw_deg": 45}]}


@pytest.fixture
def rotated():
    w = World(scene_from_dict(ROTATED))
    yield w
    w.close()


def fly_line(ep, y, x_end=60.0, dt=0.05, v=2.0):
    t, x = 0.0, 0.0
    while True:
        pos = np.array([x, y, 10.0])
        ep.record(t, pos, 0.0)
        if ep.check(pos) != "running":
            return
        t, x = t + dt, min(x + v * dt, x_end)


def test_passing_a_rotated_block_measures_clearance_to_its_corner(rotated):
    ep = Episode(rotated.scene, rotated)
    fly_line(ep, y=6.0)
    # the block's local +y axis points to (-sin45, cos45): its far corners reach y = (5 + 2) / sqrt 2
    corner_y = (5.0 + 2.0) / math.sqrt(2)
    assert ep.status == "goal"
    assert ep.min_dist == pytest.approx(6.0 - corner_y, abs=0.06)  # sampled every 0.1 m along x
    assert ep.traj_length == pytest.approx(60.0 - 3.0, abs=0.11)  # stops inside the 3 m goal radius


def test_a_line_through_the_block_is_a_collision(rotated):
    ep = Episode(rotated.scene, rotated)
    fly_line(ep, y=2.0)
    r = ep.result(1.0)
    assert r["collided"] and not r["success"] and not r["reached_goal"]
    assert ep.min_dist <= 0.3 + 1e-9  # stopped at contact with the 0.3 m sphere
    assert ep.rows[-1][1] < 30.0  # ... on the near face, not after passing through


def test_hovering_times_out():
    w = World(scene_from_dict({**ROTATED, "time_limit_s": 2.0}))
    try:
        ep = Episode(w.scene, w)
        for k in range(100):
            ep.record(k * 0.05, np.array([0.0, 6.0, 10.0]), 0.0)
            if ep.check(np.array([0.0, 6.0, 10.0])) != "running":
                break
        assert ep.status == "timeout" and ep.traj_length == 0.0
        # nearest feature: the corner at local (-2, 5) -> world (30 - 7 / sqrt 2, 3 / sqrt 2)
        r2 = math.sqrt(2)
        assert ep.min_dist == pytest.approx(math.hypot(30 - 7 / r2, 6 - 3 / r2), abs=1e-6)
    finally:
        w.close()

"""Inputs bounded on the wire, the pure checks: run names (no paths from a reset), stamps both ways,
the mission's bounds on a goal around home."""
import os
from pathlib import Path

import pytest

from common import config
from common.clock import EXPOSURE_MAX_LAG_NS, exposure_problem, stamp_problem
from common.geometry import enu_to_geodetic
from common.messages import Goal, GpsFix
from services.control.inputs import goal_beyond, home_of
from sim_bridge.episode import MAX_RUN_CHARS, run_folder, run_problem
from sim_bridge.scene import load_scene

SCENES = Path(__file__).resolve().parents[3] / "scenes"


@pytest.mark.parametrize("run", ["fsvs/head_on", "a", "job-1/x_y.z", "a/b/c", "..a", "a..b", "x" * MAX_RUN_CHARS])
def test_run_names_that_stay_under_the_out_folder(run, tmp_path):
    assert run_problem(run) is None
    assert run_folder(tmp_path, run) == (tmp_path / run).resolve()


@pytest.mark.parametrize("run", ["../../etc", "/tmp/x", "..", ".", "a/../b", "a/./b", "a//b", "a/", "/", "",
                                 "a b", "a\\b", "a\nb", "é", "C:x", "x" * (MAX_RUN_CHARS + 1), 5,
                                 ["a"]])
def test_run_names_refused(run, tmp_path):
    assert run_problem(run) is not None
    with pytest.raises(ValueError):
        run_folder(tmp_path, run)


def test_run_folder_without_a_name_or_an_out_folder(tmp_path):
    assert run_folder(tmp_path, None) == tmp_path
    assert run_folder(None, None) is None
    assert run_folder(None, "fsvs/head_on") is None  # a valid name, and nothing is written
    with pytest.raises(ValueError):
        run_folder(None, "../x")  # refused even when nothing would be written


def test_the_launcher_refuses_a_bad_run_before_sending_anything():
    from deploy.stack.launcher import Operator
    op = Operator(config.load(env={}))  # no session: nothing may be sent for a name the sim would refuse
    with pytest.raises(ValueError, match="run '../x'"):
        op.reset(SCENES / "empty.yaml", run="../x")


def test_a_symbolic_link_out_of_the_out_folder_is_refused(tmp_path):
    out, outside = tmp_path / "out", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    os.symlink(outside, out / "link")
    assert run_problem("link/x") is None  # the name is fine: where it resolves is not
    with pytest.raises(ValueError, match="outside the out folder"):
        run_folder(out, "link/x")


def test_stamps_judged_both_ways():
    s = 1_000_000_000
    assert stamp_problem(10 * s, 10 * s, 0.5, 0.5) is None
    assert stamp_problem(10 * s - s // 2, 10 * s, 0.5, 0.5) is None  # at the limits: still fine
    assert stamp_problem(10 * s + s // 2, 10 * s, 0.5, 0.5) is None
    old = stamp_problem(8 * s, 10 * s, 0.5, 0.5)
    early = stamp_problem(13 * s, 10 * s, 0.5, 0.5)
    assert old[0] == "old" and "2.000 s ago" in old[1]
    assert early[0] == "early" and "3.000 s ahead" in early[1]
    assert stamp_problem(2**62, 10 * s, 0.5, 0.5)[0] == "early"  # far future: never "young enough"
    assert stamp_problem(-(2**62), 10 * s, 0.5, 0.5)[0] == "old"


def test_a_view_shows_before_it_is_sent_and_not_long_before():
    s = 1_000_000_000
    assert exposure_problem(10 * s, 10 * s) is None  # shown as sent (lockstep)
    assert exposure_problem(10 * s, 10 * s - EXPOSURE_MAX_LAG_NS) is None
    assert "not within 0.5 s before" in exposure_problem(10 * s, 10 * s + 1)  # seen after it was sent
    assert exposure_problem(10 * s, 10 * s - EXPOSURE_MAX_LAG_NS - 1) is not None


def _goal(home, east, north, up, radius=3.0) -> Goal:
    lat, lon, alt = enu_to_geodetic((east, north, up), *home)
    return Goal(lat_deg=lat, lon_deg=lon, alt_amsl=alt, radius_m=radius)


def test_home_is_the_ground_below_the_first_fix():
    airborne = GpsFix(lat_deg=47.0, lon_deg=8.0, alt_amsl=418.0, relative_alt_m=10.0)
    assert home_of(airborne) == (47.0, 8.0, 408.0)
    assert home_of(GpsFix(lat_deg=47.0, lon_deg=8.0, alt_amsl=418.0)) == (47.0, 8.0, 418.0)  # at home


def test_goal_bounds_around_home():
    home = (47.3769, 8.5417, 408.0)
    assert goal_beyond(_goal(home, 100.0, 0.0, 10.0), home, 2000.0, 2.0) is None
    assert goal_beyond(_goal(home, 1400.0, -1400.0, 10.0), home, 2000.0, 2.0) is None  # 1980 m
    far = goal_beyond(_goal(home, 1500.0, 1500.0, 10.0), home, 2000.0, 2.0)
    assert far and "2121 m from home" in far and "max_goal_distance_m" in far
    assert goal_beyond(_goal(home, 0.0, 0.0, 5000.0), home, 2000.0, 2.0) is None  # high is not far
    low = goal_beyond(_goal(home, 100.0, 0.0, 1.0), home, 2000.0, 2.0)
    assert low and "1.0 m above home" in low and "min_altitude_m" in low
    zeroed = Goal(lat_deg=home[0], lon_deg=home[1], alt_amsl=0.0)  # an altitude left at 0: 408 m underground
    assert "min_altitude_m" in goal_beyond(zeroed, home, 2000.0, 2.0)
    swapped = Goal(lat_deg=home[1], lon_deg=home[0], alt_amsl=418.0)  # lat and lon swapped: thousands of km
    assert "max_goal_distance_m" in goal_beyond(swapped, home, 2000.0, 2.0)


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_scene_is_inside_the_default_bounds(path):
    """What the sim's first fix gives control as home (the spawn point, relative_alt = its z) and the goal
    the launcher publishes: inside the defaults, or the stack would fly none of them."""
    scene, m = load_scene(path), config.DEFAULTS["mission"]
    o = scene.origin
    lat, lon, alt = enu_to_geodetic(scene.start.position, o.lat, o.lon, o.alt)
    home = home_of(GpsFix(lat_deg=lat, lon_deg=lon, alt_amsl=alt, relative_alt_m=scene.start.position[2]))
    glat, glon, galt = enu_to_geodetic(scene.goal.position, o.lat, o.lon, o.alt)
    goal = Goal(lat_deg=glat, lon_deg=glon, alt_amsl=galt, radius_m=scene.goal.radius)
    assert goal_beyond(goal, home, m["max_goal_distance_m"], m["min_altitude_m"]) is None

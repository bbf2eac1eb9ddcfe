"""Goal-aware rules of the policy: the side round a wide facade, the goal margin, time thresholds."""
import numpy as np
import pytest

from common.camera import Intrinsics
from common.settings import PolicySettings
from services.control.policy import Observation, Policy
from services.control.side import SideChoice
from tests.helpers import policy

INTR = Intrinsics.from_hfov(160, 120, 90.0)
DT = 0.1


def side(**kw) -> SideChoice:
    """A SideChoice with control.policy's defaults, kw overriding them."""
    c = PolicySettings()
    return SideChoice(INTR, **({"wide_frac": c.side_wide_frac, "hysteresis_rad": c.side_hysteresis_rad,
                                "hold_frames": c.side_hold_frames, "min_yaw_rate": c.side_min_yaw_rate} | kw))


def facade(left: int, right: int) -> np.ndarray:
    m = np.zeros((INTR.h, INTR.w), np.float32)
    m[20:100, left:right] = 1.0
    return m


def test_the_end_nearer_the_goal_wins_and_holds():
    """Camera looking east (yaw 0); ENU azimuths: + is left, so a goal to the right is negative."""
    s = side(hold_frames=3)
    wide = facade(0, 130)  # runs off the left border, ends at about 35 deg right
    assert s.update(wide, 0.0, goal_az=-0.5) == 1  # goal to the right: round the right end
    s.reset()
    assert s.update(wide, 0.0, goal_az=0.3) == -1  # goal a little left: the unseen left end is nearer
    s.reset()
    assert s.update(wide, 0.0, goal_az=-0.2) == 1
    # the other end looks better for two frames, then for three: only then does it switch
    for _ in range(2):
        assert s.update(wide, 0.0, goal_az=0.9) == 1
    assert s.update(wide, 0.0, goal_az=-0.2) == 1  # the count starts again
    assert [s.update(wide, 0.0, goal_az=0.9) for _ in range(3)] == [1, 1, -1]


def test_turning_does_not_flip_the_side():
    """The vehicle turns right while the facade, filling the view, stays the same in the world:
    the goal's azimuth and the facade's extent do not change, so neither does the side."""
    s = side(hold_frames=2)
    full = facade(0, 160)
    assert s.update(full, 0.0, goal_az=-0.2) == 1
    assert [s.update(full, -0.05 * k, goal_az=-0.2) for k in range(1, 11)] == [1] * 10
    assert s.right_az < -0.78 - 0.4  # the extent grew with what the turn showed


def test_a_narrow_mask_leaves_the_side_free_or_keeps_the_chosen_one():
    s = side()
    assert s.update(facade(60, 100), 0.0, goal_az=-0.8) == 0
    s.update(facade(0, 130), 0.0, goal_az=-0.8)
    assert s.update(facade(60, 100), 0.0, goal_az=0.8) == 1
    assert side(wide_frac=0.0).update(facade(0, 160), 0.0, 0.5) == 0  # off


def test_apply_turns_the_lateral_command_only_and_only_on_a_wide_mask():
    s = side(min_yaw_rate=0.25)
    s.update(facade(0, 120), 0.0, 0.0)
    np.testing.assert_allclose(s.apply(np.array([1.0, 0.4, -0.2, 0.3]), -1), [1.0, -0.4, -0.2, -0.3])
    s.update(facade(0, 160), 0.0, 0.0)  # a facade across the whole view: no asymmetry for the law
    np.testing.assert_allclose(s.apply(np.array([0.2, 0.0, 0.0, 0.0]), 1), [0.2, 0.0, 0.0, 0.25])
    s.update(facade(60, 100), 0.0, 0.0)  # narrow: the law decides
    np.testing.assert_allclose(s.apply(np.array([0.2, -0.1, 0.0, -0.1]), 1), [0.2, -0.1, 0.0, -0.1])


def test_towers_with_streets_between_them_are_not_a_facade():
    row = facade(0, 40) + facade(60, 100) + facade(120, 160)  # three blocks, 20 px streets
    s = side()
    assert s.ends(row) is None and s.update(row, 0.0, 0.5) == 0
    noisy = facade(0, 160)
    noisy[:, 70:72] = 0  # a 2 px hole in one facade is not a street
    assert s.ends(noisy) is not None


def obs(mask, boc, goal_x, **kw) -> Observation:
    return Observation(mask=mask, flow=None, boc_distance_m=boc, track_id=1, position_enu=np.array([0.0, 0.0, 30.0]),
                       yaw_enu=0.0, velocity_enu=np.array([2.0, 0.0, 0.0]), goal_enu=np.array([goal_x, 0.0, 30.0]),
                       last_command=np.array([2.0, 0.0, 0.0, 0.0]), **kw)


def test_a_wide_facade_is_passed_toward_the_goal_side():
    """The facade fills the view and runs off the left border; the goal lies 30 deg right. Whatever
    the law would do, the policy turns right."""
    goal = np.array([60.0, -35.0, 30.0])  # ENU: y negative is to the right of an east-facing vehicle
    o = obs(facade(0, 150), 12.0, 0.0)
    o.goal_enu = goal
    d = Policy(INTR, DT).step(o)
    assert d.mode == "avoid" and d.diagnostics["side"] == 1
    assert d.command[3] >= 0 and d.command[1] >= 0


def test_a_boc_beyond_the_goal_by_the_margin_is_ignored():
    big = facade(20, 140)
    cfg = PolicySettings()
    assert Policy(INTR, DT, cfg).step(obs(big, 25.0, 20.0)).mode == "goal"  # 5 m beyond the goal
    assert Policy(INTR, DT, cfg).step(obs(big, 21.0, 20.0)).mode == "avoid"  # within the margin
    assert Policy(INTR, DT, policy(goal_margin_m=0.0)).step(obs(big, 21.0, 20.0)).mode == "goal"


@pytest.mark.parametrize("speed", [2.0, 6.0])
def test_near_engage_is_a_time_at_cruise_speed(speed):
    sliver = np.zeros((INTR.h, INTR.w), np.float32)
    sliver[:, -6:] = 1.0  # a few per cent: only the near rule engages it
    cfg = policy(cruise_speed=speed, max_speed=(speed, 2.0, 1.0, 0.5))
    near = cfg.near_engage_s * speed
    assert Policy(INTR, DT, cfg).step(obs(sliver, 0.9 * near, 200.0)).mode == "avoid"
    assert Policy(INTR, DT, cfg).step(obs(sliver, 1.1 * near, 200.0)).mode == "goal"


def test_the_papers_switching_is_the_area_trigger_alone():
    def area(frac):
        m = np.zeros((INTR.h, INTR.w), np.float32)
        m[:, : int(frac * INTR.w)] = 1.0
        return m
    ours, paper = Policy(INTR, DT), Policy(INTR, DT, policy(switching="paper"))
    for p in (ours, paper):
        assert p.step(obs(area(0.4), 30.0, 200.0)).mode == "avoid"
    assert ours.step(obs(area(0.2), 30.0, 200.0)).mode == "avoid"  # ours holds down to release_area
    assert paper.step(obs(area(0.2), 30.0, 200.0)).mode == "goal"  # the paper's lets go at once
    assert paper.step(obs(area(0.05), 5.0, 200.0)).mode == "goal"  # no near rule
    assert paper.step(obs(area(0.4), 80.0, 20.0)).mode == "avoid"  # nor a goal it knows is nearer
    with pytest.raises(ValueError):
        Policy(INTR, DT, policy(switching="fast"))

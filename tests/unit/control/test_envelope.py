"""The safety envelope (services/control/envelope.py): stop short of every wall seen, move only
toward what was seen, back off along the path flown, hold while the loop is late."""
import math

import numpy as np
import pytest

from common.camera import Intrinsics
from common.geometry import body_frd_to_enu
from common.settings.policy import Envelope
from services.control.envelope import SafetyEnvelope, stop_speed
from sim_bridge.vehicle import Vehicle

INTR = Intrinsics(320, 240, 160.0, 160.0, 160.0, 120.0)  # 90 degrees across
DT = 0.1


def envelope(**keys) -> SafetyEnvelope:
    return SafetyEnvelope(Envelope(**keys), INTR, decel=4.0, response_s=0.3, hold_s=0.1)


def wall_mask(cols=slice(0, 320)) -> np.ndarray:
    m = np.zeros((240, 320), np.float32)
    m[:, cols] = 1.0
    return m


def world(cmd, yaw=0.0) -> np.ndarray:
    return body_frd_to_enu(cmd[0], cmd[1], 0.0, yaw)[:2]


def test_stop_speed_is_the_speed_that_stops_within_the_gap():
    c = float(stop_speed(np.array([5.0]), 0.5, 4.0)[0])
    assert c * 0.5 + c * c / 8.0 == pytest.approx(5.0)
    assert float(stop_speed(np.array([-1.0]), 0.5, 4.0)[0]) == 0.0


def test_toward_a_wall_seen_the_closing_speed_is_cut_along_it_and_away_it_is_not():
    env = envelope()
    env.see(0.0, [0, 0, 10], 0.0, wall_mask(), (6.0, 0.0), from_flow=False)  # a facade 6 m ahead, across the view
    ahead = env.bound(0.0, [0, 0, 10], 0.0, [0, 0, 0], [5.0, 0.0, 0.0, 0.2], 0.05)
    allowed = float(stop_speed(np.array([6.0 - 1.5]), 0.1 + 0.3, 4.0)[0])
    assert "wall" in ahead.cuts and 0 < ahead.command[0] <= 1.01 * allowed  # the points lie a little off the axis
    assert ahead.command[3] == 0.2  # turning moves nothing toward the wall
    turn = env.bound(0.1, [0, 0, 10], 0.0, [0, 0, 0], [0.0, 0.0, 0.3, 0.4], 0.05)
    assert turn.cuts == [] and list(turn.command) == [0.0, 0.0, 0.3, 0.4]
    # slow enough for the gap: not cut
    slow = env.bound(0.2, [0, 0, 10], 0.0, [0, 0, 0], [1.0, 0.8, 0.0, 0.0], 0.05)
    assert slow.cuts == [] and list(slow.command[:2]) == [1.0, 0.8]


def test_flying_at_a_wall_at_6_mps_it_stops_short_of_the_clearance_whatever_the_latency():
    """A real point-mass airframe (the sim's) commanded at 6 m/s straight at a facade 40 m ahead: the
    envelope sees it each frame, the commands are flown `latency` late, and it stops short."""
    for latency in (0.0, 0.3):
        env = envelope()
        v = Vehicle([0.0, 0.0, 10.0], 0.0, max_hspeed=8.0)
        wall_x, lag = 40.0, int(round(latency / DT))
        queue = [np.zeros(4)] * lag
        nearest = math.inf
        for k in range(300):
            t = k * DT
            env.see(t, v.position, v.yaw_enu, wall_mask(), (wall_x - v.position[0], 0.0), from_flow=False)
            queue.append(env.bound(t, v.position, v.yaw_enu, v.velocity, [6.0, 0.0, 0.0, 0.0], latency).command)
            v.step(queue.pop(0), DT)
            nearest = min(nearest, wall_x - v.position[0])
            assert nearest > 1.0, (latency, k, v.position)
        assert nearest < 4.0  # and it did get near: the envelope is no wall of its own


def test_no_motion_toward_a_direction_not_seen_recently():
    """Backing up or sidestepping at a right angle to the view is toward the unseen."""
    env = envelope(seen_s=2.0)
    env.see(0.0, [0, 0, 10], 0.0, None, None, from_flow=False)
    sideways = env.bound(0.0, [0, 0, 10], 0.0, [0, 0, 0], [0.0, 0.5, 0.0, 0.0], 0.0)  # 90 degrees off the view
    assert "unseen" in sideways.cuts and np.hypot(*world(sideways.command)) < 0.5
    edge = math.atan2(*world(sideways.command)[::-1])
    assert abs(edge) <= math.radians(45.1)  # kept the part along the edge of the view
    back = env.bound(0.0, [0, 0, 10], 0.0, [0, 0, 0], [-0.5, 0.0, 0.0, 0.0], 0.0)
    assert "unseen" in back.cuts and np.hypot(*world(back.command)) < 1e-6
    for k, yaw in enumerate(np.linspace(0.0, -1.2, 7)):  # the vehicle turns right: that side comes into view
        env.see(0.1 * (k + 1), [0, 0, 10], float(yaw), None, None, from_flow=False)
    seen = env.bound(0.8, [0, 0, 10], -1.2, [0, 0, 0], [0.0, -0.5, 0.0, 0.0], 0.0)  # now left of the nose
    assert seen.cuts == []
    for k in range(30):  # turned away long enough: forgotten
        env.see(1.0 + 0.1 * k, [0, 0, 10], -1.2, None, None, from_flow=False)
    old = env.bound(4.0, [0, 0, 10], -1.2, [0, 0, 0], [0.0, 0.5, 0.0, 0.0], 0.0)
    assert "unseen" in old.cuts


def test_near_a_wall_and_too_slow_for_parallax_it_backs_off_along_the_path_flown():
    env = envelope(near_wall_m=3.0, retreat_m=4.0)
    path = [np.array([x, 0.5 * x, 10.0]) for x in np.arange(0.0, 10.01, 0.2)]  # flown north-east
    for k, p in enumerate(path):
        env.see(0.1 * k, p, 0.0, None, None, from_flow=False)
    here, t = path[-1], 0.1 * len(path)
    env.see(t, here, 0.0, wall_mask(), (2.5, 0.0), from_flow=False)  # a facade 2.5 m ahead; stopped
    out = env.bound(t, here, 0.0, [0.05, 0, 0], [0.3, 0.0, 0.0, 0.4], 0.0)
    assert out.mode == "retreat" and out.command[3] == 0.0  # facing the wall while it backs off
    back = world(out.command)
    assert np.dot(back, [-1.0, -0.5]) / np.hypot(*back) / np.hypot(1.0, 0.5) > 0.95  # back along the path
    p = here.copy()
    for k in range(200):  # fly it: it ends about retreat_m back along the path, then hands back
        out = env.bound(t + 0.1 * k, p, 0.0, [0, 0, 0], [0.3, 0.0, 0.0, 0.0], 0.0)
        if out.mode != "retreat":
            break
        p[:2] += world(out.command) * 0.1
    assert out.mode is None and 3.0 < np.hypot(*(p - here)[:2]) < 5.0


def test_a_retreat_goes_back_by_distance_not_over_the_loops_the_wind_drew_near_the_wall():
    """Jostled by gusts near the wall, the vehicle drew 10 m of loops within 0.6 m: the retreat
    skips them and still ends about retreat_m from here."""
    env = envelope(near_wall_m=3.0, retreat_m=4.0)
    path = [np.array([x, 0.0, 10.0]) for x in np.arange(0.0, 10.01, 0.2)]  # flown east
    rng = np.random.default_rng(3)
    path += [np.array([10.0 + 0.6 * math.cos(a), 0.6 * math.sin(a), 10.0])
             for a in np.cumsum(rng.uniform(0.2, 1.0, 60))]
    for k, p in enumerate(path):
        env.see(0.1 * k, p, 0.0, None, None, from_flow=False)
    here, t = path[-1], 0.1 * len(path)
    env.see(t, here, 0.0, wall_mask(), (2.5, 0.0), from_flow=False)
    p = here.copy()
    for k in range(300):
        out = env.bound(t + 0.1 * k, p, 0.0, [0, 0, 0], [0.3, 0.0, 0.0, 0.0], 0.0)
        if k == 0:
            assert out.mode == "retreat"
        if out.mode != "retreat":
            break
        p[:2] += world(out.command) * 0.1
    assert out.mode is None and 3.0 < np.hypot(*(p - here)[:2]) < 5.5 and p[0] < 7.5
    assert k * 0.1 < 2.0 * 4.7 / 0.6  # not the retreat's time limit: it arrived


def test_at_a_wall_with_no_path_behind_it_turns_away_in_place_then_hands_back():
    env = envelope()
    env.see(0.0, [0, 0, 10], 0.0, wall_mask(), (1.5, 0.0), from_flow=False)  # a start 1.5 m from a facade
    yaw, t = 0.0, 0.0
    for _ in range(100):
        out = env.bound(t, [0, 0, 10], yaw, [0, 0, 0], [0.5, 0.1, 0.2, -0.1], 0.0)
        if out.mode != "turn":
            break
        assert list(out.command[:3]) == [0.0, 0.0, 0.2] and out.command[3] < 0  # turning the policy's way only
        yaw -= abs(out.command[3]) * 0.1
        t += 0.1
        env.see(t, [0, 0, 10], yaw, None, None, from_flow=False)
    assert out.mode is None and -2.5 < yaw < -0.7  # turned until the facade left the view
    assert env.nearest_wall([0, 0, 10], yaw) > 3.0
    assert np.dot(world(out.command, yaw), [1.0, 0.0]) <= 1e-9  # and still nothing toward the facade


def test_a_wall_filling_the_view_at_no_known_distance_allows_only_a_turn():
    env = envelope()
    env.see(0.0, [0, 0, 10], 0.0, wall_mask(), None, from_flow=True)
    out = env.bound(0.0, [0, 0, 10], 0.0, [0, 0, 0], [0.5, 0.2, 0.1, 0.3], 0.0)
    assert "blind_wall" in out.cuts and list(out.command) == [0.0, 0.0, 0.1, 0.3]
    env.see(0.1, [0, 0, 10], 0.0, wall_mask(slice(0, 100)), None, from_flow=True)  # a building, not a wall at us
    assert env.bound(0.1, [0, 0, 10], 0.0, [0, 0, 0], [0.5, 0.2, 0.0, 0.0], 0.0).cuts == []


def test_an_overloaded_loop_holds_until_the_latency_stays_low():
    env = envelope(latency_bound_s=0.3, latency_recover_s=1.0)
    go = [1.0, 0.0, 0.0, 0.0]
    assert env.bound(0.0, [0, 0, 10], 0.0, [0, 0, 0], go, 0.1).mode is None
    late = env.bound(0.1, [0, 0, 10], 0.0, [0, 0, 0], go, 0.4)
    assert late.mode == "hold" and not late.command.any()
    assert env.bound(0.6, [0, 0, 10], 0.0, [0, 0, 0], go, 0.1).mode == "hold"  # not low for long enough yet
    assert env.bound(1.7, [0, 0, 10], 0.0, [0, 0, 0], go, 0.1).mode is None
    assert env.overload_s == pytest.approx(1.6)


def test_a_wall_seen_farther_now_replaces_a_nearer_estimate_of_it():
    env = envelope()
    env.see(0.0, [0, 0, 10], 0.0, wall_mask(), (5.0, 0.0), from_flow=False)
    env.see(0.1, [0, 0, 10], 0.0, wall_mask(), (20.0, 0.0), from_flow=False)
    pts = env.walls.points()
    ahead = pts[np.abs(pts[:, 1]) < 0.15 * pts[:, 0]]  # where both estimates lay the mask
    assert len(ahead) and np.all(np.abs(ahead[:, 0] - 20.0) < 0.5)


def test_a_short_first_range_is_undone_at_the_masks_edges_too_when_the_range_grows():
    """A tower 29 m ahead, first ranged at 13 m: the mask's edge bands (4 m off the axis there) lie
    outside the corridor at 20 m, so they are not laid again; the later range undoes them all the
    same, every band of them, or they wait 13 m out in free air (the real-time head_on retreated
    from them 15 m short of the tower)."""
    env = envelope()
    mask = wall_mask(slice(110, 210))  # the tower, about 36 deg across
    env.see(0.0, [0, 0, 10], 0.0, mask, (13.0, 0.0), from_flow=False)
    assert env.nearest_wall([0, 0, 10]) < 13.5
    env.see(0.1, [0.2, 0, 10], 0.0, mask, (20.0, 0.0), from_flow=False)
    assert env.nearest_wall([0.2, 0, 10]) > 19.0, env.walls.points()


def test_a_flank_laid_at_its_own_depth_is_not_undone_by_the_far_boc_distance():
    """The dead-end street: the side wall's own flow laid it 1.5 m off; a later frame without that
    flow puts the band at the end wall's 12 m, beyond the corridor, which says nothing of the flank."""
    mask = wall_mask()
    inv = np.full((240, 320), np.nan, np.float32)
    inv[:, :40] = 1.0 / 1.5
    env = envelope()
    env.see(0.0, [0, 0, 10], 0.0, mask, (12.0, 0.0), from_flow=False, inv_depth=inv)
    env.see(0.1, [0, 0, 10], 0.0, mask, (12.0, 0.0), from_flow=False)
    assert env.nearest_wall([0, 0, 10]) < 3.0


def test_a_wall_beside_a_stalled_vehicle_is_not_forgotten_while_it_stays_near():
    """Slow, the vehicle measures no distance, so frames bring no new points: a wall 2.5 m ahead must
    still stop it 30 s later (memory_s is 10); a wall 20 m off is forgotten as before."""
    env = envelope(memory_s=10.0)
    env.see(0.0, [0, 0, 10], 0.0, wall_mask(), (2.5, 0.0), from_flow=False)
    env.see(0.1, [-17.5, 0, 10], 0.0, wall_mask(slice(150, 170)), (20.0, 0.0), from_flow=False)
    for k in range(300):  # 30 s of frames at no known distance, back where it stalled
        env.see(0.2 + 0.1 * k, [0, 0, 10], 0.0, wall_mask(slice(0, 40)), None, from_flow=True)
    pts = env.walls.points()
    assert len(pts) and np.max(pts[:, 0]) < 3.0  # the near wall kept, the far one (x 2.5 from 20 m off) gone
    out = env.bound(30.2, [0, 0, 10], 0.0, [0, 0, 0], [2.0, 0.0, 0.0, 0.0], 0.05)
    assert out.command[0] <= 0.0 and (out.mode == "retreat" or "wall" in out.cuts), out  # not toward it


def test_a_flank_at_the_image_edge_nearer_than_the_boc_is_laid_out_at_its_own_depth():
    """A street's side wall masked with the end wall: the BoC's distance (12 m) is the end wall's, the
    left edge's own flow says 1.5 m. The left-forward diagonal is closed; a band whose flow says
    farther than the BoC's stays at the BoC's distance (never laid out farther)."""
    mask = wall_mask()
    inv = np.full((240, 320), np.nan, np.float32)
    inv[:, :40] = 1.0 / 1.5   # the left edge: the side wall
    inv[:, 280:] = 1.0 / 40.0  # the right edge says farther: ignored
    env = envelope()
    env.see(0.0, [0, 0, 10], 0.0, mask, (12.0, 0.0), from_flow=False, inv_depth=inv)
    left_fwd = [1.0 / math.sqrt(2), -1.0 / math.sqrt(2), 0.0, 0.0]  # FRD: forward and left at 45 deg
    cut = env.bound(0.0, [0, 0, 10], 0.0, [1.0, 0, 0], [2 * c for c in left_fwd], 0.05)  # moving: no retreat
    assert "wall" in cut.cuts and np.hypot(*cut.command[:2]) < 0.5
    assert env.nearest_wall([0, 0, 10]) < 3.0
    ahead = np.array([p for p in env.walls.points() if abs(p[1]) < 1.0])  # the lane ahead: the BoC's distance
    assert len(ahead) and ahead[:, 0].min() == pytest.approx(12.0, abs=0.6)
    right = env.walls.points()[env.walls.points()[:, 1] < -2.0]
    assert len(right) == 0 or right[:, 0].max() <= 12.5  # nothing farther than the BoC's distance
    plain = envelope()  # without the flow's depths the flank is beyond the corridor: not laid out
    plain.see(0.0, [0, 0, 10], 0.0, mask, (12.0, 0.0), from_flow=False)
    assert plain.nearest_wall([0, 0, 10]) > 10.0


def test_a_flank_nearer_only_by_the_flows_own_error_stays_at_the_boc_distance():
    """Slow, the flow's error at the image edge is worth a large inverse depth: a band that reads 1.5 m
    within twice that error is noise, not a side wall (drawn 0.6 m off in free air at 0.24 m/s, it
    made the real-time head_on retreat 17 m short of the tower)."""
    mask = wall_mask()
    inv = np.full((240, 320), np.nan, np.float32)
    inv[:, :40] = 1.0 / 1.5
    unsure, sure = envelope(), envelope()
    unsure.see(0.0, [0, 0, 10], 0.0, mask, (12.0, 0.0), from_flow=False, inv_depth=inv,
               inv_sigma=np.full(inv.shape, 0.35, np.float32))
    sure.see(0.0, [0, 0, 10], 0.0, mask, (12.0, 0.0), from_flow=False, inv_depth=inv,
             inv_sigma=np.full(inv.shape, 0.05, np.float32))
    assert unsure.nearest_wall([0, 0, 10]) > 10.0
    assert sure.nearest_wall([0, 0, 10]) < 3.0

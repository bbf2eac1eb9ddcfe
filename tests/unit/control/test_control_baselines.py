"""Baseline avoidance laws (flow balancing, radial flow balancing) and the policy's method switch."""
import numpy as np
import pytest

from common.camera import Intrinsics
from common.settings import PolicySettings
from services.control.baselines import (
    FlowBalancer,
    balance_law,
    balance_yaw_rate,
    derotate,
    half_magnitudes,
    half_slices,
    radial_balance_yaw_rate,
)
from services.control.interaction import interaction_matrix, yaw_flow
from services.control.laws import METHODS
from services.control.policy import Policy
from services.control.radial import radial_flow
from tests.helpers import obs, policy

MASK_METHODS = [m for m in METHODS if m != "depth_reactive"]  # depth_reactive triggers on its own sensor

SMALL = Intrinsics.from_hfov(160, 120, 90.0)
DT = 0.1
MAX_YAW = PolicySettings().max_speed[3]


def halves_flow(left_mag, right_mag, h=120, w=160):
    """Flow with |u| = left_mag on the left half and right_mag on the right (expansion-like signs)."""
    f = np.zeros((h, w, 2), np.float32)
    f[:, : w // 2, 0] = -left_mag
    f[:, w // 2:, 0] = right_mag
    return f


def half_mask(side, intr=SMALL):
    m = np.zeros((intr.h, intr.w), np.float32)
    if side == "right":
        m[:, intr.w // 2:] = 1
    else:
        m[:, : intr.w // 2] = 1
    return m


# ---------------------------------------------------------------- pure laws
def test_half_slices_symmetric_and_magnitudes_are_abs_u_plus_abs_v():
    assert half_slices(160) == (slice(0, 80), slice(80, 160))
    assert half_slices(7) == (slice(0, 3), slice(4, 7))  # centre column in neither half
    f = np.zeros((2, 4, 2), np.float32)
    f[0, 0] = (-1.0, 2.0)  # left: |u| + |v| = 3
    f[1, 3] = (0.5, -0.25)  # right: 0.75
    assert half_magnitudes(f) == pytest.approx((3.0, 0.75))


def test_balance_sign_more_flow_left_turns_right_and_mirrors():
    gain = 0.4  # small enough not to saturate: checks the value, not only the sign
    r = balance_yaw_rate(halves_flow(3.0, 1.0), gain, MAX_YAW)
    assert r == pytest.approx(gain * (3 - 1) / (3 + 1))
    assert r > 0  # FRD: positive = turn right, away from the nearer (faster-flowing) left side
    mirrored = balance_yaw_rate(halves_flow(1.0, 3.0), gain, MAX_YAW)
    assert mirrored == pytest.approx(-r)
    # a mirrored arbitrary field gives exactly the mirrored rate
    rng = np.random.default_rng(0)
    f = rng.normal(size=(120, 160, 2)).astype(np.float32)
    f[:, :80] *= 2.0
    fm = f[:, ::-1].copy()
    fm[..., 0] *= -1
    assert balance_yaw_rate(f, gain, MAX_YAW) > 0
    assert balance_yaw_rate(fm, gain, MAX_YAW) == pytest.approx(-balance_yaw_rate(f, gain, MAX_YAW), rel=1e-5)


def test_balance_saturates_at_max_yaw_rate():
    f = halves_flow(3.0, 1.0)
    assert 5.0 * 0.5 > MAX_YAW  # the authors' k = 5 would ask for 2.5 rad/s here
    assert balance_yaw_rate(f, 5.0, MAX_YAW) == pytest.approx(MAX_YAW)
    assert balance_yaw_rate(halves_flow(1.0, 3.0), 5.0, MAX_YAW) == pytest.approx(-MAX_YAW)
    assert balance_yaw_rate(halves_flow(1.0, 0.0), 100.0, 0.3) == pytest.approx(0.3)


def test_balance_zero_or_bad_flow_gives_zero_not_nan():
    z = np.zeros((120, 160, 2), np.float32)
    r = balance_yaw_rate(z, 5.0, MAX_YAW)
    assert r == 0.0 and np.isfinite(r)
    assert balance_yaw_rate(z + 1e-12, 5.0, MAX_YAW) == 0.0  # numerically zero: no full-gain noise
    assert balance_law(0.0, 0.0, 5.0, MAX_YAW) == 0.0
    assert balance_law(float("nan"), 1.0, 5.0, MAX_YAW) == 0.0
    f = halves_flow(3.0, 1.0)
    f[0, 0] = np.nan  # a failed flow vector counts as zero, does not poison the sum
    assert np.isfinite(balance_yaw_rate(f, 5.0, MAX_YAW)) and balance_yaw_rate(f, 0.4, MAX_YAW) > 0


def test_radial_balance_turns_away_from_the_mask():
    R = radial_flow(SMALL.h, SMALL.w, 10.0)
    right = radial_balance_yaw_rate(half_mask("right"), R, 7.5, MAX_YAW)
    left = radial_balance_yaw_rate(half_mask("left"), R, 7.5, MAX_YAW)
    assert right < 0  # building on the right: turn left
    assert left > 0
    assert right == pytest.approx(-MAX_YAW) and left == pytest.approx(MAX_YAW)  # one-sided mask: saturated
    assert radial_balance_yaw_rate(np.zeros((SMALL.h, SMALL.w)), R, 7.5, MAX_YAW) == 0.0
    # partial masks, unsaturated: the value follows the law on F* = R * M
    m = half_mask("right") * 0.5
    m[:, :40] = 0.25
    F = R * m[..., None]
    wl, wr = half_magnitudes(F)
    assert wr > wl
    assert radial_balance_yaw_rate(m, R, 0.2, MAX_YAW) == pytest.approx(0.2 * (wl - wr) / (wl + wr), rel=1e-5)


def test_balancer_fast_path_equals_pure_functions():
    R = radial_flow(SMALL.h, SMALL.w, 10.0)
    fb = FlowBalancer(SMALL, DT, R)
    rng = np.random.default_rng(1)
    m = rng.uniform(size=(SMALL.h, SMALL.w)).astype(np.float32)
    m[:, 90:] *= 0.3
    r, wl, wr = fb.radial(m, 0.2, MAX_YAW)
    assert r == pytest.approx(radial_balance_yaw_rate(m, R, 0.2, MAX_YAW), rel=1e-5)
    assert (wl, wr) == pytest.approx(half_magnitudes(R * m[..., None]), rel=1e-5)
    flow = rng.normal(size=(SMALL.h, SMALL.w, 2)).astype(np.float32)
    r, wl, wr = fb.observed(flow, 0.3, 0.2, MAX_YAW)
    assert r == pytest.approx(balance_yaw_rate(derotate(flow, SMALL, DT, 0.3), 0.2, MAX_YAW), rel=1e-5)


def test_derotation_removes_the_feedback_of_the_own_turn():
    """Straight at a building ahead while turning right: without derotation the law turns further right."""
    inv = np.full((SMALL.h, SMALL.w), 1 / 20, np.float32)  # symmetric scene: no reason to turn
    v = np.array([1.0, 0.0, 0.0, 0.3])  # flying forward while yawing right
    flow = interaction_matrix(SMALL, inv, DT) @ v
    # with the authors' k = 5 the own 0.3 rad/s turn is read as a left obstacle: ~0.46 rad/s more right turn
    assert balance_yaw_rate(flow, 5.0, MAX_YAW) > 0.3
    assert abs(balance_yaw_rate(derotate(flow, SMALL, DT, 0.3), 5.0, MAX_YAW)) < 1e-3
    # pure yaw alone is symmetric in |u| + |v|: the feedback comes from its mix with translation
    assert abs(balance_yaw_rate(yaw_flow(SMALL, DT, 0.3), 5.0, MAX_YAW)) < 1e-3
    np.testing.assert_allclose(derotate(yaw_flow(SMALL, DT, 0.3), SMALL, DT, 0.3), 0.0, atol=1e-6)


# ---------------------------------------------------------------- policy dispatch
def test_policy_method_dispatch_speeds_and_diagnostics():
    m = half_mask("right")
    inv = np.where(m > 0.5, 1 / 15, 1 / 200).astype(np.float32)
    flow = interaction_matrix(SMALL, inv, DT) @ np.array([2.0, 0.0, 0.0, 0.0])
    cfg0 = PolicySettings()
    out = {}
    for method in MASK_METHODS:
        d = Policy(SMALL, DT, policy(method=method)).step(obs(m, flow=flow))
        assert d.mode == "avoid", method
        assert d.diagnostics["method"] == method
        assert np.all(np.isfinite(d.command))
        assert np.all(np.abs(d.command) <= np.array(cfg0.max_speed) + 1e-9)
        out[method] = d
    fb, rfb = out["flow_balance"], out["radial_flow_balance"]
    assert fb.command[0] == pytest.approx(cfg0.fb_speed)
    assert rfb.command[0] == pytest.approx(cfg0.rfb_speed)
    assert fb.command[1] == 0.0 and rfb.command[1] == 0.0  # baselines steer by yaw only
    # building (nearer, more flow) on the right: both turn left
    assert fb.command[3] < 0 and rfb.command[3] < 0
    for d in (fb, rfb):
        assert d.diagnostics["wR"] > d.diagnostics["wL"] >= 0
        assert d.diagnostics["loss"] is None  # no CEM ran
    assert out["fsvs"].diagnostics["loss"] is not None


def test_policy_flow_balance_first_frame_and_derotation_source():
    p = Policy(SMALL, DT, policy(method="flow_balance"))
    d = p.step(obs(half_mask("right"), flow=None))
    assert d.mode == "avoid" and d.command[3] == 0.0 and d.command[0] == pytest.approx(0.75)
    assert d.diagnostics["wL"] is None
    # symmetric scene, forward flight while turning right at the rate in force: derotated -> no turn
    inv = np.full((SMALL.h, SMALL.w), 1 / 20, np.float32)
    flow = interaction_matrix(SMALL, inv, DT) @ np.array([0.75, 0.0, 0.0, 0.4])
    d = p.step(obs(half_mask("right"), flow=flow, last_command=np.array([0.75, 0.0, 0.0, 0.4])))
    assert abs(d.command[3]) < 1e-3 and d.diagnostics["yaw_rate_derot"] == pytest.approx(0.4)
    # the measured rate wins over the command
    d = p.step(obs(half_mask("right"), flow=flow, flow_yaw_rate=0.4, last_command=np.zeros(4)))
    assert abs(d.command[3]) < 1e-3 and d.diagnostics["yaw_rate_derot"] == pytest.approx(0.4)
    # without derotation the same flow makes it turn further right (feeding back on its own rotation)
    q = Policy(SMALL, DT, policy(method="flow_balance", fb_derotate=False))
    d = q.step(obs(half_mask("right"), flow=flow, last_command=np.array([0.75, 0.0, 0.0, 0.4])))
    assert d.command[3] > 0.15  # ~0.26 rad/s of spurious right turn at 0.75 m/s, 0.4 rad/s


def test_policy_baselines_share_goal_mode_and_altitude_hold():
    for method in MASK_METHODS:
        p = Policy(SMALL, DT, policy(method=method))
        g = p.step(obs(None, goal_enu=np.array([0.0, 100.0, 40.0])))
        ref = Policy(SMALL, DT).step(obs(None, goal_enu=np.array([0.0, 100.0, 40.0])))
        assert g.mode == "goal" and np.allclose(g.command, ref.command)
        low = Policy(SMALL, DT, policy(method=method)).step(
            obs(half_mask("left"), position_enu=np.array([0.0, 0.0, 20.0])))
        high = Policy(SMALL, DT, policy(method=method)).step(
            obs(half_mask("left"), position_enu=np.array([0.0, 0.0, 40.0])))
        assert low.mode == high.mode == "avoid"
        assert low.command[2] < 0 < high.command[2], method


def test_policy_baseline_gains_and_speeds_are_settings():
    cfg = policy(method="radial_flow_balance", rfb_gain=0.1, rfb_speed=1.0)
    d = Policy(SMALL, DT, cfg).step(obs(half_mask("right")))
    assert d.command[0] == pytest.approx(1.0) and d.command[3] == pytest.approx(-0.1)
    fast = policy(method="radial_flow_balance", rfb_speed=5.0)
    d = Policy(SMALL, DT, fast).step(obs(half_mask("right")))
    assert d.command[0] == pytest.approx(PolicySettings().max_speed[0])  # forward speed still bounded


@pytest.mark.parametrize("bad", ["", "FSVS", "depth", None])
def test_policy_invalid_method_raises(bad):
    with pytest.raises(ValueError):
        Policy(SMALL, DT, policy(method=bad))
    with pytest.raises(ValueError):
        Policy(SMALL, DT, policy(method="flow_balance", fb_gain=-1.0))


# ---------------------------------------------------------------- depth_reactive
def depth_wall(side, d=5.0, far=10.0):
    img = np.full((60, 80), far, np.float32)
    if side == "right":
        img[:, 40:] = d
    elif side == "left":
        img[:, :40] = d
    elif side == "both":
        img[:] = d
    return img


def test_depth_reactive_turns_to_the_freer_side_and_slows():
    p = policy(method="depth_reactive")
    d_right = Policy(SMALL, DT, p).step(obs(None, depth_m=depth_wall("right")))
    d_left = Policy(SMALL, DT, p).step(obs(None, depth_m=depth_wall("left")))
    assert d_right.mode == d_left.mode == "avoid"
    assert d_right.command[3] < 0 < d_left.command[3]  # wall on the right: turn left, and mirrored
    assert 0 < d_right.command[0] < p.dr_speed  # 5 m away: slowed, not stopped
    stop = Policy(SMALL, DT, p).step(obs(None, depth_m=depth_wall("right", d=1.5)))
    assert stop.command[0] == 0.0


def test_depth_reactive_breaks_a_symmetric_wall_toward_the_goal_and_ignores_far_things():
    p = policy(method="depth_reactive")
    goal_left = np.array([50.0, 50.0, 30.0])  # heading east, goal north-east: to the left
    d = Policy(SMALL, DT, p).step(obs(None, depth_m=depth_wall("both"), goal_enu=goal_left))
    assert d.mode == "avoid" and d.command[3] < 0
    clear = Policy(SMALL, DT, p).step(obs(None, depth_m=depth_wall("none")))
    ref = Policy(SMALL, DT).step(obs(None))
    assert clear.mode == "goal" and np.allclose(clear.command, ref.command)
    assert Policy(SMALL, DT, p).step(obs(half_mask("right"), depth_m=None)).mode == "goal"  # it never reads the mask

"""Algorithm core of the control service: radial flow, L(Z), flow depth, CEM, mode logic."""
import itertools
import math

import numpy as np
import pytest

from common.camera import Intrinsics
from common.geometry import body_frd_to_enu, camera_rotation_world, world_to_camera
from common.settings import PolicySettings
from services.control import radial_flow
from services.control.cem import CEM, CEMConfig, quadratic_terms
from services.control.flow_depth import INV_DEPTH_RANGE, inverse_depth_from_flow, metric_inverse_depth
from services.control.interaction import InteractionQuadratic, interaction_matrix, yaw_flow
from services.control.policy import Policy
from tests.helpers import obs, policy

INTR = Intrinsics.from_hfov(320, 240, 90.0)
SMALL = Intrinsics.from_hfov(160, 120, 90.0)
DT = 0.1
BOUNDS = np.array([2.0, 2.0, 1.0, 0.5])


def box_qp(A, b, lo, hi):
    """Exact min of v'Av - 2b'v on a 4-D box by trying every active set (3^4)."""
    best = (None, np.inf)
    for act in itertools.product((0, 1, 2), repeat=4):
        v = np.where(np.array(act) == 1, lo, hi).astype(float)
        free = [i for i in range(4) if act[i] == 0]
        fixed = [i for i in range(4) if act[i] != 0]
        if free:
            rhs = b[free] - A[np.ix_(free, fixed)] @ v[fixed]
            v[free] = np.linalg.solve(A[np.ix_(free, free)], rhs)
            if np.any(v[free] < lo[free] - 1e-9) or np.any(v[free] > hi[free] + 1e-9):
                continue
        loss = v @ A @ v - 2 * b @ v
        if loss < best[1]:
            best = (v, loss)
    return best


def building_scene(intr, side):
    """Mask of one half of the image, building at 20 m, background at 200 m."""
    m = np.zeros((intr.h, intr.w), np.float32)
    if side == "right":
        m[:, intr.w // 2:] = 1
    elif side == "left":
        m[:, : intr.w // 2] = 1
    inv_z = np.where(m > 0.5, 1 / 20, 1 / 200).astype(np.float32)
    return m, inv_z


# ---------------------------------------------------------------- radial flow
def test_radial_flow_formula_and_centre():
    h, w, lam = 240, 320, 10.0
    R = radial_flow(h, w, lam)
    assert R.shape == (h, w, 2) and R.dtype == np.float32
    assert np.isfinite(R).all()
    for i, j in [(0, 0), (10, 300), (200, 40), (120, 161), (239, 319), (57, 160)]:
        n = math.hypot(i - h / 2, j - w / 2)
        assert R[i, j, 0] == pytest.approx(lam * (j - w / 2) / n, rel=1e-5)
        assert R[i, j, 1] == pytest.approx((i - h / 2) / n, rel=1e-5, abs=1e-7)
    assert np.all(R[h // 2, w // 2] == 0)
    # horizontal is lam times the unit direction: the push is mostly sideways
    assert np.abs(R[..., 0]).max() == pytest.approx(lam, rel=1e-5)
    assert np.isfinite(radial_flow(7, 9)).all()  # odd sizes: no exact centre pixel


# ---------------------------------------------------------------- interaction matrix
def _pixel_after_motion(p_world, pos, yaw, v, dt):
    pos2 = pos + body_frd_to_enu(v[0], v[1], v[2], yaw) * dt
    yaw2 = yaw - v[3] * dt  # FRD yaw rate is clockwise: ENU yaw decreases
    return INTR.project(world_to_camera(p_world, pos2, yaw2))


@pytest.mark.parametrize("dof", range(4))
def test_interaction_matrix_matches_finite_differences(dof):
    pos, yaw = np.array([3.0, -2.0, 40.0]), 0.7
    x, y = INTR.normalized_grid()
    h_fd = 1e-4
    for (i, j), Z in [((30, 40), 12.0), ((200, 300), 35.0), ((120, 160), 8.0), ((5, 250), 80.0), ((180, 20), 20.0)]:
        p_cam = np.array([x[i, j] * Z, y[i, j] * Z, Z], dtype=np.float64)
        p_world = pos + camera_rotation_world(yaw) @ p_cam
        v = np.zeros(4)
        v[dof] = 1.0
        fd = (_pixel_after_motion(p_world, pos, yaw, v, h_fd) - _pixel_after_motion(p_world, pos, yaw, v, -h_fd)) / 2
        inv = np.full((INTR.h, INTR.w), 1.0 / Z, np.float32)
        pred = interaction_matrix(INTR, inv, h_fd)[i, j] @ v
        np.testing.assert_allclose(pred, fd, rtol=1e-3, atol=1e-6)
    # the frame-period scale is linear: L(dt) = dt * L(1)
    L1, Ld = interaction_matrix(INTR, 0.05, 1.0), interaction_matrix(INTR, 0.05, DT)
    np.testing.assert_allclose(Ld, DT * L1, rtol=1e-5, atol=1e-7)


def test_yaw_flow_is_the_yaw_column():
    L = interaction_matrix(INTR, 0.03, DT)
    np.testing.assert_allclose(yaw_flow(INTR, DT, 0.4), 0.4 * L[..., 3], rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------- flow depth
def test_flow_depth_recovers_metric_inverse_depth_with_yaw():
    rng = np.random.default_rng(1)
    inv_true = rng.uniform(1 / 100, 1 / 5, (INTR.h, INTR.w)).astype(np.float32)
    v = np.array([2.0, 0.3, -0.2, 0.4])  # yaw flow ~8x the translational flow
    flow = interaction_matrix(INTR, inv_true, DT) @ np.array([*v[:3], 0.0]) + turn_flow(INTR, DT, v[3])
    inv = metric_inverse_depth(flow, INTR, DT, v[:3], v[3])
    ok = np.isfinite(inv)
    assert ok.mean() > 0.9  # only the focus-of-expansion neighbourhood is refused
    np.testing.assert_allclose(inv[ok], inv_true[ok], rtol=2e-3)
    # forgetting derotation would be badly wrong: that is why it is done first
    wrong = metric_inverse_depth(flow, INTR, DT, v[:3], 0.0)
    assert np.nanmedian(np.abs(wrong / inv_true - 1)) > 1.0


def test_flow_depth_hover_foe_and_nan_give_prior_in_range():
    lo, hi = INV_DEPTH_RANGE
    rng = np.random.default_rng(2)
    noise = rng.normal(0, 0.3, (INTR.h, INTR.w, 2)).astype(np.float32)
    hover = inverse_depth_from_flow(noise, INTR, DT, speed=0.0, yaw_rate=0.0, prior=1 / 30)
    np.testing.assert_allclose(hover, 1 / 30)  # no speed: flow carries no depth
    flow = interaction_matrix(INTR, 1 / 25, DT) @ np.array([2.0, 0, 0, 0])
    flow[:10, :10] = np.nan
    inv = inverse_depth_from_flow(flow, INTR, DT, speed=2.0, yaw_rate=0.0, prior=1 / 30)
    assert np.isfinite(inv).all() and inv.min() >= lo and inv.max() <= hi
    assert inv[120, 160] == pytest.approx(1 / 30)  # focus of expansion -> prior
    assert inv[:10, :10] == pytest.approx(1 / 30)
    assert inv[20, 20] == pytest.approx(1 / 25, rel=1e-3)
    # more flow means nearer (the authors' 1/(100|f|+1) has this backwards)
    near = inverse_depth_from_flow(3 * flow, INTR, DT, speed=2.0, yaw_rate=0.0)
    assert near[20, 20] == pytest.approx(3 / 25, rel=1e-3)
    # normalised by speed: same flow at half the speed means twice as near, clipped
    assert inverse_depth_from_flow(flow, INTR, DT, 1.0, 0.0)[20, 20] == pytest.approx(2 / 25, rel=1e-3)
    assert inverse_depth_from_flow(100 * flow, INTR, DT, 2.0, 0.0).max() == pytest.approx(hi)


# ---------------------------------------------------------------- quadratic terms and CEM
def test_quadratic_terms_equal_brute_force_loss():
    rng = np.random.default_rng(3)
    F = rng.normal(0, 3, (SMALL.h, SMALL.w, 2)).astype(np.float32)
    mask = (rng.uniform(size=(SMALL.h, SMALL.w)) > 0.6).astype(np.float32)
    quad = InteractionQuadratic(SMALL, DT)
    inv = rng.uniform(1 / 50, 1 / 5, (SMALL.h, SMALL.w)).astype(np.float32)
    L = interaction_matrix(SMALL, inv, DT)
    for w in (None, np.ones_like(mask), mask):
        A, b, c = quadratic_terms(L, F, w)
        A2, b2, c2 = quad.terms(inv, F, w)
        ww = np.ones_like(mask) if w is None else w
        for v in rng.uniform(-1, 1, (4, 4)) * BOUNDS:
            brute = float((ww[..., None] * ((L @ v) - F) ** 2).sum(dtype=np.float64))
            assert v @ A @ v - 2 * b @ v + c == pytest.approx(brute, rel=1e-4)
            assert v @ A2 @ v - 2 * b2 @ v + c2 == pytest.approx(brute, rel=1e-4)
    # masked-only and all-pixel losses really differ (both settings must be reachable)
    assert not np.allclose(quadratic_terms(L, F, mask)[0], quadratic_terms(L, F, None)[0])


@pytest.mark.parametrize("seed", range(5))
def test_cem_recovers_known_velocity(seed):
    rng = np.random.default_rng(seed)
    inv = rng.uniform(1 / 50, 1 / 5, (SMALL.h, SMALL.w))
    L = interaction_matrix(SMALL, inv, DT)
    v_star = rng.uniform(-0.8, 0.8, 4) * BOUNDS
    A, b, c = quadratic_terms(L, L @ v_star, None)
    v, loss = CEM(CEMConfig(lower=tuple(-BOUNDS), upper=tuple(BOUNDS), seed=seed)).solve(A, b, c)
    assert np.all(np.abs(v - v_star) <= 0.05 * BOUNDS), (v, v_star)
    assert loss >= -1e-6 * c


def test_cem_respects_bounds_warm_start_and_reset():
    A, b = np.eye(4), np.array([10.0, -10.0, 10.0, -10.0])  # optimum far outside the box
    lo, hi = (0.0, -2.0, -0.5, -0.5), (2.0, 2.0, 0.5, 0.5)
    cem = CEM(CEMConfig(lower=lo, upper=hi, seed=0))
    v, loss = cem.solve(A, b)
    np.testing.assert_allclose(v, [2.0, -2.0, 0.5, -0.5], atol=1e-9)
    frozen = CEM(CEMConfig(lower=lo, upper=hi, iterations=0))  # returns the start point
    frozen.last = np.array([5.0, 1.0, -3.0, 0.1])
    np.testing.assert_allclose(frozen.solve(A, b)[0], [2.0, 1.0, -0.5, 0.1])  # warm start, clipped
    frozen.reset()
    np.testing.assert_allclose(frozen.solve(A, b)[0], [0.0, 0.0, 0.0, 0.0])
    # the incumbent stays in the pool: a warm-started solve is never worse
    rng = np.random.default_rng(4)
    M = rng.normal(size=(6, 4))
    A2, b2 = M.T @ M, rng.normal(size=4)
    cem2 = CEM(CEMConfig(lower=lo, upper=hi, iterations=1, seed=1))
    losses = [cem2.solve(A2, b2)[1] for _ in range(4)]
    assert all(l2 <= l1 + 1e-12 for l1, l2 in zip(losses, losses[1:], strict=False))


@pytest.mark.parametrize("loss_over", ["all", "mask"])
def test_cem_on_desired_flow_pushes_away_and_finds_box_optimum(loss_over):
    R = radial_flow(SMALL.h, SMALL.w)
    lo, hi = np.array([0.0, -2.0, -0.5, -0.5]), np.array([2.0, 2.0, 0.5, 0.5])
    out = {}
    for side in ("right", "left"):
        m, inv = building_scene(SMALL, side)
        A, b, c = quadratic_terms(interaction_matrix(SMALL, inv, DT), R * m[..., None],
                                  None if loss_over == "all" else m)
        v, loss = CEM(CEMConfig(lower=tuple(lo), upper=tuple(hi), iterations=10, seed=0)).solve(A, b, c)
        v_opt, l_opt = box_qp(A, b, lo, hi)
        assert loss - c <= l_opt + 1e-3 * c  # CEM reaches the exact box optimum's loss
        # vz is nearly flat in this loss (a mirror-symmetric mask says nothing vertical), so
        # only the well-determined DoFs are compared with the exact optimum
        np.testing.assert_allclose(v[[0, 1, 3]], v_opt[[0, 1, 3]], atol=0.05 * hi.max())
        out[side] = v
    r, lft = out["right"], out["left"]
    assert r[1] < 0 and r[3] < 0, r  # building on the right: go / turn left
    assert lft[1] > 0 and lft[3] > 0, lft
    np.testing.assert_allclose((lft * [1, -1, 1, -1])[[0, 1, 3]], r[[0, 1, 3]], atol=0.05 * hi.max())  # mirror


# ---------------------------------------------------------------- policy
def area_mask(frac, intr=SMALL, centre=False):
    """Mask covering `frac` of the image: a band at the right edge, or centred."""
    m = np.zeros((intr.h, intr.w), np.float32)
    n = int(round(frac * intr.w))
    if centre:
        m[:, (intr.w - n) // 2:(intr.w + n) // 2] = 1
    else:
        m[:, intr.w - n:] = 1
    return m


def test_policy_idle_without_goal_and_arrival():
    p = Policy(SMALL, DT)
    d = p.step(obs(area_mask(0.5), goal_enu=None))
    assert d.mode == "idle" and np.all(d.command == 0)
    d = p.step(obs(area_mask(0.5), goal_enu=np.array([1.0, 0.5, 30.5])))
    assert d.mode == "arrived" and np.all(d.command == 0)


def test_policy_goal_mode_turns_climbs_and_slows():
    p = Policy(SMALL, DT)
    left = p.step(obs(goal_enu=np.array([0.0, 100.0, 40.0])))  # north = left of an east heading
    assert left.mode == "goal"
    assert left.command[3] < 0  # FRD: left turn is negative
    assert left.command[2] < 0  # goal above: climb = negative down-velocity
    right = p.step(obs(goal_enu=np.array([0.0, -100.0, 30.0])))
    assert right.command[3] > 0
    ahead = p.step(obs())
    assert ahead.command[0] == pytest.approx(PolicySettings().cruise_speed)
    assert left.command[0] < 0.1 * ahead.command[0]  # 90 deg off: turn before cruising
    assert abs(ahead.command[3]) < 1e-9 and abs(ahead.command[1]) < 1e-9


def test_policy_hysteresis_keeps_mode_between_thresholds():
    cfg = PolicySettings()
    mid = area_mask((cfg.engage_area + cfg.release_area) / 2)
    p = Policy(SMALL, DT, cfg)
    assert p.step(obs(mid)).mode == "goal"  # not enough to engage
    assert p.step(obs(area_mask(cfg.engage_area + 0.05))).mode == "avoid"
    assert p.step(obs(mid)).mode == "avoid"  # not little enough to release
    assert p.step(obs(mid, track_id=2)).mode == "goal"  # another building must earn it
    assert p.step(obs(area_mask(0.5), track_id=2)).mode == "avoid"
    assert p.step(obs(area_mask(cfg.release_area / 2), track_id=2)).mode == "goal"
    assert p.step(obs(mid, track_id=2)).mode == "goal"


def test_policy_boc_beyond_goal_ignored_and_near_boc_engages():
    big, sliver = area_mask(0.6), area_mask(0.02)
    goal = np.array([50.0, 0.0, 30.0])
    p = Policy(SMALL, DT)
    d = p.step(obs(big, boc_distance_m=80.0, goal_enu=goal))
    assert d.mode == "goal" and d.diagnostics["boc_ignored"]
    assert p.step(obs(big, boc_distance_m=30.0, goal_enu=goal)).mode == "avoid"
    p = Policy(SMALL, DT)
    assert p.step(obs(sliver, boc_distance_m=40.0)).mode == "goal"
    assert p.step(obs(sliver, boc_distance_m=10.0)).mode == "avoid"  # near: even a sliver
    assert p.step(obs(sliver, boc_distance_m=10.0)).mode == "avoid"  # and it holds


def test_policy_avoid_goes_away_from_the_building():
    for loss_over in ("all", "mask", "balanced"):
        cmds = {}
        for side in ("right", "left"):
            m, inv = building_scene(SMALL, side)
            flow = interaction_matrix(SMALL, inv, DT) @ np.array([2.0, 0, 0, 0])
            d = Policy(SMALL, DT, policy(loss_over=loss_over)).step(obs(m, flow=flow))
            assert d.mode == "avoid"
            assert np.all(np.abs(d.command) <= np.array(PolicySettings().max_speed) + 1e-9)
            cmds[side] = d.command
        assert cmds["right"][1] < 0 and cmds["right"][3] < 0, (loss_over, cmds)
        assert cmds["left"][1] > 0 and cmds["left"][3] > 0, (loss_over, cmds)


def test_policy_centre_coverage_damps_forward_speed():
    def vx(mask, mu):
        d = Policy(SMALL, DT, policy(mu=mu)).step(obs(mask))
        assert d.mode == "avoid"
        return d.command[0], d.diagnostics["centre_cov"]

    covered = area_mask(0.4, centre=True)
    free_vx, cov = vx(covered, 1.0)
    damped_vx, _ = vx(covered, 0.1)
    assert cov == 1.0 and free_vx > 1.0  # the radial flow asks for full speed at the building
    assert damped_vx == pytest.approx(0.1 * free_vx)
    side = area_mask(0.4)  # same area, centre patch free: mu must not act
    a, cov_side = vx(side, 1.0)
    assert cov_side == 0.0 and vx(side, 0.1)[0] == pytest.approx(a)


def test_policy_avoid_holds_goal_altitude():
    m = area_mask(0.5)
    low = Policy(SMALL, DT).step(obs(m, position_enu=np.array([0.0, 0.0, 20.0])))
    high = Policy(SMALL, DT).step(obs(m, position_enu=np.array([0.0, 0.0, 40.0])))
    assert low.mode == high.mode == "avoid"
    assert low.command[2] < 0 < high.command[2]  # 10 m below the goal climbs, above descends


def test_balanced_loss_moves_away_from_a_near_sliver():
    """A near building showing only a thin edge on the right: each loss still pushes left decisively."""
    m = np.zeros((SMALL.h, SMALL.w), np.float32)
    m[:, -8:] = 1.0
    inv = np.where(m > 0.5, 1 / 8, 1 / 60).astype(np.float32)
    flow = interaction_matrix(SMALL, inv, DT) @ np.array([1.0, 0, 0, 0])
    for loss_over in ("all", "mask", "balanced"):
        d = Policy(SMALL, DT, policy(loss_over=loss_over)).step(obs(m, flow=flow, boc_distance_m=8.0))
        assert d.mode == "avoid"
        push = -(d.command[1] / 2.0 + d.command[3] / 0.5)  # leftward effort, in bound units
        assert push > 0.9, (loss_over, d.command)


def test_policy_view_cone_keeps_the_sidestep_in_view():
    m, inv = building_scene(SMALL, "right")
    flow = interaction_matrix(SMALL, inv, DT) @ np.array([2.0, 0, 0, 0])
    free = Policy(SMALL, DT, PolicySettings()).step(obs(m, flow=flow)).command
    cfg = policy(view_cone_deg=20.0, view_slack=0.05)
    d = Policy(SMALL, DT, cfg).step(obs(m, flow=flow))
    lim = math.tan(math.radians(20.0)) * max(d.command[0], 0.0) + 0.05
    assert free[1] < -(lim + 0.05), free  # unconstrained, it sidesteps wider than the cone allows
    assert d.command[1] == pytest.approx(-lim) and d.diagnostics["sidestep_cut"] > 0
    np.testing.assert_allclose(d.command[[0, 3]], free[[0, 3]])  # only the sidestep is limited


def test_flow_along_the_translation_measures_the_masked_building():
    from services.control.boc_range import RangeSettings, measure
    from services.control.flow_depth import FlowDepth
    m, inv = building_scene(SMALL, "right")  # building at 20 m, background at 200 m
    v, yaw_rate, s = np.array([2.0, 0.3, 0.0]), 0.3, RangeSettings(PolicySettings().range_quantile)
    flow = interaction_matrix(SMALL, inv, DT) @ np.array([*v, 0.0]) + turn_flow(SMALL, DT, yaw_rate)
    fd = FlowDepth(SMALL, DT)
    assert 1 / measure(fd.along(flow, v, yaw_rate), m, s)[0] == pytest.approx(20.0, rel=0.02)
    assert 1 / measure(fd.along(flow, v, yaw_rate), 1 - m, s)[0] == pytest.approx(200.0, rel=0.02)
    assert measure(fd.along(flow, np.zeros(3), yaw_rate), m, s) is None  # hovering: no depth in flow
    assert measure(fd.along(flow, v, yaw_rate), np.zeros_like(m), s) is None


def test_flow_noise_makes_the_magnitude_read_near_but_not_the_projection():
    """A building at 60 m moves its pixels a fraction of a pixel per frame: flow noise of the same
    size makes |flow| (metric) read it far too near, the signed projection (along) does not."""
    from services.control.boc_range import RangeSettings, measure
    from services.control.flow_depth import FlowDepth
    rng = np.random.default_rng(3)
    m = np.ones((SMALL.h, SMALL.w), np.float32)
    v = np.array([2.0, 0.0, 0.0])
    flow = interaction_matrix(SMALL, np.full(m.shape, 1 / 60, np.float32), DT) @ np.array([*v, 0.0])
    flow = (flow + rng.normal(0, 0.3, flow.shape)).astype(np.float32)
    fd = FlowDepth(SMALL, DT)
    rho, sigma = measure(fd.along(flow, v, 0.0), m, RangeSettings(PolicySettings().range_quantile))
    assert 1 / rho == pytest.approx(60.0, rel=0.15) and 0 < sigma < 0.3 * rho
    magnitude = np.nanmedian(fd.metric(flow, v, 0.0))
    assert 1 / magnitude < 40.0  # what the magnitude said: a third too near, or worse


def test_boc_range_follows_an_approach_gates_outliers_and_restarts_per_track():
    from services.control.boc_range import BocRange, RangeSettings
    r, dist, t = BocRange(RangeSettings(PolicySettings().range_quantile)), 40.0, 0.0
    for k in range(30):  # 2 m/s toward it, noisy measurements of 1/dist
        noisy = 1 / dist * (1 + 0.1 * (-1) ** k)
        est = r.update(t, 1, 2.0, (noisy, 0.1 / dist))
        t, dist = t + 0.1, dist - 0.2
    assert est[0] == pytest.approx(dist + 0.2, rel=0.05) and est[1] < 0.1 * est[0]
    before = est[0]
    est = r.update(t, 1, 2.0, (1 / 5.0, 0.1 / 5.0))  # one frame of bad flow says 5 m
    assert r.rejected == 1 and est[0] > 0.8 * before
    assert r.update(t + 0.1, 2, 2.0, None) is None  # another building: nothing known about it yet
    assert r.update(t + 0.2, 2, 2.0, (1 / 50.0, 0.005))[0] == pytest.approx(50.0)
    assert r.update(t + 0.3, 2, 2.0, None) is not None  # coasting on the prediction
    assert r.update(t + 10.5, 2, 0.2, None) is None  # too long without a measurement


def test_policy_estimates_a_missing_boc_distance_from_flow():
    """A learned mask has no distance: near / beyond-the-goal rules must still act on one from flow."""
    sliver = np.zeros((SMALL.h, SMALL.w), np.float32)
    sliver[:, -max(2, SMALL.w // 25):] = 1  # a few per cent of the image: below engage_area
    v = np.array([2.0, 0.0, 0.0])
    for dist, mode in ((8.0, "avoid"), (60.0, "goal")):
        inv = np.where(sliver > 0.5, 1 / dist, 1 / 200).astype(np.float32)
        flow = interaction_matrix(SMALL, inv, DT) @ np.array([*v, 0.0])
        d = Policy(SMALL, DT).step(obs(sliver, flow=flow, boc_distance_m=None, track_id=None))
        assert d.mode == mode and d.diagnostics["boc_distance_flow"] == pytest.approx(dist, rel=0.05)
    off = Policy(SMALL, DT, policy(distance_from_flow=False)).step(
        obs(sliver, flow=interaction_matrix(SMALL, np.where(sliver > 0.5, 1 / 8.0, 1 / 200).astype(np.float32), DT)
            @ np.array([*v, 0.0]), boc_distance_m=None, track_id=None))
    assert off.mode == "goal"  # without the estimate a near sliver goes unnoticed


def test_policy_lets_a_distant_unmeasured_tower_go_and_probes_when_it_cannot_tell():
    """Learned masks: a held BoC that flow puts beyond far_release_m is released even above
    release_area, and a vehicle that hovers in front of a covered centre keeps probe_speed
    forward, so flow can measure the distance at all (it once crept sideways until timeout)."""
    cfg = PolicySettings()
    fsvs = cfg
    tower = area_mask((cfg.engage_area + cfg.release_area) / 2, centre=True)  # held, not enough to engage
    v = np.array([2.0, 0.0, 0.0])

    def seen_at(dist, mask=tower):
        inv = np.where(mask > 0.5, 1 / dist, 1 / 200).astype(np.float32)
        return interaction_matrix(SMALL, inv, DT) @ np.array([*v, 0.0])
    for dist, mode in ((20.0, "avoid"), (45.0, "goal")):
        p = Policy(SMALL, DT, cfg)
        assert p.step(obs(area_mask(0.5, centre=True), boc_distance_m=None, track_id=None)).mode == "avoid"
        d = p.step(obs(tower, flow=seen_at(dist), boc_distance_m=None, track_id=None))
        assert d.mode == mode, (dist, d.diagnostics)
    # the oracle's own distance is never second-guessed: 45 m and held stays held
    p = Policy(SMALL, DT, cfg)
    p.step(obs(area_mask(0.5, centre=True), boc_distance_m=45.0))
    assert p.step(obs(tower, flow=seen_at(45.0), boc_distance_m=45.0)).mode == "avoid"
    # hovering (no depth from flow) with the centre covered: forward at probe_speed, not mu x cruise
    p = Policy(SMALL, DT, cfg)
    still = dict(velocity_enu=np.zeros(3), last_command=np.zeros(4), boc_distance_m=None, track_id=None)
    d = p.step(obs(area_mask(0.5, centre=True), flow=np.zeros((SMALL.h, SMALL.w, 2), np.float32), **still))
    assert d.mode == "avoid" and d.command[0] == pytest.approx(fsvs.probe_speed)
    for dist in (20.0, 3.0):
        known = p.step(obs(area_mask(0.5, centre=True), boc_distance_m=dist, flow=np.zeros((SMALL.h, SMALL.w, 2),
                                                                                            np.float32),
                           **{k: v for k, v in still.items() if k != "boc_distance_m"}))
        if dist == 20.0:  # seconds away: approached no faster than reaching it in cover_ttc_s
            assert known.command[0] == pytest.approx(dist / fsvs.cover_ttc_s, rel=0.02)
        else:  # near: mu damping as in the paper
            assert known.command[0] < fsvs.probe_speed


# ---------------------------------------------------------------- per-frame fast paths vs straightforward references
def _turned(x, y, dt, yaw_rate):
    """The shift of the ray (x, y, 1) in a turn right by a = yaw_rate dt, per second: to
    ((x cos a - sin a) / q, y / q), q = x sin a + cos a."""
    a = float(np.clip(yaw_rate * dt, -0.5, 0.5))
    q = x * math.sin(a) + math.cos(a)
    du = (((x * math.cos(a) - math.sin(a)) / q - x) / dt).astype(np.float32)
    return du, y * ((1.0 / q - 1.0) / dt).astype(np.float32)


def turn_flow(intr, dt, yaw_rate):
    """(h, w, 2) px: the flow of a turn alone, exactly (the interaction matrix's yaw column is its
    first order)."""
    x, y = intr.normalized_grid()
    du, dv = _turned(x, y, dt, yaw_rate)
    return np.stack([du * (intr.fx * dt), dv * (intr.fy * dt)], -1).astype(np.float32)


def ref_metric_inverse_depth(flow, intr, dt, v, yaw_rate, min_perp_speed=0.2, grid=None):
    """The flow_depth.py docstring's formula on full pixel planes, one expression per step."""
    x, y = grid if grid is not None else intr.normalized_grid()
    f = np.asarray(flow, np.float32)
    (vx, vy, vz) = (np.float32(c) for c in v[:3])
    du, dv = _turned(x, y, dt, yaw_rate)
    ru = f[..., 0] * np.float32(1 / (intr.fx * dt)) - du
    rv = f[..., 1] * np.float32(1 / (intr.fy * dt)) - dv
    g2 = (x * vx - vy) ** 2 + (y * vx - vz) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(g2 >= np.float32(min_perp_speed**2), np.sqrt((ru * ru + rv * rv) / g2), np.nan)


def ref_along(flow, intr, dt, v, yaw_rate, min_perp_speed=0.2):
    """The derotated flow projected on g = (x vx - vy, y vx - vz), over |g|^2, on full planes."""
    x, y = intr.normalized_grid()
    f = np.asarray(flow, np.float32)
    (vx, vy, vz) = (np.float32(c) for c in v[:3])
    du, dv = _turned(x, y, dt, yaw_rate)
    ru = f[..., 0] * np.float32(1 / (intr.fx * dt)) - du
    rv = f[..., 1] * np.float32(1 / (intr.fy * dt)) - dv
    gx, gy = x * vx - vy, y * vx - vz
    g2 = gx * gx + gy * gy
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(g2 >= np.float32(min_perp_speed**2), (ru * gx + rv * gy) / g2, np.nan)


def ref_radial_terms(intr, R, inv, mask, weights):
    """quadratic_terms of the full L(Z) and F* = R M, summed in float64. Not float32: CEM ranks
    samples along the nearly flat vz and vy-yaw directions on loss differences so small that the
    rounding of float32 sums over all pixels (~1e-7 of A and b) moved commands by up to 8e-3."""
    L = interaction_matrix(intr, inv, DT).astype(np.float64)
    F = R.astype(np.float64) * np.asarray(mask, np.float64)[..., None]
    w = np.ones(mask.shape) if weights is None else np.asarray(weights, np.float64)
    A = np.einsum("hw,hwki,hwkj->ij", w, L, L)
    return A, np.einsum("hw,hwki,hwk->i", w, L, F), float((w[..., None] * F * F).sum())


def random_frame(rng, intr):
    x, y = intr.normalized_grid()
    cx, cy, sx, sy = rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4), rng.uniform(0.3, 0.9), rng.uniform(0.3, 0.9)
    r = np.hypot((x - cx) / sx, (y - cy) / sy)  # a soft elliptic blob anywhere in the view
    t = (1 - r) / rng.uniform(0.02, 0.2)
    # a sigmoid of + - * / sqrt, rounded alike on every CPU (np.tanh is not): the same frames everywhere
    mask = (0.5 + 0.5 * t / np.sqrt(1 + t * t)).astype(np.float32)
    inv = np.where(mask > 0.5, 1 / rng.uniform(6, 40), 1 / rng.uniform(40, 150)).astype(np.float32)
    v = np.array([rng.uniform(0, 2), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)]) * (rng.uniform() > 0.15)
    yaw_rate = rng.uniform(-0.4, 0.4)
    flow = interaction_matrix(intr, inv, DT) @ np.array([*v, yaw_rate])
    flow = (flow + rng.normal(0, rng.uniform(0, 0.5), flow.shape)).astype(np.float32)
    flow[:3, :5] = np.nan  # failed matches
    return mask, flow, v, yaw_rate


@pytest.mark.parametrize("intr", [INTR, Intrinsics.from_hfov(161, 121, 70.0)], ids=["320x240", "161x121"])
def test_flow_depth_fast_paths_equal_references(intr):
    from services.control.flow_depth import FlowDepth
    rng = np.random.default_rng(11)
    fd = FlowDepth(intr, DT)
    bent = tuple(g + 1e-3 * np.eye(*g.shape, dtype=np.float32) for g in intr.normalized_grid())
    full = FlowDepth(intr, DT, grid=bent)
    assert full.xr.shape == (intr.h, intr.w)  # not a pinhole grid: the full-plane fallback
    for _ in range(6):
        mask, flow, v, yaw_rate = random_frame(rng, intr)
        ref = ref_metric_inverse_depth(flow, intr, DT, v, yaw_rate)
        np.testing.assert_array_equal(fd.metric(flow, v, yaw_rate), ref)
        np.testing.assert_array_equal(metric_inverse_depth(flow, intr, DT, v, yaw_rate), ref)
        np.testing.assert_allclose(fd.along(flow, v, yaw_rate), ref_along(flow, intr, DT, v, yaw_rate),
                                   rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(full.metric(flow, v, yaw_rate),
                                  ref_metric_inverse_depth(flow, intr, DT, v, yaw_rate, grid=bent))
    with pytest.raises(ValueError):  # its row-moment sums need a pinhole grid
        InteractionQuadratic(intr, DT, grid=bent)


@pytest.mark.parametrize("loss_over", ["all", "mask", "balanced"])
def test_radial_terms_equal_the_full_quadratic_form(loss_over):
    rng = np.random.default_rng(12)
    p = Policy(INTR, DT, policy(loss_over=loss_over))
    for _ in range(3):
        mask = random_frame(rng, INTR)[0]
        inv = rng.uniform(*INV_DEPTH_RANGE, mask.shape).astype(np.float32)
        w = p.law._loss_weights(mask)
        (A, b, c), (A0, b0, c0) = p.law.quad.radial_terms(inv, mask, w), ref_radial_terms(INTR, p.R, inv, mask, w)
        # float64 sums: what is left (~3e-9) is the reference's L, float32 as interaction_matrix makes it;
        # a float32 sum over the image is ~1e-7 off and fails
        np.testing.assert_allclose(A, A0, rtol=0, atol=1e-8 * np.abs(A0).max())
        np.testing.assert_allclose(b, b0, rtol=0, atol=1e-8 * np.abs(b0).max())
        assert c == pytest.approx(c0, rel=1e-12)


class _RefDepth:
    def __init__(self, intr):
        self.intr = intr

    def metric(self, flow, v, yaw_rate, out=None):
        return ref_metric_inverse_depth(flow, self.intr, DT, v, yaw_rate)

    def along(self, flow, v, yaw_rate):
        return ref_along(flow, self.intr, DT, v, yaw_rate)


class _RefQuad:
    def __init__(self, intr, R):
        self.intr, self.R = intr, R

    def radial_terms(self, inv, mask, weights):
        return ref_radial_terms(self.intr, self.R, np.broadcast_to(inv, mask.shape), mask, weights)


@pytest.mark.parametrize("intr", [INTR, SMALL], ids=["320x240", "160x120"])
def test_policy_commands_equal_a_straightforward_reference(intr):
    """Policy.step on varied frames against the same policy with its per-frame kernels (flow depth,
    BoC distance, quadratic terms) swapped for the plain formulas above: modes, distances and
    commands must agree, across warm-started sequences and every loss."""
    rng, seen = np.random.default_rng(13), []
    for keys in ({}, {"loss_over": "mask"}, {"loss_over": "balanced", "lam": 10.0}):
        cfg = policy(**keys)
        fast, ref = Policy(intr, DT, cfg), Policy(intr, DT, cfg)
        ref.depth, ref.law.quad = _RefDepth(intr), _RefQuad(intr, ref.R)
        for k in range(8):
            mask, flow, v, yaw_rate = random_frame(rng, intr)
            yaw = rng.uniform(-3, 3)
            o = obs(mask, flow=None if k == 3 else flow, yaw_enu=yaw, track_id=None,
                    boc_distance_m=rng.uniform(6, 40) if k % 3 == 2 else None,
                    velocity_enu=body_frd_to_enu(*v, yaw) if k != 5 else None, last_command=np.array([*v, yaw_rate]),
                    flow_yaw_rate=yaw_rate if k % 2 else None, goal_enu=np.array([150.0, 20.0, 30.0]))
            d, d0 = fast.step(o), ref.step(o)
            assert d.mode == d0.mode
            assert d.diagnostics.get("boc_distance_flow") == d0.diagnostics.get("boc_distance_flow")
            # Not ==: the kernels sum in another order and multiply in float64 where the formulas' L is
            # float32, so A and b differ by ~3e-9; 1e-4 m/s is room for that rounding (on these frames the
            # commands agree exactly), not for a swap of two CEM samples, which moves a command by ~1e-3:
            # float32 sums (~1e-7) did swap them, and that is what this catches. The frames and the policy
            # round alike on every CPU (test_control_numerics.py) and the formulas use no BLAS, so the
            # verdict does not depend on the machine.
            np.testing.assert_allclose(d.command, d0.command, rtol=0, atol=1e-4)
            seen.append((d.mode, d.diagnostics.get("boc_distance_flow") is not None))
    assert seen.count(("avoid", True)) >= 10 and ("avoid", False) in seen  # both distance cases were flown

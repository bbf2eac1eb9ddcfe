"""Inverse depth from the observed optical flow (the paper's "2-view flow depth").

Flow between frames t-1 and t stands in for depth when building L(Z). Our mapping:

1. Derotate: yaw flow does not depend on depth and is large (0.5 rad/s is ~8 px/frame
   at 320 px / 90 deg, translation ~1 px/frame), so it is subtracted first using the
   yaw rate that actually happened between the frames.
2. For a static point the remaining flow is (1/Z) * g with
   g = (fx dt (x vx - vy), fy dt (y vx - vz)) for body velocity (vx, vy, vz); so
   1/Z = |flow_t| / |g|. For pure forward motion |g| = fx dt v r, i.e. the classic
   1/Z = |f| / (fx dt v r). This normalises by the current speed, so the result is in
   m^-1 and has the same meaning at 0.5 and 2 m/s.
3. Where that division is ill-posed -- near the focus of expansion (g -> 0) or when
   hovering (speed -> 0) -- the flow says nothing about depth and would give 1/Z ~ 0,
   which would hide translation from the CEM loss. Those pixels get a prior instead
   (default 1/30 m^-1, or whatever the caller knows, e.g. 1/distance to the building).
4. Clip to [1/200, 1/2] m^-1: beyond 200 m nothing matters for a 10 Hz loop and the
   floor keeps the translational columns of L alive; closer than 2 m is a crash anyway
   and the cap stops flow noise on a near-FOE pixel from dominating A = sum L^T L.

The authors' code used 1/Z = 1/(100 |f| + 1), which is decreasing in |f|: more flow
(nearer) would mean *smaller* inverse depth, the opposite of the geometry, and it
carries no speed normalisation. We do not use it.
"""
from __future__ import annotations

import numpy as np

from common.camera import Intrinsics

INV_DEPTH_RANGE = (1.0 / 200.0, 1.0 / 2.0)  # m^-1
INV_DEPTH_PRIOR = 1.0 / 30.0  # m^-1, used where flow cannot tell depth
MIN_PERP_SPEED = 0.2  # m/s: least |(x vx - vy, y vx - vz)|, the velocity that moves a pixel


def metric_inverse_depth(flow_px, intr: Intrinsics, dt: float, velocity_body, yaw_rate: float,
                         min_perp_speed: float = MIN_PERP_SPEED, grid=None) -> np.ndarray:
    """(h, w) float32 1/Z in m^-1 from derotated flow and known body velocity (FRD).

    NaN where |(x vx - vy, y vx - vz)| < min_perp_speed (m/s): the translation is then too
    small at that pixel for the flow to carry depth (FOE, hover), or the flow is NaN.
    """
    x, y = grid if grid is not None else intr.normalized_grid()
    vx, vy, vz = (float(c) for c in np.asarray(velocity_body, dtype=np.float64)[:3])
    flow = np.asarray(flow_px, dtype=np.float32)
    # Work in normalised units (flow / (f dt)), where the yaw flow is -yaw (1 + x^2, x y):
    # derotating is then one add per component and fx != fy needs no special case.
    r = np.float32(yaw_rate)
    ru = flow[..., 0] * np.float32(1.0 / (intr.fx * dt)) + r * (1.0 + x * x)
    rv = flow[..., 1] * np.float32(1.0 / (intr.fy * dt)) + r * (x * y)
    gx = x * np.float32(vx) - np.float32(vy)
    gy = y * np.float32(vx) - np.float32(vz)
    g2 = gx * gx + gy * gy
    ok = g2 >= np.float32(min_perp_speed**2)
    out = np.full(x.shape, np.nan, dtype=np.float32)
    np.divide(ru * ru + rv * rv, g2, out=out, where=ok)
    return np.sqrt(out, out=out)


def inverse_depth_from_flow(flow_px, intr: Intrinsics, dt: float, speed: float, yaw_rate: float,
                            velocity_body=None, prior=INV_DEPTH_PRIOR, inv_range=INV_DEPTH_RANGE,
                            min_perp_speed: float = MIN_PERP_SPEED, grid=None) -> np.ndarray:
    """(h, w) float32 inverse depth for L(Z), always finite and inside inv_range.

    speed: current translational speed (m/s). velocity_body: optional FRD velocity whose
    direction is used (its magnitude is replaced by speed); default straight forward.
    prior: float or (h, w) array used where the flow is uninformative.
    """
    if velocity_body is None:
        v = np.array([speed, 0.0, 0.0])
    else:
        v = np.asarray(velocity_body, dtype=np.float64)[:3]
        n = np.linalg.norm(v)
        v = v * (speed / n) if n > 1e-9 else np.array([speed, 0.0, 0.0])
    inv = metric_inverse_depth(flow_px, intr, dt, v, yaw_rate, min_perp_speed, grid)
    bad = ~np.isfinite(inv)
    if bad.any():
        inv[bad] = np.broadcast_to(np.asarray(prior, dtype=np.float32), inv.shape)[bad]
    return np.clip(inv, inv_range[0], inv_range[1], out=inv)


def distance_from_flow(flow_px, mask, intr: Intrinsics, dt: float, velocity_body, yaw_rate: float,
                       quantile: float = 0.75, min_pixels: int = 50, grid=None) -> float | None:
    """Distance (m) to the masked building from flow, for masks that carry none (the learned one).

    The `quantile` of the masked pixels' inverse depth: the nearer part of the building is what
    the vehicle would hit, and a high quantile is still robust to a few noisy pixels. None when
    fewer than min_pixels masked pixels have informative flow (FOE, hover, empty mask).
    """
    inv = metric_inverse_depth(flow_px, intr, dt, velocity_body, yaw_rate, grid=grid)
    vals = inv[(np.asarray(mask) >= 0.5) & np.isfinite(inv)]
    if vals.size < min_pixels:
        return None
    q = float(np.quantile(vals, quantile))
    return 1.0 / min(max(q, INV_DEPTH_RANGE[0]), INV_DEPTH_RANGE[1])

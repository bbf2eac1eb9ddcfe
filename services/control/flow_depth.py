"""Inverse depth from the observed optical flow (the paper's "2-view flow depth").

Flow between frames t-1 and t stands in for depth when building L(Z). Our mapping:

1. Derotate: yaw flow does not depend on depth and is large (0.5 rad/s is ~8 px/frame
   at 320 px / 90 deg, translation ~1 px/frame), so it is subtracted first using the
   yaw rate that actually happened between the frames, exactly: the small-angle flow
   f a (1 + x^2) is 1 px off at the image edge for a turn of 3.4 deg between two 10 Hz
   frames, as much as the parallax of a wall 16 m off at 1 m/s there.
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

import math

import numpy as np

from common.camera import Intrinsics
from services.control.interaction import grid_axes

INV_DEPTH_RANGE = (1.0 / 200.0, 1.0 / 2.0)  # m^-1
INV_DEPTH_PRIOR = 1.0 / 30.0  # m^-1, used where flow cannot tell depth
MIN_PERP_SPEED = 0.2  # m/s: least |(x vx - vy, y vx - vz)|, the velocity that moves a pixel
MAX_TURN_RAD = 0.5  # a turn between frames is taken as at most this (the view's edge stays ahead)


class FlowDepth:
    """metric_inverse_depth for one camera: the pixel grid's share built once, scratch reused.

    On a pinhole grid |g|^2 = (x vx - vy)^2 + (y vx - vz)^2 is a column term plus a row term,
    and the yaw flow's u part depends on the column alone, so neither needs a full-image pass
    to build. Holds scratch buffers: one instance per caller, not shared between threads.
    """

    def __init__(self, intr: Intrinsics, dt: float, grid=None):
        x, y = grid if grid is not None else intr.normalized_grid()
        try:
            self.xr, self.yc = grid_axes(x, y)
        except ValueError:  # any other grid: the same arithmetic on full planes
            self.xr, self.yc = x, y
        self.shape = x.shape
        self.dt = float(dt)
        self.su, self.sv = np.float32(1.0 / (intr.fx * dt)), np.float32(1.0 / (intr.fy * dt))
        self.f_px = 0.5 * (intr.fx + intr.fy)
        self._ru, self._rv, self._g2 = (np.empty(self.shape, np.float32) for _ in range(3))
        self._bad = np.empty(self.shape, bool)

    def _derotated(self, flow_px, yaw_rate: float) -> tuple[np.ndarray, np.ndarray]:
        """The flow without the yaw's, in normalised units (flow / (f dt)): derotating is then one add
        per component and fx != fy needs no special case. Into scratch buffers (g2's is borrowed).
        A turn right by a moves the ray (x, y, 1) to ((x cos a - sin a) / q, y / q), q = x sin a + cos a;
        both shifts depend on the column alone (y's as a factor), so they cost a row, not an image."""
        flow = np.asarray(flow_px, dtype=np.float32)
        ru, rv = self._ru, self._rv
        a = float(np.clip(yaw_rate * self.dt, -MAX_TURN_RAD, MAX_TURN_RAD))
        q = self.xr * math.sin(a) + math.cos(a)
        du = ((self.xr * math.cos(a) - math.sin(a)) / q - self.xr) / self.dt
        np.multiply(flow[..., 0], self.su, out=ru)
        ru -= du.astype(np.float32)
        np.multiply(flow[..., 1], self.sv, out=rv)
        rv -= np.multiply(self.yc, ((1.0 / q - 1.0) / self.dt).astype(np.float32), out=self._g2)
        return ru, rv

    def _motion(self, velocity_body, min_perp_speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """g = (x vx - vy, y vx - vz) as its two broadcastable parts, and |g|^2, NaN where below
        min_perp_speed^2 (the NaN flows through: no division by ~0)."""
        vx, vy, vz = (np.float32(c) for c in np.asarray(velocity_body, dtype=np.float64)[:3])
        gx, gy = self.xr * vx - vy, self.yc * vx - vz
        g2 = np.add(gx * gx, gy * gy, out=self._g2)
        np.less(g2, np.float32(min_perp_speed**2), out=self._bad)
        np.copyto(g2, np.float32(np.nan), where=self._bad)
        return gx, gy, g2

    def metric(self, flow_px, velocity_body, yaw_rate: float, min_perp_speed: float = MIN_PERP_SPEED,
               out: np.ndarray | None = None) -> np.ndarray:
        """metric_inverse_depth into out (a new array if None)."""
        ru, rv = self._derotated(flow_px, yaw_rate)
        ru *= ru
        rv *= rv
        ru += rv
        g2 = self._motion(velocity_body, min_perp_speed)[2]
        out = np.divide(ru, g2, out=out)
        return np.sqrt(out, out=out)

    def parallax(self, velocity_body, flow_dt_s: float) -> np.ndarray:
        """(h, w) px of flow per m^-1 of inverse depth that a flow over flow_dt_s s shows at each pixel
        (f dt |g|): a flow error of e px is e / parallax m^-1 of inverse depth."""
        g2 = self._motion(velocity_body, 0.0)[2]
        return np.sqrt(g2) * np.float32(self.f_px * flow_dt_s)

    def along(self, flow_px, velocity_body, yaw_rate: float, min_perp_speed: float = MIN_PERP_SPEED) -> np.ndarray:
        """Signed inverse depth (m^-1): the derotated flow's component along the translation's
        direction g, over |g|. metric() takes the flow's magnitude, which noise only ever makes
        larger, so a distant building, whose flow is a fraction of a pixel, reads too near; the
        projection's noise is zero-mean (it can go negative) and a median over the mask averages it
        away. NaN where |g| < min_perp_speed. A new array; the scratch buffers are reused."""
        ru, rv = self._derotated(flow_px, yaw_rate)
        gx, gy, g2 = self._motion(velocity_body, min_perp_speed)
        ru *= gx
        rv *= gy
        ru += rv
        return np.divide(ru, g2)


def metric_inverse_depth(flow_px, intr: Intrinsics, dt: float, velocity_body, yaw_rate: float,
                         min_perp_speed: float = MIN_PERP_SPEED, grid=None) -> np.ndarray:
    """(h, w) float32 1/Z in m^-1 from derotated flow and known body velocity (FRD).

    NaN where |(x vx - vy, y vx - vz)| < min_perp_speed (m/s): the translation is then too
    small at that pixel for the flow to carry depth (FOE, hover), or the flow is NaN.
    """
    return FlowDepth(intr, dt, grid).metric(flow_px, velocity_body, yaw_rate, min_perp_speed)


def with_prior(inv, prior=INV_DEPTH_PRIOR, inv_range=INV_DEPTH_RANGE, out=None) -> np.ndarray:
    """inv with its non-finite pixels set to prior (float or (h, w)), clipped to inv_range."""
    lo, hi = inv_range
    bad = ~np.isfinite(inv)
    out = np.clip(inv, lo, hi, out=out)  # NaN stays NaN until the prior replaces it
    np.copyto(out, np.clip(np.asarray(prior, dtype=np.float32), lo, hi), where=bad)
    return out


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
        n = math.hypot(*v)  # not np.linalg.norm: a BLAS dot, rounded as the CPU's kernel rounds
        v = v * (speed / n) if n > 1e-9 else np.array([speed, 0.0, 0.0])
    inv = metric_inverse_depth(flow_px, intr, dt, v, yaw_rate, min_perp_speed, grid)
    return with_prior(inv, prior, inv_range, out=inv)

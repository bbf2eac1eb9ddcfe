"""Baseline avoidance laws of the paper: (naive) flow balancing and radial flow balancing.

Both are the same steering law on a flow field F (px/frame, OpenCV order: [..., 0] = u
horizontal, [..., 1] = v vertical):

    wL = sum over the left image half  of |u| + |v|
    wR = sum over the right image half of |u| + |v|
    yaw_rate = clip(k (wL - wR) / (wL + wR), -max_rate, max_rate)

Sign convention: yaw_rate is body FRD, positive = turning right (clockwise seen from
above), as everywhere in the control service. More flow on the left means nearer things
on the left, so wL > wR gives a positive rate (turn right, away from them).

- flow_balance: F is the OBSERVED optical flow, derotated first (see `derotate`).
- radial_flow_balance: F is the masked radial flow F* = R * M (the desired flow, not the
  observed one): the Building of Concern's half dominates, so the vehicle turns away
  from the mask (mask on the right -> wR > wL -> negative, turn left).

The halves are symmetric: left = columns [0, w//2), right = [(w+1)//2, w); with an odd
width the centre column belongs to neither, so a mirrored field gives exactly the
mirrored rate. When wL + wR is (numerically) zero, or not finite, the law returns 0.

Authors' values (shared/notes/method-facts.md): k = 5 at 0.75 m/s (flow balancing) and
k = 7.5 at 1.5 m/s (radial flow balancing). The ratio is in [-1, 1], so an unclipped
k = 5 asks for up to 5 rad/s: the rate is saturated at the policy's max yaw rate.
"""
from __future__ import annotations

import math

import numpy as np

from common.camera import Intrinsics
from services.control.interaction import yaw_flow

# below this mean |u|+|v| per pixel (px/frame) the ratio is noise: no steering
MIN_MEAN_FLOW = 1e-6


def half_slices(w: int) -> tuple[slice, slice]:
    """Column slices of the left and right image halves (centre column excluded if w is odd)."""
    if w < 2:
        raise ValueError(f"need an image at least 2 px wide, got {w}")
    return slice(0, w // 2), slice((w + 1) // 2, w)


def half_magnitudes(flow_px: np.ndarray, left: slice | None = None, right: slice | None = None) -> tuple[float, float]:
    """(wL, wR): summed |u| + |v| of the left / right image halves of an (h, w, 2) flow.

    Non-finite flow vectors (NaN from a failed match) count as zero flow.
    """
    f = np.asarray(flow_px)
    if f.ndim != 3 or f.shape[2] != 2:
        raise ValueError(f"flow must be (h, w, 2), got {f.shape}")
    if left is None or right is None:
        left, right = half_slices(f.shape[1])
    mag = np.abs(f).sum(axis=2, dtype=np.float64)  # (h, w) |u| + |v|
    return float(np.nansum(mag[:, left])), float(np.nansum(mag[:, right]))


def balance_law(w_left: float, w_right: float, gain: float, max_rate: float, eps: float = 0.0) -> float:
    """k (wL - wR) / (wL + wR), clipped to +-max_rate; 0 if wL + wR <= eps or not finite."""
    total = w_left + w_right
    if not math.isfinite(total) or total <= eps:
        return 0.0
    rate = gain * (w_left - w_right) / total
    return float(min(max(rate, -max_rate), max_rate))


def balance_yaw_rate(flow_px: np.ndarray, gain: float, max_rate: float) -> float:
    """Flow-balancing yaw rate (FRD, + = right) of an (h, w, 2) px/frame flow field."""
    w_left, w_right = half_magnitudes(flow_px)
    n = flow_px.shape[0] * 2 * (flow_px.shape[1] // 2)
    return balance_law(w_left, w_right, gain, max_rate, eps=MIN_MEAN_FLOW * n)


def derotate(flow_px: np.ndarray, intr: Intrinsics, dt: float, yaw_rate: float, grid=None) -> np.ndarray:
    """Observed flow minus the known flow of yaw alone (depth-free, `interaction.yaw_flow`).

    Needed for flow balancing in closed loop: a right turn (yaw_rate > 0) adds leftward
    flow (u < 0) everywhere, which adds to the expansion on the left half and cancels it
    on the right, so wL grows and the law turns further right -- it would feed back on
    its own rotation (0.5 rad/s is ~8 px/frame against ~1 px/frame of translation).
    """
    return np.asarray(flow_px, dtype=np.float32) - yaw_flow(intr, dt, yaw_rate, grid=grid)


def radial_balance_yaw_rate(mask: np.ndarray, R: np.ndarray, gain: float, max_rate: float) -> float:
    """Radial-flow-balancing yaw rate: `balance_yaw_rate` on F* = R * M (desired, not observed, flow)."""
    m = np.asarray(mask, dtype=np.float32)
    if m.shape != R.shape[:2]:
        raise ValueError(f"mask {m.shape} does not match radial flow {R.shape[:2]}")
    return balance_yaw_rate(R * m[..., None], gain, max_rate)


class FlowBalancer:
    """Per-camera precomputation of both laws for the policy's per-frame path.

    Same results as `balance_yaw_rate(derotate(...))` and `radial_balance_yaw_rate` (tested),
    without rebuilding the grid, the yaw flow or |R| every frame.
    """

    def __init__(self, intr: Intrinsics, dt: float, R: np.ndarray, grid=None):
        self.intr, self.dt = intr, float(dt)
        self.shape = (intr.h, intr.w)
        self.left, self.right = half_slices(intr.w)
        self.eps = MIN_MEAN_FLOW * intr.h * 2 * (intr.w // 2)
        self.yaw1 = yaw_flow(intr, self.dt, 1.0, grid=grid)  # linear in the rate: scale per frame
        if R.shape != self.shape + (2,):
            raise ValueError(f"radial flow {R.shape} does not match camera {self.shape}")
        absR = np.abs(R).sum(axis=2, dtype=np.float64)  # |Ru| + |Rv|; |R M| = |R| M for M >= 0
        self.absR_left, self.absR_right = absR[:, self.left], absR[:, self.right]

    def observed(self, flow_px: np.ndarray, yaw_rate_seen: float, gain: float, max_rate: float):
        """(yaw_rate, wL, wR) of flow balancing on the observed flow, derotated by yaw_rate_seen."""
        f = np.asarray(flow_px, dtype=np.float32)
        if f.shape != self.shape + (2,):
            raise ValueError(f"flow {f.shape} != camera {self.shape + (2,)}")
        if yaw_rate_seen:
            f = f - np.float32(yaw_rate_seen) * self.yaw1
        w_left, w_right = half_magnitudes(f, self.left, self.right)
        return balance_law(w_left, w_right, gain, max_rate, self.eps), w_left, w_right

    def radial(self, mask: np.ndarray, gain: float, max_rate: float):
        """(yaw_rate, wL, wR) of radial flow balancing on F* = R * M (mask assumed >= 0, as the BoC mask is)."""
        m = np.asarray(mask, dtype=np.float32)
        if m.shape != self.shape:
            raise ValueError(f"mask {m.shape} != camera {self.shape}")
        # float64 and np.sum, not a BLAS dot, whose rounding depends on the kernel picked for the CPU
        w_left = float((self.absR_left * m[:, self.left]).sum())
        w_right = float((self.absR_right * m[:, self.right]).sum())
        return balance_law(w_left, w_right, gain, max_rate, self.eps), w_left, w_right


def depth_reactive(depth_m: np.ndarray, max_range: float, near_stop: float, max_speed: float, gain: float,
                   max_rate: float, tie_sign: float) -> tuple[bool, float, float]:
    """Reactive avoidance on a short-range depth sensor (the paper's stereo-planner stand-in).

    depth_m: (h, w) metres, `max_range` where the sensor saw nothing. Obstacle = anything nearer
    than max_range in the central horizontal band (the vehicle's own height; the ground is below
    it). Turn toward the freer side by the closeness c = 1 - d / max_range of each half (positive
    yaw rate = turn right, away from a closer left), slow with the nearest return and stop
    forward motion inside near_stop. A symmetric wall breaks the tie toward tie_sign (the goal).
    Returns (obstacle seen, forward speed, yaw rate).
    """
    h, w = depth_m.shape
    band = np.nan_to_num(depth_m[h // 3: 2 * h // 3], nan=max_range).astype(np.float64)
    close = np.clip(1.0 - band / max_range, 0.0, 1.0)
    if not (close > 0).any():
        return False, max_speed, 0.0
    left, right = half_slices(w)
    cl, cr = float(close[:, left].sum()), float(close[:, right].sum())
    ratio = (cl - cr) / (cl + cr)
    if abs(ratio) < 0.05:
        ratio = math.copysign(1.0, tie_sign)
    yaw_rate = float(np.clip(gain * ratio, -max_rate, max_rate))
    nearest = float(band.min())
    vx = max_speed * float(np.clip((nearest - near_stop) / (max_range - near_stop), 0.0, 1.0))
    return True, vx, yaw_rate

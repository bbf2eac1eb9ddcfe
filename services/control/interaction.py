"""Interaction matrix for the 4-DoF body command, in pixels per frame.

Classic IBVS (paper eq. L(Z)) for a static point and camera twist (v, omega), camera
frame x right, y down, z forward, normalised coordinates (x, y):
    xdot = -vx_c/Z + x vz_c/Z + x y wx - (1 + x^2) wy + y wz
    ydot = -vy_c/Z + y vz_c/Z + (1 + y^2) wx - x y wy - x wz
The body command [vx, vy, vz, yaw_rate] (FRD) maps to camera translation
(vx_c, vy_c, vz_c) = (vy, vz, vx) and omega = (0, yaw_rate, 0): a positive (rightward)
yaw rate is a positive rotation about the camera's downward y axis. Keeping only those
columns gives, per pixel,
    xdot = [ x/Z, -1/Z,    0, -(1 + x^2)] . v
    ydot = [ y/Z,    0, -1/Z,       -x y] . v
Scale: multiply the u row by fx*dt and the v row by fy*dt, so L v is the flow in pixels
per frame (first order in dt) -- the units of observed flow and of the radial flow F*.
Without this scale L v would be ~1e-2 of F* and the loss would only see F*.
"""
from __future__ import annotations

import numpy as np

from common.camera import Intrinsics


def interaction_matrix(intr: Intrinsics, inv_depth, dt: float, grid=None) -> np.ndarray:
    """(h, w, 2, 4) float32; L[i, j] @ [vx, vy, vz, yaw_rate] = (du, dv) px per frame.

    inv_depth: 1/Z in m^-1, (h, w) or broadcastable. grid: optional precomputed
    intr.normalized_grid() to skip rebuilding it every frame.
    """
    x, y = grid if grid is not None else intr.normalized_grid()
    iz = np.broadcast_to(np.asarray(inv_depth, dtype=np.float32), x.shape)
    ku, kv = np.float32(intr.fx * dt), np.float32(intr.fy * dt)
    L = np.zeros(x.shape + (2, 4), dtype=np.float32)
    L[..., 0, 0] = ku * x * iz
    L[..., 0, 1] = -ku * iz
    L[..., 0, 3] = -ku * (1.0 + x * x)
    L[..., 1, 0] = kv * y * iz
    L[..., 1, 2] = -kv * iz
    L[..., 1, 3] = -kv * x * y
    return L


def yaw_flow(intr: Intrinsics, dt: float, yaw_rate: float, grid=None) -> np.ndarray:
    """(h, w, 2) px/frame flow caused by yaw alone; depth-free, hence known exactly."""
    x, y = grid if grid is not None else intr.normalized_grid()
    out = np.empty(x.shape + (2,), dtype=np.float32)
    out[..., 0] = (-intr.fx * dt * yaw_rate) * (1.0 + x * x)
    out[..., 1] = (-intr.fy * dt * yaw_rate) * (x * y)
    return out

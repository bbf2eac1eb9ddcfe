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


class InteractionQuadratic:
    """quadratic_terms(interaction_matrix(intr, inv_depth, dt), F*, w) without building L.

    L has two structural zeros and a depth-free yaw column, so every entry of
    A = sum w L^T L and b = sum w L^T F* is a weighted pixel sum of (1/Z)^k times a fixed
    function of (x, y), k = 0, 1, 2. Precomputing those functions turns the per-frame
    work into a handful of dot products (~0.5 ms at 320x240 instead of ~3 ms for building
    the 2.4 MB L and multiplying it). Same result as the generic path (tested).
    """

    def __init__(self, intr: Intrinsics, dt: float, grid=None):
        x, y = grid if grid is not None else intr.normalized_grid()
        ku, kv = intr.fx * dt, intr.fy * dt
        self.ku, self.kv = ku, kv
        self.shape = x.shape
        f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32).reshape(-1)  # noqa: E731
        self.x, self.y = f32(x), f32(y)
        self.ru, self.rv = f32(-ku * (1.0 + x * x)), f32(-kv * x * y)  # yaw column
        # columns multiplying sum w/Z^2, sum w/Z, sum w
        self.g2 = np.stack([f32(ku * ku * x * x + kv * kv * y * y), self.x, self.y, np.ones_like(self.x)], axis=1)
        self.g1 = np.stack([f32(ku * x) * self.ru + f32(kv * y) * self.rv, self.ru, self.rv], axis=1)
        self.g0 = self.ru * self.ru + self.rv * self.rv
        self.g0_sum = float(self.g0.sum(dtype=np.float64))

    def terms(self, inv_depth, F_star, weights=None) -> tuple[np.ndarray, np.ndarray, float]:
        """F_star: (h, w, 2) array or a (fu, fv) pair of (h, w) arrays; weights as in quadratic_terms."""
        ku, kv = self.ku, self.kv
        a = np.broadcast_to(np.asarray(inv_depth, dtype=np.float32), self.shape).reshape(-1)
        if isinstance(F_star, tuple):
            fu, fv = (np.asarray(f, dtype=np.float32).reshape(-1) for f in F_star)
        else:
            fu, fv = (np.ascontiguousarray(F_star[..., k], dtype=np.float32).reshape(-1) for k in (0, 1))
        if weights is None:
            wa, qu, qv, s0 = a, fu, fv, self.g0_sum
        else:
            w = np.asarray(weights, dtype=np.float32).reshape(-1)
            wa, qu, qv = w * a, w * fu, w * fv
            s0 = float(w @ self.g0)
        s2 = (wa * a) @ self.g2  # [sum w a^2 (ku^2 x^2 + kv^2 y^2), .. x, .. y, sum w a^2]
        s1 = wa @ self.g1
        A = np.empty((4, 4))
        A[0, 0] = s2[0]
        A[0, 1] = A[1, 0] = -ku * ku * s2[1]
        A[0, 2] = A[2, 0] = -kv * kv * s2[2]
        A[0, 3] = A[3, 0] = s1[0]
        A[1, 1], A[2, 2] = ku * ku * s2[3], kv * kv * s2[3]
        A[1, 2] = A[2, 1] = 0.0
        A[1, 3] = A[3, 1] = -ku * s1[1]
        A[2, 3] = A[3, 2] = -kv * s1[2]
        A[3, 3] = s0
        pu, pv = wa * fu, wa * fv
        b = np.array([ku * float(pu @ self.x) + kv * float(pv @ self.y), -ku * float(pu.sum()),
                      -kv * float(pv.sum()), float(qu @ self.ru) + float(qv @ self.rv)])
        return A, b, float(qu @ fu) + float(qv @ fv)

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


def grid_axes(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x of each column (w,), y of each row (h, 1)) of a pinhole grid; ValueError for any other grid."""
    xr, yc = x[0], y[:, :1]
    if not (np.array_equal(x, np.broadcast_to(xr, x.shape)) and np.array_equal(y, np.broadcast_to(yc, y.shape))):
        raise ValueError("grid is not separable: x must vary along rows only and y along columns only")
    return xr, yc


class InteractionQuadratic:
    """quadratic_terms(interaction_matrix(intr, inv_depth, dt), F*, w) without building L.

    L has two structural zeros and a depth-free yaw column, so every entry of A = sum w L^T L
    is a weighted pixel sum of (1/Z)^k times a polynomial in x and y, k = 0, 1, 2. On a pinhole
    grid x depends on the column and y on the row alone, so those sums are the image's column
    sums against powers of x and its row sums against powers of y. With the radial flow R given,
    F* = R M needs no forming either: b and c are the mask against products of R and the grid,
    built once. Same result as the generic path (tested).

    Every sum is float64 and np.sum's, never BLAS's (@, dot). CEM ranks samples along the nearly
    flat vz and vy-yaw directions on loss differences so small that float32 sums (~1e-7 of A and
    c) moved commands by up to 8e-3 m/s, and a BLAS dot groups its terms as the kernel it picked
    for the CPU does: OpenBLAS's Haswell and SkylakeX kernels gave commands up to 8e-3 m/s apart.
    np.sum over an array numpy allocated (every sum here: scratch planes, products) adds in an
    order set by its shape alone, whatever the SIMD width, so the same frame gives the same A, b, c
    to the last bit on every machine (tests/unit/control/test_control_numerics.py).
    Holds scratch buffers: one instance per caller, not shared between threads.
    """

    def __init__(self, intr: Intrinsics, dt: float, grid=None, R=None):
        x, y = grid if grid is not None else intr.normalized_grid()
        xr, yc = grid_axes(x, y)
        ku, kv = intr.fx * dt, intr.fy * dt
        self.ku, self.kv = ku, kv
        self.shape = x.shape
        x, y = xr.astype(np.float64), yc[:, 0].astype(np.float64)  # of each column (w,), of each row (h,)
        self.x, self.y, self.y2 = x, y, y * y
        self.xpow = {k: x**k for k in (1, 2)} | {"1+x2": 1 + x * x, "x+x3": x + x**3, "(1+x2)^2": (1 + x * x) ** 2}
        self._buf = np.empty((6,) + self.shape)  # float64 scratch planes
        self.g0_sum = self._yaw_sq(np.ones(self.shape))
        self.R = None
        if R is not None:
            if R.shape != self.shape + (2,):
                raise ValueError(f"radial flow {R.shape} does not match camera {self.shape}")
            self.Ru, self.Rv = (np.asarray(R[..., k], dtype=np.float64) for k in (0, 1))
            ru, rv = -ku * (1.0 + x * x), -kv * x * y[:, None]  # the yaw column
            self.R_yaw = self.Ru * ru + self.Rv * rv  # b[3] = this . (w M)
            self.R_sq = self.Ru * self.Ru + self.Rv * self.Rv  # c = this . (w M^2)
            self.R = R

    def _dot(self, a: np.ndarray, b: np.ndarray) -> float:
        """sum a * b over the image, the product in a scratch plane."""
        return float(np.multiply(a, b, out=self._buf[5]).sum())

    def _yaw_sq(self, w: np.ndarray) -> float:
        """sum w |yaw column|^2 = sum w (ku^2 (1 + x^2)^2 + kv^2 x^2 y^2)."""
        rows = np.multiply(w, self.xpow[2], out=self._buf[5]).sum(axis=1)  # rows of w x^2
        return float(self.ku**2 * (w.sum(axis=0) * self.xpow["(1+x2)^2"]).sum() + self.kv**2 * (rows * self.y2).sum())

    def _A(self, P: np.ndarray, Q: np.ndarray, s0: float) -> np.ndarray:
        """A from P = w/Z^2, Q = w/Z (h, w) float64 and s0 = sum w |yaw column|^2."""
        ku2, kv2 = self.ku * self.ku, self.kv * self.kv
        x, y, y2, xp = self.x, self.y, self.y2, self.xpow
        pc, pr, qc = P.sum(axis=0), P.sum(axis=1), Q.sum(axis=0)  # column sums (w,), row sums (h,)
        qx = np.multiply(Q, x, out=self._buf[5]).sum(axis=1)  # rows of Q x
        p0 = float(pc.sum())
        A = np.empty((4, 4))
        A[0, 0] = ku2 * (pc * xp[2]).sum() + kv2 * (pr * y2).sum()  # sum w a^2 (ku^2 x^2 + kv^2 y^2)
        A[0, 1] = A[1, 0] = -ku2 * (pc * x).sum()
        A[0, 2] = A[2, 0] = -kv2 * (pr * y).sum()
        A[0, 3] = A[3, 0] = -ku2 * (qc * xp["x+x3"]).sum() - kv2 * (qx * y2).sum()
        A[1, 1], A[2, 2] = ku2 * p0, kv2 * p0
        A[1, 2] = A[2, 1] = 0.0
        A[1, 3] = A[3, 1] = ku2 * (qc * xp["1+x2"]).sum()
        A[2, 3] = A[3, 2] = kv2 * (qx * y).sum()
        A[3, 3] = s0
        return A

    def _weighted(self, inv_depth, weights):
        """(w or None, Q = w a, P = w a^2, s0 = sum w |yaw column|^2), float64 in scratch planes 0-3."""
        a, w, Q, P = self._buf[:4]
        np.copyto(a, np.broadcast_to(np.asarray(inv_depth, dtype=np.float32), self.shape))
        if weights is None:
            w, Q, s0 = None, a, self.g0_sum
        else:
            np.copyto(w, np.asarray(weights, dtype=np.float32).reshape(self.shape))
            np.multiply(w, a, out=Q)
            s0 = self._yaw_sq(w)
        return w, Q, np.multiply(Q, a, out=P), s0

    def terms(self, inv_depth, F_star, weights=None) -> tuple[np.ndarray, np.ndarray, float]:
        """F_star: (h, w, 2) array or a (fu, fv) pair of (h, w) arrays; weights as in quadratic_terms."""
        ku, kv = self.ku, self.kv
        if isinstance(F_star, tuple):
            fu, fv = (np.asarray(f, dtype=np.float64).reshape(self.shape) for f in F_star)
        else:
            fu, fv = (np.asarray(F_star[..., k], dtype=np.float64) for k in (0, 1))
        w, Q, P, s0 = self._weighted(inv_depth, weights)
        A = self._A(P, Q, s0)
        qu, qv = (fu, fv) if w is None else (w * fu, w * fv)
        pu, pv = Q * fu, Q * fv
        x, y = self.x, self.y[:, None]
        b = np.array([ku * (pu * x).sum() + kv * (pv * y).sum(), -ku * pu.sum(), -kv * pv.sum(),
                      -ku * (qu * (1 + x * x)).sum() - kv * (qv * x * y).sum()])
        return A, b, float((qu * fu).sum() + (qv * fv).sum())

    def radial_terms(self, inv_depth, mask, weights=None) -> tuple[np.ndarray, np.ndarray, float]:
        """terms(inv_depth, R * mask[..., None], weights) for the R given at construction."""
        if self.R is None:
            raise ValueError("radial_terms needs the radial flow R at construction")
        w, Q, P, s0 = self._weighted(inv_depth, weights)
        A = self._A(P, Q, s0)
        m, tu, tv = self._buf[3], self._buf[4], self._buf[5]  # P is free once A is built
        np.copyto(m, np.asarray(mask, dtype=np.float32).reshape(self.shape))
        qm = np.multiply(Q, m, out=Q)  # w M / Z
        # b[:3] = sum (ku x Ru + kv y Rv, -ku Ru, -kv Rv) w M / Z: x is the column's, y the row's
        cu = np.multiply(self.Ru, qm, out=tu).sum(axis=0)
        rv = np.multiply(self.Rv, qm, out=tv).sum(axis=1)
        ku, kv = self.ku, self.kv
        b = np.array([ku * (cu * self.x).sum() + kv * (rv * self.y).sum(), -ku * cu.sum(), -kv * rv.sum(), 0.0])
        wm = m if w is None else np.multiply(w, m, out=w)
        b[3] = self._dot(self.R_yaw, wm)
        return A, b, self._dot(self.R_sq, np.multiply(wm, m, out=tu))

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
    grid x depends on the column and y on the row alone, so those sums are row moments
    (weights @ [1, x, x^2, ...], one small matrix product) summed against powers of y. With
    the radial flow R given, F* = R M needs no forming either: b and c are the mask against
    products of R and the grid, built once. Same result as the generic path (tested).

    b is summed in float64: its terms cancel (R is odd about the centre), and a float32 dot left
    it ~2e-7 off, enough to reorder CEM samples that differ only along the nearly flat vz and
    vy-yaw directions and so to move a command by ~1e-3. A's float32 row moments (w terms each,
    then float64 over rows) are ~1e-8 off, which has not been seen to matter.
    Holds scratch buffers: one instance per caller, not shared between threads.
    """

    def __init__(self, intr: Intrinsics, dt: float, grid=None, R=None):
        x, y = grid if grid is not None else intr.normalized_grid()
        xr, yc = grid_axes(x, y)
        ku, kv = intr.fx * dt, intr.fy * dt
        self.ku, self.kv = ku, kv
        self.shape = x.shape
        xr, yc = xr.astype(np.float64), yc[:, 0].astype(np.float64)
        self.xpow = np.stack([xr**k for k in range(4)] + [(1 + xr * xr) ** 2], 1).astype(np.float32)  # (w, 5)
        self.ypow = np.stack([yc**k for k in range(3)])  # (3, h)
        x, y = (a.reshape(-1) for a in np.broadcast_arrays(xr[None, :], yc[:, None]))
        self.x, self.y = x, y
        self.ru, self.rv = -ku * (1.0 + x * x), -kv * x * y  # yaw column
        self.g0_sum = float(self.ru @ self.ru + self.rv @ self.rv)
        self._buf = np.empty((2,) + self.shape, np.float32)
        self._buf64 = np.empty((2, x.size))
        self.R = None
        if R is not None:
            if R.shape != self.shape + (2,):
                raise ValueError(f"radial flow {R.shape} does not match camera {self.shape}")
            Ru, Rv = (np.asarray(R[..., k], dtype=np.float64).reshape(-1) for k in (0, 1))
            self.R_depth = (ku * x * Ru + kv * y * Rv, -ku * Ru, -kv * Rv)  # b[:3] = these @ (w M / Z)
            self.R_yaw = Ru * self.ru + Rv * self.rv  # b[3] = this @ (w M)
            self.R_sq = (Ru * Ru + Rv * Rv).astype(np.float32)  # c = this @ (w M^2): no cancellation
            self.R = R

    def _row_sums(self, a: np.ndarray) -> np.ndarray:
        """(5, h) row sums of a times 1, x, x^2, x^3, (1 + x^2)^2."""
        return (a.reshape(self.shape) @ self.xpow).T.astype(np.float64)

    def _yaw_sq(self, w: np.ndarray) -> float:
        """sum w |yaw column|^2 = sum w (ku^2 (1 + x^2)^2 + kv^2 x^2 y^2)."""
        r = self._row_sums(w)
        return float(self.ku * self.ku * r[4].sum() + self.kv * self.kv * (r[2] @ self.ypow[2]))

    def _A(self, P: np.ndarray, Q: np.ndarray, s0: float) -> np.ndarray:
        """A from P = w/Z^2, Q = w/Z (h, w) and s0 = sum w |yaw column|^2."""
        ku2, kv2 = self.ku * self.ku, self.kv * self.kv
        p, q = self._row_sums(P), self._row_sums(Q)
        _, y1, y2 = self.ypow
        p3 = p[0].sum()
        A = np.empty((4, 4))
        A[0, 0] = ku2 * p[2].sum() + kv2 * (p[0] @ y2)  # sum w a^2 (ku^2 x^2 + kv^2 y^2)
        A[0, 1] = A[1, 0] = -ku2 * p[1].sum()
        A[0, 2] = A[2, 0] = -kv2 * (p[0] @ y1)
        A[0, 3] = A[3, 0] = -ku2 * (q[1].sum() + q[3].sum()) - kv2 * (q[1] @ y2)
        A[1, 1], A[2, 2] = ku2 * p3, kv2 * p3
        A[1, 2] = A[2, 1] = 0.0
        A[1, 3] = A[3, 1] = ku2 * (q[0].sum() + q[2].sum())
        A[2, 3] = A[3, 2] = kv2 * (q[1] @ y1)
        A[3, 3] = s0
        return A

    def _weighted(self, inv_depth, weights):
        """(w or None, Q = w a, P = w a^2, s0 = sum w |yaw column|^2); P, and Q if weighted, are scratch."""
        a = np.broadcast_to(np.asarray(inv_depth, dtype=np.float32), self.shape)
        P, Q = self._buf
        if weights is None:
            w, Q, s0 = None, a, self.g0_sum
        else:
            w = np.asarray(weights, dtype=np.float32).reshape(self.shape)
            Q, s0 = np.multiply(w, a, out=Q), self._yaw_sq(w)
        return w, Q, np.multiply(Q, a, out=P), s0

    def terms(self, inv_depth, F_star, weights=None) -> tuple[np.ndarray, np.ndarray, float]:
        """F_star: (h, w, 2) array or a (fu, fv) pair of (h, w) arrays; weights as in quadratic_terms."""
        ku, kv = self.ku, self.kv
        if isinstance(F_star, tuple):
            fu, fv = (np.asarray(f, dtype=np.float64).reshape(-1) for f in F_star)
        else:
            fu, fv = (np.asarray(F_star[..., k], dtype=np.float64).reshape(-1) for k in (0, 1))
        w, Q, P, s0 = self._weighted(inv_depth, weights)
        A = self._A(P, Q, s0)
        qu, qv = (fu, fv) if w is None else (w.reshape(-1) * fu, w.reshape(-1) * fv)
        pu, pv = Q.reshape(-1) * fu, Q.reshape(-1) * fv
        b = np.array([ku * (pu @ self.x) + kv * (pv @ self.y), -ku * pu.sum(), -kv * pv.sum(),
                      qu @ self.ru + qv @ self.rv])
        return A, b, float(qu @ fu + qv @ fv)

    def radial_terms(self, inv_depth, mask, weights=None) -> tuple[np.ndarray, np.ndarray, float]:
        """terms(inv_depth, R * mask[..., None], weights) for the R given at construction."""
        if self.R is None:
            raise ValueError("radial_terms needs the radial flow R at construction")
        m = np.asarray(mask, dtype=np.float32).reshape(self.shape)
        w, Q, P, s0 = self._weighted(inv_depth, weights)
        A = self._A(P, Q, s0)
        # products in float32 (their rounding is per pixel and averages out), sums in float64;
        # separate dots: numpy's (3, N) @ (N,) is slower than three
        qm, wm = (a.reshape(self.shape) for a in self._buf64)
        np.multiply(Q, m, out=qm)
        np.copyto(wm, m if w is None else np.multiply(w, m, out=P))  # P is free once A is built
        qm, wm = qm.reshape(-1), wm.reshape(-1)
        b = np.array([r @ qm for r in self.R_depth] + [self.R_yaw @ wm])
        wm2 = np.multiply(m, m, out=P)
        if w is not None:
            wm2 *= w
        return A, b, float(wm2.reshape(-1) @ self.R_sq)

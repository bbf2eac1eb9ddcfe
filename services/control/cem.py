"""Cross-Entropy Method over the 4-DoF command, on a quadratic-form loss.

The flow loss ||T L v - F*||^2_W is quadratic in v, so the per-pixel work is done once
per frame (quadratic_terms: A = sum w L^T L, b = sum w L^T F*, c = sum w |F*|^2) and
every CEM sample then costs a 4x4 quadratic form instead of a pass over all pixels.

Its arithmetic is numpy's elementwise products and np.sum, whose order of additions is set by
the arrays' shapes, and a Cholesky of its own; never BLAS or LAPACK (@, linalg), whose kernels
are picked per CPU and round a 4-term dot differently (fused multiply-adds, another grouping).
A last-bit difference between two samples' losses can swap them, and that moved commands by up
to 1e-2 m/s. The elite are the samples sorted stably by loss (ties by index): argpartition's
order, and so the elite's mean, depended on the SIMD sort numpy picked. A fixed seed and the
same A, b, c thus give the same command on every machine (tests/unit/control/test_control_numerics.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def quadratic_terms(L: np.ndarray, F_star: np.ndarray, weights=None) -> tuple[np.ndarray, np.ndarray, float]:
    """A (4, 4), b (4,), c for loss(v) = sum_p w_p |L_p v - F*_p|^2 = v'Av - 2b'v + c.

    weights: (h, w) per-pixel weights: the mask = masked pixels only, all ones (or None,
    which skips the multiply) = every pixel. The generic form, for tests: float32 BLAS throughout
    (relative error ~1e-6, rounded as the CPU's BLAS kernel rounds). The policy's path is
    InteractionQuadratic, float64 and the same on every CPU.
    """
    M = L.reshape(-1, L.shape[-1])  # rows alternate u, v of each pixel
    f = np.asarray(F_star, dtype=np.float32).reshape(-1)
    if weights is None:
        Mw, fw = M, f
    else:
        w = np.asarray(weights, dtype=np.float32)
        Mw = (L * w[..., None, None]).reshape(M.shape)
        fw = (F_star * w[..., None]).reshape(-1)
    A = (Mw.T @ M).astype(np.float64)
    b = (Mw.T @ f).astype(np.float64)
    return A, b, float(np.dot(fw, f))


def times(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """M @ X for a small M (m, k) and X (k, n): the (m, k, n) products summed along k by np.sum, an
    outer axis, so element by element in index order. X C-contiguous is faster."""
    return (M[:, :, None] * X).sum(axis=1)


def cholesky(C: np.ndarray) -> np.ndarray:
    """Lower L with L L^T = C for a small symmetric positive definite C, in Python floats."""
    c, n = C.tolist(), len(C)
    L = [[0.0] * n for _ in range(n)]
    for j in range(n):
        s = c[j][j]
        for k in range(j):
            s -= L[j][k] * L[j][k]
        L[j][j] = d = math.sqrt(s)
        for i in range(j + 1, n):
            t = c[i][j]
            for k in range(j):
                t -= L[i][k] * L[j][k]
            L[i][j] = t / d
    return np.array(L)


@dataclass
class CEMConfig:
    n_samples: int = 256
    top_k: int = 32
    iterations: int = 5
    horizon: int = 1  # T: predicted flow = sum_k L v_k = T L v for a constant v
    lower: tuple = (-2.0, -2.0, -1.0, -0.5)  # [vx, vy, vz, yaw_rate] m/s, rad/s
    upper: tuple = (2.0, 2.0, 1.0, 0.5)
    init_std: tuple | None = None  # default: half of each half-range
    min_std: float = 1e-4
    warm_start: bool = True
    seed: int | None = None


@dataclass
class CEM:
    cfg: CEMConfig = field(default_factory=CEMConfig)

    def __post_init__(self):
        c = self.cfg
        self.lower = np.asarray(c.lower, dtype=np.float64)
        self.upper = np.asarray(c.upper, dtype=np.float64)
        if np.any(self.upper < self.lower):
            raise ValueError("CEM bounds: upper < lower")
        half = 0.5 * (self.upper - self.lower)
        self.init_std = np.asarray(c.init_std, dtype=np.float64) if c.init_std is not None else 0.5 * half
        self.rng = np.random.default_rng(c.seed)
        self.jitter = np.eye(4) * c.min_std**2
        self.last: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the warm start (e.g. when a new obstacle is engaged)."""
        self.last = None

    def loss(self, V: np.ndarray, A, b, c=0.0) -> np.ndarray:
        """Loss of each column of V (4, n) for T L v against F*: sum_i v_i (T^2 (A v)_i - 2 T b_i) + c."""
        T = float(self.cfg.horizon)
        return self._loss(V, (T * T) * A, (2.0 * T) * b[:, None], c)

    @staticmethod
    def _loss(V: np.ndarray, A_T2: np.ndarray, b_2T: np.ndarray, c) -> np.ndarray:
        """loss() with A and b already scaled by the horizon (once per solve, not per iteration)."""
        G = times(A_T2, V)
        G -= b_2T
        G *= V
        return G.sum(axis=0) + c

    def _refit(self, d: np.ndarray) -> np.ndarray:
        # Full covariance: vy and yaw move the mask almost the same way, so the loss valley
        # is diagonal in (vy, yaw) and an axis-aligned Gaussian crawls along it.
        cov = (d[:, None, :] * d[None, :, :]).sum(axis=2) / d.shape[1] + self.jitter  # d @ d.T, np.sum's order
        return cholesky(cov)

    def solve(self, A, b, c: float = 0.0) -> tuple[np.ndarray, float]:
        """Best command (4,) within the bounds and its loss."""
        A = np.asarray(A, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        cfg = self.cfg
        T = float(cfg.horizon)
        A_T2, b_2T = (T * T) * A, (2.0 * T) * b[:, None]
        start = self.last if (cfg.warm_start and self.last is not None) else np.zeros(4)
        mean = np.clip(start, self.lower, self.upper)
        chol = np.diag(self.init_std)
        lower, upper = self.lower[:, None], self.upper[:, None]
        best_v = mean.copy()
        best_l = float(self._loss(mean[:, None], A_T2, b_2T, c)[0])
        for _ in range(cfg.iterations):
            # one sample per column; the draws are the (n, 4) of a plain CEM, transposed
            V = times(chol, np.ascontiguousarray(self.rng.standard_normal((cfg.n_samples, 4)).T))
            V += mean[:, None]
            np.minimum(np.maximum(V, lower, out=V), upper, out=V)  # np.clip, minus its overhead
            V[:, 0] = mean  # keep the incumbent in the pool: the result never gets worse
            losses = self._loss(V, A_T2, b_2T, c)
            order = np.argsort(losses, kind="stable")
            elite = V[:, order[: cfg.top_k]]
            i = int(order[0])
            if losses[i] < best_l:
                best_l, best_v = float(losses[i]), V[:, i].copy()
            # Spread measured about the *old* mean (as CMA-ES does): the covariance then
            # stretches along the direction the mean is moving instead of collapsing
            # before it arrives -- plain CEM stalls on the soft translation directions.
            chol = self._refit(elite - mean[:, None])
            mean = elite.mean(axis=1)
        # the final refit mean is often better than any single sample once converged
        l_mean = float(self._loss(mean[:, None], A_T2, b_2T, c)[0])
        if l_mean < best_l:
            best_l, best_v = l_mean, mean
        self.last = best_v.copy()
        return best_v, best_l

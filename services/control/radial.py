"""Radial "push the obstacle out" flow of the paper (Sec. Radial Flow).

The paper writes R = [i - H/2, Lambda (j - W/2)] / N with the row component first; we
store it in OpenCV flow order (u horizontal first) so it can be compared directly with
observed flow and with L v. Lambda > 1 exaggerates the horizontal push: pure expansion
would be what flying straight at the building produces, so without it the optimiser
would have no reason to go sideways.
"""
from __future__ import annotations

import numpy as np


def radial_flow(h: int, w: int, lam: float = 10.0) -> np.ndarray:
    """(h, w, 2) float32, [..., 0] = u = lam (j - W/2)/N, [..., 1] = v = (i - H/2)/N.

    Uses integer pixel indices as in the paper; the exact centre pixel gets 0, not NaN.
    """
    di = np.arange(h, dtype=np.float64)[:, None] - h / 2.0
    dj = np.arange(w, dtype=np.float64)[None, :] - w / 2.0
    di, dj = np.broadcast_arrays(di, dj)
    n = np.hypot(di, dj)
    inv_n = np.divide(1.0, n, out=np.zeros_like(n), where=n > 0)
    out = np.empty((h, w, 2), dtype=np.float32)
    out[..., 0] = lam * dj * inv_n
    out[..., 1] = di * inv_n
    return out


def desired_flow(mask: np.ndarray, R: np.ndarray) -> np.ndarray:
    """F* = R * M: the soft mask weights how hard each pixel is pushed out."""
    m = np.asarray(mask, dtype=np.float32)
    if m.shape != R.shape[:2]:
        raise ValueError(f"mask {m.shape} does not match radial flow {R.shape[:2]}")
    return R * m[..., None]

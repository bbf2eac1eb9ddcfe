"""Pinhole camera model shared by the sim (rendering) and control (interaction matrix).

Camera frame: x right, y down, z forward (optical axis). Pixel (row i, column j) has its
centre at u = j + 0.5, v = i + 0.5; a camera-frame point (X, Y, Z) projects to
u = fx X / Z + cx, v = fy Y / Z + cy, with cx = w / 2 and cy = h / 2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    w: int
    h: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_hfov(cls, w: int, h: int, hfov_deg: float) -> "Intrinsics":
        fx = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(w=w, h=h, fx=fx, fy=fx, cx=w / 2.0, cy=h / 2.0)

    @property
    def vfov_deg(self) -> float:
        """Vertical FOV: what pybullet's computeProjectionMatrixFOV expects."""
        return math.degrees(2.0 * math.atan((self.h / 2.0) / self.fy))

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points -> (..., 2) pixel coordinates (u, v)."""
        p = np.asarray(p_cam, dtype=np.float64)
        z = p[..., 2]
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], axis=-1)

    def normalized_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image coordinates (x, y) of every pixel centre, each (h, w) float32."""
        u = np.arange(self.w, dtype=np.float32) + 0.5
        v = np.arange(self.h, dtype=np.float32) + 0.5
        x = (u - self.cx) / self.fx
        y = (v - self.cy) / self.fy
        return np.broadcast_to(x[None, :], (self.h, self.w)).copy(), np.broadcast_to(y[:, None], (self.h, self.w)).copy()

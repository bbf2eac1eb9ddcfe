"""Wind at the vehicle: a mean wind plus turbulence, seeded.

Turbulence follows the MIL-F-8785C low-altitude Dryden model in its scales: L_w = h,
L_u = L_v = h / (0.177 + 0.000823 h)^1.2 (h in feet), and the vertical intensity
sigma_w = sigma_u (0.177 + 0.000823 h)^0.4; the horizontal intensity sigma_u = sigma_v is the
preset's gust sigma. Each axis (u along the mean wind, v across it, w up) is a first-order
Gauss-Markov (Ornstein-Uhlenbeck) process with time scale L / V, V the vehicle's speed through
the mean air: Dryden's frozen field (the first-order shaping filter H_u, here on all three axes)
while the vehicle moves, and, where V goes to zero at hover and the frozen field fails, V is held
at MIN_SPEED_MPS so the gusts keep a finite time scale. Exact discretisation (x <- a x +
sigma sqrt(1 - a^2) n, a = exp(-dt / T)) keeps the variance right at any step, so a lockstep
flight's wind is a function of its seed and steps alone.
"""
from __future__ import annotations

import math

import numpy as np

FT = 0.3048
MIN_SPEED_MPS = 1.0


def dryden_scales(height_m: float) -> tuple[float, float]:
    """(L_u = L_v, L_w) in metres at height_m above ground (at least 10 ft)."""
    h = max(height_m / FT, 10.0)
    return h / (0.177 + 0.000823 * h) ** 1.2 * FT, h * FT


def vertical_ratio(height_m: float) -> float:
    """sigma_w / sigma_u at height_m."""
    h = max(height_m / FT, 10.0)
    return (0.177 + 0.000823 * h) ** 0.4


class Wind:
    def __init__(self, speed_mps: float = 0.0, direction_rad: float = 0.0, gust_sigma_mps: float = 0.0,
                 seed: int = 0):
        """direction_rad: where the wind blows FROM, ENU angle CCW from east (a wind from the west,
        direction pi, pushes the vehicle east)."""
        self.speed, self.direction, self.sigma = float(speed_mps), float(direction_rad), float(gust_sigma_mps)
        self.rng = np.random.default_rng(seed)
        self.gust = np.zeros(3)  # u, v, w in the mean wind's frame
        toward = self.direction + math.pi
        self._u = np.array([math.cos(toward), math.sin(toward), 0.0])
        self._v = np.array([-self._u[1], self._u[0], 0.0])
        self.mean = self.speed * self._u

    @property
    def calm(self) -> bool:
        return self.speed == 0.0 and self.sigma == 0.0

    def step(self, dt: float, position, velocity) -> np.ndarray:
        """Advance dt seconds at the vehicle's position and velocity (ENU); the air's velocity there."""
        if self.sigma > 0.0 and dt > 0.0:
            l_uv, l_w = dryden_scales(float(position[2]))
            v = max(float(np.linalg.norm(np.asarray(velocity, float) - self.mean)), MIN_SPEED_MPS)
            sig = self.sigma * np.array([1.0, 1.0, vertical_ratio(float(position[2]))])
            a = np.exp(-dt * v / np.array([l_uv, l_uv, l_w]))
            self.gust = a * self.gust + sig * np.sqrt(1.0 - a * a) * self.rng.standard_normal(3)
        return self.mean + self.gust[0] * self._u + self.gust[1] * self._v + np.array([0.0, 0.0, self.gust[2]])

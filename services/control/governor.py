"""Speed governor: fly slower, not blind, when the loop is late.

A command answers a camera frame that is already `latency` seconds old when it is sent, so the
vehicle has flown speed x latency metres the controller never saw. Capping the forward speed at
blind_distance_m / latency keeps that distance bounded whatever the CPU load. The latency
estimate jumps up at once and decays back over `recover_s`, so one fast frame after a slow
spell does not release full speed, and the cruise speed returns once latency stays low.
"""
from __future__ import annotations

import math


class SpeedGovernor:
    def __init__(self, blind_distance_m: float, recover_s: float = 1.0):
        if not (blind_distance_m > 0 and math.isfinite(blind_distance_m)):
            raise ValueError(f"control.blind_distance_m must be a positive number, got {blind_distance_m!r}")
        if not recover_s > 0:
            raise ValueError(f"recover_s must be positive, got {recover_s!r}")
        self.blind_m = float(blind_distance_m)
        self.recover_s = float(recover_s)
        self.latency_s = 0.0
        self._t: float | None = None

    def observe(self, latency_s: float, t_s: float) -> None:
        """One measured latency (s) at time t_s (s, any monotonic base)."""
        latency_s = max(0.0, float(latency_s)) if math.isfinite(latency_s) else self.latency_s
        if self._t is not None and self.latency_s > latency_s:
            decay = math.exp(-max(0.0, t_s - self._t) / self.recover_s)
            latency_s = latency_s + (self.latency_s - latency_s) * decay
        self.latency_s, self._t = latency_s, t_s

    def max_forward(self) -> float:
        """Largest forward speed (m/s) the current latency allows."""
        return math.inf if self.latency_s <= 0 else self.blind_m / self.latency_s

    def limit(self, vx: float) -> float:
        """Forward speed capped; backing up (vx < 0) is left alone."""
        return min(vx, self.max_forward()) if vx > 0 else vx

"""How far the Building of Concern is when the mask does not say (the learned mask): from the
flow inside the mask alone, with an uncertainty, filtered along the mask's track id.

Measurement: the signed inverse depth of each masked pixel (FlowDepth.along: the derotated flow
along the translation's direction, whose noise is zero-mean), its `quantile` over the mask, and a
sigma from the interquartile range and from the flow's own error. That error (`flow_noise_px`: a
tilted frame's warp to the level view, DIS's sub-pixel bias) is shared by neighbouring pixels, so
no pixel count averages it away; over a short, slow baseline it is most of the flow: taking off at
0.5 m/s at 20 Hz, a tower 29 m ahead moves 0.05 px between frames and read 3 m away.

Filter: one Kalman state in inverse depth per track. Between frames the building comes nearer by
the forward speed (rho' = rho / (1 - rho vx dt)), with process noise that lets the estimate follow
a change of building the tracker missed. A measurement far outside the prediction (more than `gate`
sigmas) is down-weighted, not trusted: one frame of bad flow (a yaw the derotation missed) cannot
swing the rules. A new track id, or `max_coast_s` without a measurement, starts again, and a track
starts only from a measurement surer than `start_sigma`: a first guess is what the later ones are
gated against.

Why the filter: a single frame's estimate decides "is this building beyond the goal?", and a rule
that fires and releases with one frame's noise swerves the vehicle; the filter also gives the rules
the sigma they add as a margin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.control.flow_depth import INV_DEPTH_RANGE


@dataclass(frozen=True)
class RangeSettings:
    quantile: float  # of the masked pixels' inverse depth: control.policy.range_quantile
    min_pixels: int = 50  # masked pixels with usable flow for a measurement
    # the pixels' errors are correlated over the flow's window: this many count as one
    pixels_per_sample: int = 256
    rel_floor: float = 0.05  # least measurement sigma, relative
    process_rel_per_s: float = 0.15  # process noise: relative sigma per sqrt(s)
    gate: float = 3.0
    # without a measurement (crawling along a facade at mu x cruise shows too little flow) the
    # prediction goes on, its sigma growing, for at most this long
    max_coast_s: float = 10.0
    flow_noise_px: float = 0.2  # the flow error shared by neighbouring pixels, px (see the module docstring)
    start_sigma: float = 0.05  # m^-1: the least sure measurement a track starts from (1/20 m)


def measure(inv_along: np.ndarray, mask: np.ndarray, s: RangeSettings, parallax: np.ndarray | None = None
            ) -> tuple[float, float] | None:
    """(inverse depth, its sigma) in m^-1 over the mask, or None with too few usable pixels.
    parallax: (h, w) px of flow per m^-1 of inverse depth over this flow's interval (FlowDepth.parallax);
    None: the flow's own error is left out of sigma."""
    used = np.asarray(mask) >= 0.5
    used &= np.isfinite(inv_along)
    vals = inv_along[used]
    if vals.size < s.min_pixels:
        return None
    q25, q, q75 = np.quantile(vals, (0.25, s.quantile, 0.75))
    rho = float(np.clip(q, *INV_DEPTH_RANGE))
    spread = float(q75 - q25) / 1.349  # a normal's sigma from its IQR
    sigma = math.hypot(spread / math.sqrt(max(1.0, vals.size / s.pixels_per_sample)), s.rel_floor * rho)
    if parallax is not None:
        sigma = math.hypot(sigma, s.flow_noise_px / max(float(np.median(parallax[used])), 1e-9))
    return rho, sigma


class BocRange:
    """Filtered distance to the masked building, per track id."""

    def __init__(self, settings: RangeSettings):
        self.s = settings
        self.reset()

    def reset(self) -> None:
        self.track: object = None
        self.rho: float | None = None
        self.P = 0.0
        self.t_meas = self.t = 0.0
        self.rejected = 0  # gated measurements, for the diagnostics
        self.unsure = 0  # measurements too unsure to start a track from

    def update(self, t: float, track, forward_speed: float, meas: tuple[float, float] | None
               ) -> tuple[float, float] | None:
        """Time t (s), the mask's track id, body forward speed (m/s), this frame's measure() ->
        (distance m, sigma m) or None while nothing has been measured on this track."""
        s = self.s
        if track != self.track or (self.rho is not None and t - self.t_meas > s.max_coast_s):
            self.track, self.rho = track, None
        if self.rho is not None:
            self._predict(t - self.t, forward_speed)
        self.t = t
        if meas is not None and self.rho is None and meas[1] > s.start_sigma:
            self.unsure += 1
            meas = None
        if meas is not None:
            self._correct(*meas)
            self.t_meas = t
        if self.rho is None:
            return None
        lo, hi = INV_DEPTH_RANGE
        rho = min(max(self.rho, lo), hi)
        return 1.0 / rho, math.sqrt(self.P) / (rho * rho)

    def _predict(self, dt: float, vx: float) -> None:
        if dt <= 0:
            return
        assert self.rho is not None  # predicted only once measured
        den = max(1.0 - self.rho * vx * dt, 0.2)  # a building does not come nearer than 5x in one step
        self.rho /= den
        self.P = self.P / den**4 + (self.s.process_rel_per_s * self.rho) ** 2 * dt

    def _correct(self, rho_m: float, sigma_m: float) -> None:
        R = sigma_m * sigma_m
        if self.rho is None:
            self.rho, self.P = rho_m, R
            return
        nu = rho_m - self.rho
        S = self.P + R
        if nu * nu > self.s.gate**2 * S:  # an outlier: heard, not believed
            self.rejected += 1
            R *= nu * nu / (self.s.gate**2 * S)
            S = self.P + R
        k = self.P / S
        self.rho += k * nu
        self.P *= 1.0 - k

"""depth_reactive: the short-range stereo stand-in. It avoids while its own sensor has a return in
range (it does not use the mask, so it decides itself when to avoid), else the goal mode flies."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from services.control.baselines import depth_reactive
from services.control.laws.base import settings_of

if TYPE_CHECKING:
    from services.control.policy import Observation, Policy


@dataclass(frozen=True)
class DepthReactiveSettings:
    range_m: float = field(metadata={"key": "dr_range"})  # the sensor's range (what it reports for nothing)
    stop_m: float = field(metadata={"key": "dr_stop"})  # no forward motion with anything nearer
    speed: float = field(metadata={"key": "dr_speed"})  # forward when the way is clear of near returns
    gain: float = field(metadata={"key": "dr_gain"})  # rad/s per unit of closeness asymmetry


class DepthReactive:
    name: ClassVar[str] = "depth_reactive"
    own_trigger: ClassVar[bool] = True

    def __init__(self, policy: Policy):
        self.p, self.s = policy, settings_of(DepthReactiveSettings, policy.cfg)

    def reset(self) -> None:
        pass

    def command(self, obs: Observation, centre_cov: float, diag: dict) -> np.ndarray | None:
        if obs.depth_m is None:
            return None
        s, p = self.s, self.p
        seen, vx, yaw = depth_reactive(obs.depth_m, s.range_m, s.stop_m, s.speed, s.gain, p.max_speed[3],
                                       tie_sign=-diag["heading_error"])
        if not seen:
            return None
        return np.array([vx, 0.0, p.vz_hold(obs), yaw])

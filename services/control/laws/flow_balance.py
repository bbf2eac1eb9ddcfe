"""flow_balance (the paper's naive baseline): turn away from the side with more observed,
derotated flow, at a constant forward speed."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from services.control.baselines import FlowBalancer
from services.control.laws.base import balanced_command, settings_of

if TYPE_CHECKING:
    from services.control.policy import Observation, Policy


@dataclass(frozen=True)
class FlowBalanceSettings:
    gain: float = field(metadata={"key": "fb_gain"})  # rad/s per unit of (wL - wR)/(wL + wR)
    speed: float = field(metadata={"key": "fb_speed"})
    derotate: bool = field(metadata={"key": "fb_derotate"})  # subtract the known yaw flow first
    avoid_alt_hold: float = field(metadata={"key": "avoid_alt_hold"})


class FlowBalance:
    name: ClassVar[str] = "flow_balance"
    own_trigger: ClassVar[bool] = False

    def __init__(self, policy: Policy):
        self.p, self.s = policy, settings_of(FlowBalanceSettings, policy.cfg)
        self.balancer = FlowBalancer(policy.intr, policy.dt, policy.R, grid=policy.grid)  # precomputed halves

    def reset(self) -> None:
        pass

    def command(self, obs: Observation, centre_cov: float, diag: dict) -> np.ndarray:
        s, p = self.s, self.p
        if obs.flow is None:  # first frame: nothing to balance yet
            turn = (0.0, None, None)
        else:
            # derotate: a turn's own flow would otherwise push the law further the same way
            yaw_seen = p.yaw_rate_seen(obs) if s.derotate else 0.0
            diag["yaw_rate_derot"] = yaw_seen
            turn = self.balancer.observed(obs.flow, yaw_seen, s.gain, p.max_speed[3])
        return balanced_command(p, obs, diag, turn, s.speed, s.avoid_alt_hold)

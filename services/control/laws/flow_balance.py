"""flow_balance (the paper's naive baseline): turn away from the side with more observed,
derotated flow, at a constant forward speed."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.control.baselines import FlowBalancer
from services.control.laws.base import Law, balanced_command, finite_non_negative
from services.control.observation import Frame, Setup


@dataclass(frozen=True)
class FlowBalanceSettings:
    # the authors' values (shared/notes/method-facts.md); the yaw rate is clipped to max_speed[3]
    fb_gain: float = 5.0  # k, rad/s per unit of (wL - wR)/(wL + wR)
    fb_speed: float = 0.75  # forward speed, m/s
    fb_derotate: bool = True  # subtract the known yaw flow before balancing (else it feeds back)

    def __post_init__(self):
        finite_non_negative(self, "fb_gain", "fb_speed")


class FlowBalance(Law):
    name = "flow_balance"
    Settings = FlowBalanceSettings

    def __init__(self, setup: Setup, settings: FlowBalanceSettings):
        super().__init__(setup, settings)
        self.balancer = FlowBalancer(setup.intr, setup.dt, setup.R, grid=setup.grid)  # precomputed halves

    def command(self, frame: Frame, diag: dict) -> np.ndarray:
        s, flow = self.s, frame.obs.flow
        if flow is None:  # first frame: nothing to balance yet
            turn = (0.0, None, None)
        else:
            # derotate: a turn's own flow would otherwise push the law further the same way
            yaw_seen = frame.yaw_rate if s.fb_derotate else 0.0
            diag["yaw_rate_derot"] = yaw_seen
            turn = self.balancer.observed(flow, yaw_seen, s.fb_gain, self.setup.max_speed[3])
        return balanced_command(self.setup, frame, diag, turn, s.fb_speed)

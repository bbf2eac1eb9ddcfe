"""flow_balance (the paper's naive baseline): turn away from the side with more observed,
derotated flow, at a constant forward speed."""
from __future__ import annotations

import numpy as np

from common.settings import FlowBalanceSettings
from services.control.baselines import FlowBalancer
from services.control.laws.base import Law, balanced_command
from services.control.observation import Frame, Setup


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

"""radial_flow_balance: the balancing law on the desired flow F* = R * M instead of the observed
flow (the mask says where the building is; no flow noise, no derotation)."""
from __future__ import annotations

import numpy as np

from common.settings import RadialFlowBalanceSettings
from services.control.baselines import FlowBalancer
from services.control.laws.base import Law, balanced_command
from services.control.observation import Frame, Setup


class RadialFlowBalance(Law):
    name = "radial_flow_balance"
    Settings = RadialFlowBalanceSettings

    def __init__(self, setup: Setup, settings: RadialFlowBalanceSettings):
        super().__init__(setup, settings)
        self.balancer = FlowBalancer(setup.intr, setup.dt, setup.R, grid=setup.grid)

    def command(self, frame: Frame, diag: dict) -> np.ndarray:
        assert frame.obs.mask is not None  # a law is asked only with a mask
        turn = self.balancer.radial(frame.obs.mask, self.s.rfb_gain, self.setup.max_speed[3])
        return balanced_command(self.setup, frame, diag, turn, self.s.rfb_speed)

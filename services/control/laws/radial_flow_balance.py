"""radial_flow_balance: the balancing law on the desired flow F* = R * M instead of the observed
flow (the mask says where the building is; no flow noise, no derotation)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from services.control.baselines import FlowBalancer
from services.control.laws.base import balanced_command, settings_of

if TYPE_CHECKING:
    from services.control.policy import Observation, Policy


@dataclass(frozen=True)
class RadialFlowBalanceSettings:
    gain: float = field(metadata={"key": "rfb_gain"})
    speed: float = field(metadata={"key": "rfb_speed"})
    avoid_alt_hold: float = field(metadata={"key": "avoid_alt_hold"})


class RadialFlowBalance:
    name: ClassVar[str] = "radial_flow_balance"
    own_trigger: ClassVar[bool] = False

    def __init__(self, policy: Policy):
        self.p, self.s = policy, settings_of(RadialFlowBalanceSettings, policy.cfg)
        self.balancer = FlowBalancer(policy.intr, policy.dt, policy.R, grid=policy.grid)

    def reset(self) -> None:
        pass

    def command(self, obs: Observation, centre_cov: float, diag: dict) -> np.ndarray:
        turn = self.balancer.radial(obs.mask, self.s.gain, self.p.max_speed[3])
        return balanced_command(self.p, obs, diag, turn, self.s.speed, self.s.avoid_alt_hold)

"""What every avoidance law is to the Policy (services/control/policy.py), which keeps the mode
switching and the goal reaching: a law turns one observation into a body-frame command while the
vehicle avoids, with the Policy's shared per-frame quantities (velocity, derotation yaw rate, flow
inverse depth, altitude hold) read through it."""
from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np

if TYPE_CHECKING:
    from services.control.policy import Observation, Policy


class AvoidanceLaw(Protocol):
    name: ClassVar[str]
    # True: the law decides itself when to avoid (depth_reactive, on its own sensor), and command()
    # returns None when it would not; False: the Policy's mode rules decide, on the mask
    own_trigger: ClassVar[bool]

    def __init__(self, policy: Policy) -> None: ...

    def reset(self) -> None:
        """A new encounter (or episode): forget what the last one learnt."""

    def command(self, obs: Observation, centre_cov: float, diag: dict) -> np.ndarray | None:
        """(4,) [vx, vy, vz, yaw_rate] body FRD while avoiding; diag collects what it saw."""


def settings_of(cls, cfg):
    """A law's settings dataclass filled from the flat PolicyConfig (control.policy.* keys)."""
    import dataclasses
    return cls(**{f.name: getattr(cfg, f.metadata.get("key", f.name)) for f in dataclasses.fields(cls)})


def balanced_command(policy: Policy, obs: Observation, diag: dict, turn: tuple, speed: float,
                     alt_hold: float) -> np.ndarray:
    """The balancing baselines' command: their own constant forward speed, the yaw rate of the
    balance (turn = (yaw_rate, w_left, w_right)), altitude hold, no sidestep."""
    yaw_rate, w_left, w_right = turn
    m = policy.max_speed
    diag["wL"], diag["wR"] = w_left, w_right
    vz = float(np.clip(alt_hold * policy.vz_hold(obs), -m[2], m[2])) if obs.goal_enu is not None else 0.0
    return np.array([min(speed, m[0]), 0.0, vz, yaw_rate])

"""What every avoidance law is to the Policy (services/control/policy.py), which keeps the mode
switching and the goal reaching: a law is built once from a Setup and its own settings, and turns
each Frame (services/control/observation.py) into a body-frame command while the vehicle avoids."""
from __future__ import annotations

from typing import ClassVar

import numpy as np

from services.control.observation import Frame, Setup


class Law:
    """The base of every law; a law is a subclass in its own module, listed in laws/__init__.py."""

    name: ClassVar[str]  # its control.policy.method
    # its settings, a Section in common/settings/policy.py: its fields are its control.policy keys; the law
    # is given the whole control.policy section (PolicySettings), which has them all
    Settings: ClassVar[type]
    # True: the law decides itself when to avoid (depth_reactive, on its own sensor), and command()
    # returns None when it would not; False: the Policy's mode rules decide, on the mask
    own_trigger: ClassVar[bool] = False

    def __init__(self, setup: Setup, settings) -> None:
        self.setup, self.s = setup, settings

    def reset(self) -> None:
        """A new encounter (or episode): forget what the last one learnt."""

    def command(self, frame: Frame, diag: dict) -> np.ndarray | None:
        """(4,) [vx, vy, vz, yaw_rate] body FRD while avoiding; diag collects what it saw."""
        raise NotImplementedError


def balanced_command(setup: Setup, frame: Frame, diag: dict, turn: tuple, speed: float) -> np.ndarray:
    """The balancing baselines' command: their own constant forward speed, the yaw rate of the
    balance (turn = (yaw_rate, w_left, w_right)), altitude hold, no sidestep."""
    yaw_rate, w_left, w_right = turn
    m = setup.max_speed
    diag["wL"], diag["wR"] = w_left, w_right
    vz = float(np.clip(setup.avoid_alt_hold * frame.vz_hold, -m[2], m[2]))
    return np.array([min(speed, m[0]), 0.0, vz, yaw_rate])


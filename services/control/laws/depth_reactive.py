"""depth_reactive: the short-range stereo stand-in. It avoids while its own sensor has a return in
range (it does not use the mask, so it decides itself when to avoid), else the goal mode flies."""
from __future__ import annotations

import numpy as np

from common.settings import DepthReactiveSettings
from services.control.baselines import depth_reactive
from services.control.laws.base import Law
from services.control.observation import Frame


class DepthReactive(Law):
    name = "depth_reactive"
    Settings = DepthReactiveSettings
    own_trigger = True

    def command(self, frame: Frame, diag: dict) -> np.ndarray | None:
        if frame.obs.depth_m is None:
            return None
        s = self.s
        seen, vx, yaw = depth_reactive(frame.obs.depth_m, s.dr_range, s.dr_stop, s.dr_speed, s.dr_gain,
                                       self.setup.max_speed[3], tie_sign=-frame.heading_error)
        if not seen:
            return None
        return np.array([vx, 0.0, frame.vz_hold, yaw])

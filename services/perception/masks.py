"""Obstacle-mask backends behind one interface: (rgb, truth) -> (mask, distance, track id).

`oracle` reads the simulator's ground truth through the BoC rule; the learned saliency
network plugs in here later and must not need truth.
"""
from __future__ import annotations

import numpy as np

from services.perception.boc import boc_mask, building_of_concern


class OracleMask:
    needs_truth = True
    source = "oracle"

    def __init__(self, boxes: np.ndarray, half_width: float, half_height: float, max_range: float):
        self.boxes = np.asarray(boxes, float).reshape(-1, 6)
        self.half_width, self.half_height, self.max_range = half_width, half_height, max_range

    def __call__(self, rgb: np.ndarray, position_enu: np.ndarray, yaw_enu: float, labels: np.ndarray):
        idx, dist = building_of_concern(position_enu, yaw_enu, self.boxes, self.half_width,
                                        self.half_height, self.max_range)
        return boc_mask(labels, idx), dist, idx

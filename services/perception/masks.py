"""Obstacle-mask backends behind one interface: (rgb, truth) -> (mask, distance, track id).

`oracle` reads the simulator's ground truth through the BoC rule; the learned saliency
network plugs in here later and must not need truth.
"""
from __future__ import annotations

import numpy as np

from services.perception.boc import boc_mask, box_distance, building_of_concern


class OracleMask:
    """The BoC rule on ground truth, with identity kept from frame to frame.

    Once a building is the BoC it stays the BoC while it still covers `hold_area` of the
    image and no nearer building enters the corridor: the vehicle sidestepping it moves the
    corridor off it long before it is passed, and a mask that empties at that moment would
    send the vehicle straight back into it (the 90 deg camera cannot see sideways).
    """
    needs_truth = True
    source = "oracle"

    def __init__(self, boxes: np.ndarray, half_width: float, half_height: float, max_range: float,
                 hold_area: float = 0.01, flank_m: float = 0.0):
        self.boxes = np.asarray(boxes, float).reshape(-1, 6)
        self.half_width, self.half_height, self.max_range = half_width, half_height, max_range
        self.hold_area, self.flank_m = hold_area, float(flank_m)
        self.track: int | None = None

    def __call__(self, rgb: np.ndarray, position_enu: np.ndarray, yaw_enu: float, labels: np.ndarray):
        idx, dist = building_of_concern(position_enu, yaw_enu, self.boxes, self.half_width,
                                        self.half_height, self.max_range)
        held = self.track
        if held is not None and held != idx and (labels == held + 1).mean() >= self.hold_area:
            # like with like: the corridor's ray distance is along the heading, so compare both
            # buildings by their straight-line distance, which is also what is published for the held one
            held_dist = box_distance(position_enu, self.boxes[held])
            if idx is None or held_dist <= box_distance(position_enu, self.boxes[idx]):
                return self._with_flanks(labels, held, position_enu), held_dist, held
        self.track = idx
        return self._with_flanks(labels, idx, position_enu), dist, idx

    def _with_flanks(self, labels: np.ndarray, idx: int | None, position_enu: np.ndarray) -> np.ndarray:
        """BoC mask plus, while there is a BoC, every other building nearer than flank_m.

        In a street the sidestep away from the BoC heads for the building across the street,
        which the BoC alone never shows; masked too, its radial flow pushes back, and the
        vehicle settles between the two."""
        if idx is None or self.flank_m <= 0:
            return boc_mask(labels, idx)
        near = [i for i in range(len(self.boxes))
                if i != idx and box_distance(position_enu, self.boxes[i]) < self.flank_m]
        return np.where(np.isin(labels, np.array([idx, *near]) + 1), 255, 0).astype(np.uint8)

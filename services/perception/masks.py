"""Obstacle-mask backends behind one interface: (rgb, truth) -> (mask, distance, track id).

`oracle` reads the simulator's ground truth through the BoC rule; the learned saliency
network plugs in here later and must not need truth.
"""
from __future__ import annotations

import numpy as np

from common.camera import Intrinsics
from services.perception.boc import boc_mask, box_distance, building_of_concern, seen_depth

SEEN_COLUMNS = 24  # level rays cast per frame through the BoC's columns for its seen depth


class OracleMask:
    """The BoC rule on ground truth, with identity kept from frame to frame.

    Once a building is the BoC it stays the BoC while it still covers `hold_area` of the
    image and no nearer building enters the corridor: the vehicle sidestepping it moves the
    corridor off it long before it is passed, and a mask that empties at that moment would
    send the vehicle straight back into it (the 90 deg camera cannot see sideways).

    With the (level, rectified) camera given, the distance published is the forward depth of the
    nearest point of the BoC the camera sees, as a perfect depth sensor in the mask would give it:
    control lays the mask's columns out at that depth (services/control/envelope.py), as it does
    the flow's. The corridor's own distance is measured from its edge rays: beside a tower's corner
    it was 2.3 m where the visible face was about 3.2 m ahead, and the walls laid out from it stood in the
    free air past the corner, which the rigid airframe then could not pass (head_on timed out).
    """
    needs_truth = True
    source = "oracle"

    def __init__(self, boxes: np.ndarray, half_width: float, half_height: float, max_range: float,
                 hold_area: float = 0.01, flank_m: float = 0.0, camera: Intrinsics | None = None):
        self.boxes = np.asarray(boxes, float).reshape(-1, 6)
        self.half_width, self.half_height, self.max_range = half_width, half_height, max_range
        self.hold_area, self.flank_m = hold_area, float(flank_m)
        self.track: int | None = None
        self.camera = camera

    def __call__(self, rgb: np.ndarray, position_enu: np.ndarray, yaw_enu: float, labels: np.ndarray):
        idx, dist = building_of_concern(position_enu, yaw_enu, self.boxes, self.half_width,
                                        self.half_height, self.max_range)
        held = self.track
        if held is not None and held != idx and (labels == held + 1).mean() >= self.hold_area:
            # like with like: the corridor's ray distance is along the heading, so compare both
            # buildings by their straight-line distance, which is also what is published for the held one
            held_dist = box_distance(position_enu, self.boxes[held])
            if idx is None or held_dist <= box_distance(position_enu, self.boxes[idx]):
                return (self._with_flanks(labels, held, position_enu),
                        self._seen(labels, held, position_enu, yaw_enu, held_dist), held)
        self.track = idx
        return self._with_flanks(labels, idx, position_enu), self._seen(labels, idx, position_enu, yaw_enu, dist), idx

    def _seen(self, labels: np.ndarray, idx: int | None, position_enu, yaw_enu: float, dist: float | None):
        if self.camera is None or idx is None:
            return dist
        cols = np.flatnonzero((labels == idx + 1).any(axis=0))
        if cols.size == 0:
            return dist
        cols = cols[np.linspace(0, cols.size - 1, min(cols.size, SEEN_COLUMNS)).round().astype(int)]
        seen = seen_depth(position_enu, yaw_enu, self.boxes[idx], (cols + 0.5 - self.camera.cx) / self.camera.fx)
        return dist if seen is None else seen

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

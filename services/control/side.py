"""Which way round a wide facade: toward the end nearer the goal's bearing, with hysteresis.

The radial flow pushes away from the mask's heavier side, which on a wide facade offset from the
line to the goal is often its far, long end: the learned loop went round that end and never came
back to the goal in time, where the oracle (whose mask ends where the building does) went round
the short one. Rule, while avoiding:
- the mask is *wide* when its occupied columns span at least `wide_frac` of the image;
- each end's bearing is the angle of its outermost occupied column; an end that touches the image
  border lies somewhere beyond it, so it counts `BORDER_PENALTY_RAD` farther out than the border;
- the side is the end whose bearing is nearer the goal's bearing; the other side takes over only
  when it is nearer by `hysteresis_rad` on `hold_frames` frames in a row, so it does not flip on
  mask noise; a narrow mask keeps the side already chosen (a tower seen end-on stays passed on
  the side the vehicle began) and leaves the choice free if none was made;
- the avoidance law's lateral command (sidestep vy and yaw rate) is mirrored onto that side
  when it points the other way: a facade is passed either way the same;
- while the mask is wide, the yaw rate toward that side is at least `min_yaw_rate`: a facade
  that fills the view gives the radial flow no asymmetry to push on, and fsvs then crept into
  it at mu x cruise speed (two wall scenes of the tuning set); turning brings its end into view.
A new encounter (engage) starts with no side.
"""
from __future__ import annotations

import numpy as np

from common.camera import Intrinsics

BORDER_PENALTY_RAD = 0.35  # an end beyond the image border is at least this much beyond it
MIN_COLUMN_FILL = 0.05  # of a column's rows masked for it to count as occupied


class SideChoice:
    def __init__(self, intr: Intrinsics, wide_frac: float = 0.5, hysteresis_rad: float = 0.2, hold_frames: int = 5,
                 min_yaw_rate: float = 0.0):
        self.intr, self.wide_frac, self.min_yaw_rate = intr, float(wide_frac), float(min_yaw_rate)
        self.hysteresis_rad, self.hold_frames = float(hysteresis_rad), int(hold_frames)
        self.bearing = np.arctan((np.arange(intr.w) + 0.5 - intr.cx) / intr.fx)  # + = right of the axis
        self.reset()

    def reset(self) -> None:
        self.side = 0  # -1 left, +1 right, 0 not chosen
        self.wide = False  # this frame's mask
        self._against = 0

    def ends(self, mask: np.ndarray) -> tuple[float, float] | None:
        """(left end, right end) bearings (rad, + right) of a wide mask, else None."""
        cols = np.flatnonzero((np.asarray(mask) >= 0.5).mean(axis=0) >= MIN_COLUMN_FILL)
        if cols.size == 0 or (cols[-1] - cols[0] + 1) < self.wide_frac * self.intr.w:
            return None
        left, right = float(self.bearing[cols[0]]), float(self.bearing[cols[-1]])
        if cols[0] == 0:
            left -= BORDER_PENALTY_RAD
        if cols[-1] == self.intr.w - 1:
            right += BORDER_PENALTY_RAD
        return left, right

    def update(self, mask: np.ndarray | None, goal_bearing: float) -> int:
        """This frame's side (-1, 0, +1) from the mask and the goal's bearing (rad, + right)."""
        self.wide = False
        if self.wide_frac <= 0 or mask is None:
            return self.side
        ends = self.ends(mask)
        if ends is None:
            return self.side
        self.wide = True
        cost_left, cost_right = abs(goal_bearing - ends[0]), abs(goal_bearing - ends[1])
        best = -1 if cost_left <= cost_right else 1
        if self.side == 0:
            self.side = best
        elif best != self.side and abs(cost_left - cost_right) >= self.hysteresis_rad:
            self._against += 1
            if self._against >= self.hold_frames:
                self.side, self._against = best, 0
        else:
            self._against = 0
        return self.side

    def apply(self, cmd: np.ndarray, side: int) -> np.ndarray:
        """cmd [vx, vy, vz, yaw_rate] (FRD: + right) with its lateral parts turned toward `side`,
        and turning at least min_yaw_rate while the mask is wide."""
        out = np.array(cmd, dtype=np.float64)
        out[1] = side * abs(out[1])
        out[3] = side * max(abs(out[3]), self.min_yaw_rate if self.wide else 0.0)
        return out

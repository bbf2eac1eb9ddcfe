"""Which way round a wide facade: toward the end nearer the goal's direction, with hysteresis.

The radial flow pushes away from the mask's heavier side, which on a wide facade offset from the
line to the goal is often its far, long end: the learned loop went round that end and never came
back to the goal in time, where the oracle (whose mask ends where the building does) went round
the short one. Rule, while avoiding:
- the mask is *wide* when one run of occupied columns (gaps up to `MAX_GAP` of the width bridged)
  spans at least `wide_frac` of the image: a facade, not a row of towers with streets between
  them (in a grid, a side chosen on a "wide" row of blocks sent the vehicle into the next one);
- its ends are kept as world azimuths (the camera's yaw minus the bearing of the outermost
  occupied column), and over an encounter the facade's extent only grows: the learned mask
  covers a varying part of a facade, and both the mask's ends and the goal's bearing in the image
  move with the vehicle's own turn, so an image-frame rule flipped the side back and forth (every
  3 s, in front of a wall of the tuning set); an end only ever seen at the image border lies
  somewhere beyond it and costs `BORDER_PENALTY_RAD` more;
- the side is the end whose azimuth is nearer the goal's (signed: a goal beyond an end makes that
  end's cost negative); the other side takes over only when it is nearer by `hysteresis_rad` on
  `hold_frames` frames in a row; a narrow mask keeps the side already chosen;
- while the mask is wide, the avoidance law's lateral command (sidestep vy and yaw rate) is
  mirrored onto that side when it points the other way: a facade is passed either way the same;
  on a narrow mask the law is left alone;
- while the mask is wide, the yaw rate toward that side is at least `min_yaw_rate`: a facade
  that fills the view gives the radial flow no asymmetry to push on, and fsvs then crept into
  it at mu x cruise speed (two wall scenes of the tuning set); turning brings its end into view.
The Policy starts a new encounter (reset) when it engages after more than a few seconds free.
"""
from __future__ import annotations

import math

import numpy as np

from common.camera import Intrinsics
from common.geometry import wrap_pi

BORDER_PENALTY_RAD = 0.35  # an end beyond the image border is at least this much beyond it
MIN_COLUMN_FILL = 0.05  # of a column's rows masked for it to count as occupied
MAX_GAP = 0.03  # of the image width: a narrower gap in the occupied columns is mask noise, not a street


class SideChoice:
    """Its settings are control.policy's side_* (common/settings/policy.py holds the defaults)."""

    def __init__(self, intr: Intrinsics, *, wide_frac: float, hysteresis_rad: float, hold_frames: int,
                 min_yaw_rate: float):
        self.intr, self.wide_frac, self.min_yaw_rate = intr, float(wide_frac), float(min_yaw_rate)
        self.hysteresis_rad, self.hold_frames = float(hysteresis_rad), int(hold_frames)
        # + = right of the axis; math.atan, as np.arctan's result depends on the SIMD code numpy picks for the CPU
        self.bearing = np.array([math.atan((j + 0.5 - intr.cx) / intr.fx) for j in range(intr.w)])
        self.reset()

    def reset(self) -> None:
        self.side = 0  # -1 left, +1 right, 0 not chosen
        self.wide = False  # this frame's mask
        self.left_az: float | None = None  # the facade's extent so far, ENU azimuths (CCW: left is larger)
        self.right_az: float | None = None
        self.left_seen = self.right_seen = False  # an end inside the image, not at its border
        self._against = 0

    def ends(self, mask: np.ndarray) -> tuple[float, float, bool, bool] | None:
        """(left end, right end) bearings (rad, + right) of a wide mask and whether each is in view
        (not at the border), else None."""
        cols = np.flatnonzero((np.asarray(mask) >= 0.5).mean(axis=0) >= MIN_COLUMN_FILL)
        if cols.size == 0:
            return None
        breaks = np.flatnonzero(np.diff(cols) > max(1, round(MAX_GAP * self.intr.w)))
        starts, stops = np.r_[cols[0], cols[breaks + 1]], np.r_[cols[breaks], cols[-1]]
        k = int(np.argmax(stops - starts))
        lo, hi = int(starts[k]), int(stops[k])
        if hi - lo + 1 < self.wide_frac * self.intr.w:
            return None
        return float(self.bearing[lo]), float(self.bearing[hi]), lo > 0, hi < self.intr.w - 1

    def _grow(self, ends, yaw_enu: float) -> None:
        left, right = wrap_pi(yaw_enu - ends[0]), wrap_pi(yaw_enu - ends[1])
        if self.left_az is None or self.right_az is None:
            self.left_az, self.right_az = left, right
        else:  # relative to the extent so far, so the wrap at +-pi does not matter
            self.left_az = wrap_pi(self.left_az + max(0.0, wrap_pi(left - self.left_az)))
            self.right_az = wrap_pi(self.right_az + min(0.0, wrap_pi(right - self.right_az)))
        self.left_seen |= ends[2]
        self.right_seen |= ends[3]

    def update(self, mask: np.ndarray | None, yaw_enu: float, goal_az: float) -> int:
        """This frame's side (-1, 0, +1) from the mask, the camera's yaw and the goal's azimuth (ENU rad)."""
        self.wide = False
        if self.wide_frac <= 0 or mask is None:
            return self.side
        ends = self.ends(mask)
        if ends is None:
            return self.side
        self.wide = True
        self._grow(ends, yaw_enu)
        assert self.left_az is not None and self.right_az is not None  # grown just now
        cost_left = wrap_pi(self.left_az - goal_az) + (0.0 if self.left_seen else BORDER_PENALTY_RAD)
        cost_right = wrap_pi(goal_az - self.right_az) + (0.0 if self.right_seen else BORDER_PENALTY_RAD)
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
        if self.wide:
            out[1] = side * abs(out[1])
            out[3] = side * max(abs(out[3]), self.min_yaw_rate)
        return out

"""Identity of the learned mask from frame to frame, from the images alone.

The network says "these pixels are the Building of Concern", not which building it is. Control
keeps an engaged building with a low release threshold while its track id stays the same, and
makes another building earn engagement at the high one. Without an id, the hold carried over
from a near facade to a distant tower once the facade left the view, and the vehicle, damped
in front of a tower it had no reason to dodge, crept sideways until time ran out.

Rule: the previous accepted mask, carried to the current frame with the optical flow, must
overlap the new mask (IoU >= `keep_iou`); a new id needs `switch_frames` consecutive masks
that do not match the track but match each other, so one flickering frame never starts a new
track in the middle of an avoidance. Near-empty masks keep the current id; the flow still
carries the reference on through them, and the mask as last seen also still matches, so a
facade that comes back where it was (the vehicle yawed away and back) keeps its id too.
"""
from __future__ import annotations

import cv2
import numpy as np


def warp(mask: np.ndarray, flow: np.ndarray | None, grid: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """A boolean mask of the previous frame carried to the current one (backward lookup along
    the flow, which is a fine approximation for the few pixels a frame moves)."""
    if flow is None:
        return mask
    h, w = mask.shape
    x, y = grid if grid is not None else np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    f = flow.astype(np.float32, copy=False)
    out = cv2.remap(mask.astype(np.uint8), x - f[..., 0], y - f[..., 1], cv2.INTER_NEAREST,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 1.0


class MaskTracker:
    def __init__(self, keep_iou: float = 0.3, switch_frames: int = 2, min_area: float = 0.002):
        self.keep_iou, self.switch_frames, self.min_area = keep_iou, switch_frames, min_area
        self.reset()

    def reset(self) -> None:
        self.track: int | None = None
        self._next = 0
        self._ref: np.ndarray | None = None  # the track's last accepted mask, carried by the flow since
        self._seen: np.ndarray | None = None  # the same mask where it was seen
        self._gap = False  # a near-empty frame came since then
        self._candidate: np.ndarray | None = None  # the last mask that did not match it
        self._misses = 0
        self._grid: tuple[np.ndarray, np.ndarray] | None = None

    def update(self, prob: np.ndarray, flow: np.ndarray | None) -> int | None:
        """Mask probabilities of this frame, flow from the previous frame -> track id (None: none yet)."""
        m = np.asarray(prob) >= 0.5
        if flow is not None and (self._grid is None or self._grid[0].shape != m.shape):
            h, w = m.shape
            self._grid = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        # carried along every frame, empty ones too: after a few frames without a mask the
        # building has moved on in the image, and a reference left behind would miss it
        if self._ref is not None:
            self._ref = warp(self._ref, flow, self._grid)
        if self._candidate is not None:
            self._candidate = warp(self._candidate, flow, self._grid)
        if m.mean() < self.min_area:
            self._gap = self._ref is not None
            return self.track
        if self._ref is None:
            return self._start(m)
        # after a gap: where it was last seen
        back = self._gap and self._seen is not None and iou(self._seen, m) >= self.keep_iou
        if back or iou(self._ref, m) >= self.keep_iou:
            self._ref = self._seen = m
            self._candidate, self._misses, self._gap = None, 0, False
            return self.track
        if self._candidate is not None and iou(self._candidate, m) >= self.keep_iou:
            self._misses += 1
        else:
            self._misses = 1
        self._candidate = m
        if self._misses >= self.switch_frames:
            return self._start(m)
        return self.track

    def _start(self, m: np.ndarray) -> int:
        self.track, self._next = self._next, self._next + 1
        self._ref = self._seen = m
        self._candidate, self._misses, self._gap = None, 0, False
        return self.track

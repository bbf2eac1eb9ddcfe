"""Dense optical flow between consecutive frames with OpenCV DIS (fast on two CPU cores).

`scale` < 1 runs DIS on a smaller image and upsamples the field (values scaled back to camera
pixels): DIS's cost grows with the pixel count, and control's flow depth is a coarse cue.
"""
from __future__ import annotations

import cv2
import numpy as np

PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
           "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


class FlowEstimator:
    def __init__(self, preset: str = "medium", scale: float = 1.0):
        if preset not in PRESETS:
            raise ValueError(f"flow preset must be one of {sorted(PRESETS)}, got {preset!r}")
        if not 0.1 <= float(scale) <= 1.0:
            raise ValueError(f"flow scale must be in [0.1, 1], got {scale!r}")
        self._dis = cv2.DISOpticalFlow_create(PRESETS[preset])  # type: ignore[attr-defined]  # not in cv2's stubs
        self.scale = float(scale)
        self._prev: np.ndarray | None = None

    def reset(self) -> None:
        self._prev = None

    def __call__(self, rgb: np.ndarray) -> np.ndarray | None:
        """Flow (h, w, 2) float32 from the previous frame to this one, px; None for the first frame."""
        h, w = rgb.shape[:2]
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if self.scale < 1.0:
            gray = cv2.resize(gray, (max(8, round(w * self.scale)), max(8, round(h * self.scale))),
                              interpolation=cv2.INTER_AREA)
        prev, self._prev = self._prev, gray
        if prev is None or prev.shape != gray.shape:
            return None
        flow = self._dis.calc(prev, gray, None)
        if self.scale < 1.0:
            sx, sy = w / gray.shape[1], h / gray.shape[0]
            flow = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR)
            flow[..., 0] *= sx
            flow[..., 1] *= sy
        return flow

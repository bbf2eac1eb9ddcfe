"""Dense optical flow between consecutive frames with OpenCV DIS (fast on two CPU cores)."""
from __future__ import annotations

import cv2
import numpy as np

PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
           "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


class FlowEstimator:
    def __init__(self, preset: str = "medium"):
        if preset not in PRESETS:
            raise ValueError(f"flow preset must be one of {sorted(PRESETS)}, got {preset!r}")
        self._dis = cv2.DISOpticalFlow_create(PRESETS[preset])
        self._prev: np.ndarray | None = None

    def reset(self) -> None:
        self._prev = None

    def __call__(self, rgb: np.ndarray) -> np.ndarray | None:
        """Flow (h, w, 2) float32 from the previous frame to this one, px; None for the first frame."""
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        prev, self._prev = self._prev, gray
        if prev is None or prev.shape != gray.shape:
            return None
        return self._dis.calc(prev, gray, None)

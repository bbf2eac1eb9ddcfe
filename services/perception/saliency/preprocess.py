"""Frame -> network input, shared by training and both runtimes; torch-free so the ONNX runtime
on the vehicle needs only numpy and OpenCV."""
from __future__ import annotations

import cv2
import numpy as np


def to_input(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """uint8/float RGB frame -> float32 RGB 0..255 at the model input size (w, h)."""
    interp = cv2.INTER_AREA if rgb.shape[1] > size[0] else cv2.INTER_LINEAR  # area: no aliasing when shrinking
    return cv2.resize(rgb, size, interpolation=interp).astype(np.float32)


def to_batch(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """-> (1, 3, h, w) float32 RGB in [0, 1]: what BASNetLite.predict takes."""
    return np.ascontiguousarray(to_input(rgb, size).transpose(2, 0, 1)[None] / np.float32(255.0))

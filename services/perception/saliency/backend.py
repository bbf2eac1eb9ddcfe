"""The learned mask backend: the same call as masks.OracleMask, but from the image alone."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from common.messages import half
from services.perception.saliency import check_threads
from services.perception.saliency.dataset import to_input
from services.perception.saliency.train import load_model


class SaliencyMask:
    """BASNetLite on the camera frame -> Building-of-Concern probability at the frame's size.

    Distance and track id are None: the network sees neither. The perception node gives the
    mask its identity from overlap along the optical flow (services/perception/track.py), and
    control estimates the distance from flow depth.
    """
    needs_truth = False
    source = "learned"

    def __init__(self, model_path: str | Path, threads: int = 1, fuse: bool = True):
        # torch's thread count is per process: the perception service owns its process
        check_threads(threads)
        torch.set_num_threads(int(threads))
        self.model, self.cfg = load_model(model_path)
        if fuse:
            self.model.fuse()  # same output to ~1e-6, one layer fewer per convolution
        self.size = tuple(self.cfg["input_size"])

    def probability(self, rgb: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 RGB -> (h, w) float32 probabilities (resize in, network, resize out)."""
        x = torch.from_numpy(to_input(rgb, self.size).transpose(2, 0, 1) / 255.0).float()[None]
        p = self.model.predict(x)[0, 0].numpy()
        return cv2.resize(p, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_LINEAR)

    def __call__(self, rgb: np.ndarray, position_enu: np.ndarray, yaw_enu: float, labels: np.ndarray | None
                 ) -> tuple[np.ndarray, None, None]:
        return half(np.clip(self.probability(rgb), 0.0, 1.0)), None, None

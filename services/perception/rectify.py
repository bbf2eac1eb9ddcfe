"""A body-mounted camera's frame warped to a virtual level camera at the same place and heading.

A multirotor pitches and rolls to accelerate and against wind; a camera bolted to it sees the
horizon move and tilt. The mask network learnt level views (with a little roll), and flow between
two tilted frames holds their roll and pitch change, which parallax would read as depth. A pure
rotation about the camera centre is a homography, H = K R K^-1 with R turning virtual-camera rays
into real-camera rays, so the level view is one warp per frame: the flow between two rectified
frames keeps only the translation and the change of heading (which control derotates with the
measured yaw rate). Pixels the real camera did not see are flagged invalid: the mask is zero
there and the flow is zero where either frame was invalid.
"""
from __future__ import annotations

import cv2
import numpy as np

from common.camera import Intrinsics
from common.geometry import camera_rotation_world

NEGLIGIBLE_RAD = 1e-6  # below this the warp is the identity: a level camera's frame passes untouched


class Rectifier:
    def __init__(self, intr: Intrinsics, up_tilt_rad: float = 0.0):
        self.intr, self.up_tilt = intr, float(up_tilt_rad)
        # OpenCV's pixel (0, 0) is the first pixel's centre; our projection puts it at (0.5, 0.5)
        self._K = np.array([[intr.fx, 0.0, intr.cx - 0.5], [0.0, intr.fy, intr.cy - 0.5], [0.0, 0.0, 1.0]])
        self._Kinv = np.linalg.inv(self._K)

    def homography(self, roll: float, pitch: float) -> np.ndarray | None:
        """Virtual level pixel -> real pixel (OpenCV coordinates), None when it is the identity."""
        if max(abs(roll), abs(pitch), abs(self.up_tilt)) < NEGLIGIBLE_RAD:
            return None
        real = camera_rotation_world(0.0, roll, pitch, self.up_tilt)
        level = camera_rotation_world(0.0)
        return self._K @ (real.T @ level) @ self._Kinv

    def warp(self, img: np.ndarray, H: np.ndarray | None, nearest: bool = False) -> np.ndarray:
        """The level view of img (replicated at the borders: the network sees no black wedge)."""
        if H is None:
            return img
        flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) | cv2.WARP_INVERSE_MAP
        return cv2.warpPerspective(img, H, (self.intr.w, self.intr.h), flags=flags, borderMode=cv2.BORDER_REPLICATE)

    def depth(self, depth: np.ndarray, roll: float, pitch: float) -> np.ndarray:
        """A depth image (metres along the real optical axis) as the level camera would see it: each
        level pixel's point, looked up in the real image, measured along the level axis
        (z_level = z_real / (the level ray turned into the real camera)_z)."""
        H = self.homography(roll, pitch)
        if H is None:
            return depth
        real = camera_rotation_world(0.0, roll, pitch, self.up_tilt)
        ray_z = (real.T @ camera_rotation_world(0.0))[2]  # the real z of the level ray (x, y, 1)
        x, y = self.intr.normalized_grid()
        z = ray_z[0] * x + ray_z[1] * y + ray_z[2]
        return self.warp(depth, H, nearest=True) / np.maximum(z, 1e-6).astype(depth.dtype)

    def valid(self, H: np.ndarray | None) -> np.ndarray | None:
        """(h, w) bool: pixels of the level view the real camera saw; None when all are."""
        if H is None:
            return None
        ones = np.ones((self.intr.h, self.intr.w), np.uint8)
        return cv2.warpPerspective(ones, H, (self.intr.w, self.intr.h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)

"""Pinhole camera model shared by the sim (rendering) and control (interaction matrix).

Camera frame: x right, y down, z forward (optical axis). Pixel (row i, column j) has its
centre at u = j + 0.5, v = i + 0.5; a camera-frame point (X, Y, Z) projects to
u = fx X / Z + cx, v = fy Y / Z + cy, with cx = w / 2 and cy = h / 2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    w: int
    h: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_hfov(cls, w: int, h: int, hfov_deg: float) -> Intrinsics:
        fx = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(w=w, h=h, fx=fx, fy=fx, cx=w / 2.0, cy=h / 2.0)

    @property
    def vfov_deg(self) -> float:
        """Vertical FOV: what pybullet's computeProjectionMatrixFOV expects."""
        return math.degrees(2.0 * math.atan((self.h / 2.0) / self.fy))

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points -> (..., 2) pixel coordinates (u, v)."""
        p = np.asarray(p_cam, dtype=np.float64)
        z = p[..., 2]
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], axis=-1)

    def normalized_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image coordinates (x, y) of every pixel centre, each (h, w) float32."""
        u = np.arange(self.w, dtype=np.float32) + 0.5
        v = np.arange(self.h, dtype=np.float32) + 0.5
        x = (u - self.cx) / self.fx
        y = (v - self.cy) / self.fy
        return (np.broadcast_to(x[None, :], (self.h, self.w)).copy(),
                np.broadcast_to(y[:, None], (self.h, self.w)).copy())


class CalibrationError(ValueError):
    """A calibration file that cannot be used; the message names the file and what is wrong."""


DISTORTION_MODELS = ("plumb_bob", "rational_polynomial")  # ROS's names for OpenCV's own model


def _fs_value(n):
    if n.isMap():  # !!opencv-matrix
        return n.mat()
    if n.isSeq():
        return [n.at(i).real() for i in range(n.size())]
    return n.string() if n.isString() else n.real()


def load_calibration(path) -> tuple[Intrinsics, np.ndarray, tuple[int, int]]:
    """Pinhole calibration from a ROS camera_calibration YAML or an OpenCV FileStorage file (YAML
    `%YAML:1.0` with `!!opencv-matrix`, or XML) -> (intrinsics, distortion coefficients in OpenCV
    order, (w, h) the calibration was made at).

    Both formats put pixel centres at integer coordinates, this module at +0.5: cx and cy gain half
    a pixel (a centred 320x240 camera is cx = 159.5, cy = 119.5 in the file).
    """
    import cv2
    import yaml

    def fail(why: str) -> NoReturn:
        raise CalibrationError(f"calibration {path}: {why}")

    try:
        text = Path(path).read_text(errors="replace")
    except OSError as e:
        fail(e.strerror or str(e))
    if text.lstrip().startswith(("%YAML:", "<?xml")) or "!!opencv-matrix" in text:
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except cv2.error as e:
            fail(f"not an OpenCV FileStorage file ({e.err})")
        cal: dict[str, Any] = {k: _fs_value(fs.getNode(k)) for k in fs.root().keys()}
        fs.release()
    else:
        try:
            cal = yaml.safe_load(text)
        except yaml.YAMLError as e:
            fail(f"not YAML ({str(e).splitlines()[0]})")
        if not isinstance(cal, dict):
            fail("top level must be a mapping")
        for name in ("camera_matrix", "distortion_coefficients"):
            if isinstance(cal.get(name), dict):  # ROS: {rows, cols, data}
                m = cal[name]
                try:
                    cal[name] = np.asarray(m["data"], np.float64).reshape(int(m["rows"]), int(m["cols"]))
                except (KeyError, TypeError, ValueError) as e:
                    fail(f"{name} must be {{rows, cols, data}} with rows x cols numbers ({e})")
    missing = [k for k in ("image_width", "image_height", "camera_matrix") if cal.get(k) is None]
    if missing:
        fail(f"missing {', '.join(missing)}")
    model = cal.get("distortion_model") or "plumb_bob"
    if model not in DISTORTION_MODELS:
        fail(f"distortion_model {model!r} is not supported (only {', '.join(DISTORTION_MODELS)})")
    try:
        w, h = int(cal["image_width"]), int(cal["image_height"])
        k = np.asarray(cal["camera_matrix"], np.float64)
        raw = cal.get("distortion_coefficients")
        d = np.asarray([] if raw is None else raw, np.float64).ravel()
    except (TypeError, ValueError) as e:
        fail(f"unreadable value ({e})")
    if w <= 0 or h <= 0:
        fail(f"image size {w}x{h} must be positive")
    if k.shape != (3, 3) or not np.isfinite(k).all() or k[0, 0] <= 0 or k[1, 1] <= 0:
        fail(f"camera_matrix must be a finite 3x3 matrix with positive fx, fy, got {k.tolist()}")
    if d.size not in (0, 4, 5, 8, 12, 14) or not np.isfinite(d).all():
        fail(f"distortion_coefficients must be 0, 4, 5, 8, 12 or 14 finite numbers, got {d.tolist()}")
    intr = Intrinsics(w=w, h=h, fx=float(k[0, 0]), fy=float(k[1, 1]), cx=float(k[0, 2]) + 0.5,
                      cy=float(k[1, 2]) + 0.5)
    return intr, d, (w, h)

"""Forward camera: TinyRenderer RGB, metric depth and building labels from a World.

The camera looks along the body's forward axis, turned by its roll and pitch and its fixed up-tilt
(common.geometry.camera_rotation_world; all zero: a level camera along the heading), so pixels
follow common.camera.Intrinsics.project exactly: tests/unit/sim_bridge/test_sim_core.py checks
marker positions to ~1 px at several attitudes and depth against a wall. The sky is painted by
each pixel's elevation, which for a level camera is a function of the row only.
"""
from __future__ import annotations

import math

import numpy as np

from common.camera import Intrinsics
from common.geometry import camera_rotation_world
from sim_bridge.pybullet_quiet import p

# Shading: strong ambient so no face goes black, diffuse so faces of a box differ.
LIGHT = dict(lightDirection=[0.45, 0.75, 1.0], lightColor=[1.0, 1.0, 1.0], lightDistance=1000.0,
             lightAmbientCoeff=0.55, lightDiffuseCoeff=0.5, lightSpecularCoeff=0.0, shadow=0)


class Camera:
    def __init__(self, intr: Intrinsics, near: float = 0.1, far: float = 400.0, light: dict | None = None):
        # pybullet's projection is symmetric: the principal point must be the image centre.
        if abs(intr.cx - intr.w / 2.0) > 1e-6 or abs(intr.cy - intr.h / 2.0) > 1e-6:
            raise ValueError("Camera: pybullet needs cx = w/2 and cy = h/2")
        self.intr = intr
        self.light = dict(LIGHT if light is None else light)  # the saliency data varies it per scene
        self.near, self.far = float(near), float(far)
        # computeProjectionMatrixFOV takes the VERTICAL fov; aspect = w/h * fy/fx makes the
        # horizontal focal length come out as fx even for non-square pixels.
        aspect = (intr.w / intr.h) * (intr.fy / intr.fx)
        proj = list(p.computeProjectionMatrixFOV(intr.vfov_deg, aspect, self.near, self.far))
        # TinyRenderer samples pixel (i, j) at u = j, v = i + 1 instead of the pixel centre
        # (measured: markers land +0.5 px right, -0.5 px up). Shift NDC by -1/w and -1/h
        # (column-major: entries (0, 2) and (1, 2) multiply z_eye, and w_clip = -z_eye).
        proj[8] += 1.0 / intr.w
        proj[9] += 1.0 / intr.h
        self.proj = proj
        self._rays = np.stack([*intr.normalized_grid(), np.ones((intr.h, intr.w))], axis=-1)  # (h, w, 3)
        self._sky_level = None  # (h, w, 3) sky image of a level camera, built on the first render

    def view_matrix(self, pos_enu, yaw_enu: float, roll: float = 0.0, pitch: float = 0.0, up_tilt: float = 0.0):
        eye = np.asarray(pos_enu, dtype=np.float64)[:3]
        if roll == pitch == up_tilt == 0.0:  # the level camera's exact matrix, as before attitude existed
            target = [eye[0] + math.cos(yaw_enu), eye[1] + math.sin(yaw_enu), eye[2]]
            return p.computeViewMatrix(eye.tolist(), target, [0.0, 0.0, 1.0])
        R = camera_rotation_world(yaw_enu, roll, pitch, up_tilt)
        return p.computeViewMatrix(eye.tolist(), (eye + R[:, 2]).tolist(), (-R[:, 1]).tolist())

    def _sky(self, world, yaw_enu: float, roll: float, pitch: float, up_tilt: float) -> np.ndarray:
        if roll == pitch == up_tilt == 0.0:
            if self._sky_level is None:
                v = np.arange(self.intr.h, dtype=np.float64)[:, None] + 0.5
                elev = np.arctan2(self.intr.cy - v, self.intr.fy)  # (h, 1): the row alone decides
                self._sky_level = np.ascontiguousarray(np.broadcast_to(world.sky_rgb(elev), self._rays.shape))
            return self._sky_level
        d = self._rays @ camera_rotation_world(yaw_enu, roll, pitch, up_tilt).T
        return world.sky_rgb(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))

    def render(self, world, pos_enu, yaw_enu: float, roll: float = 0.0, pitch: float = 0.0,
               up_tilt: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """-> rgb uint8 (h, w, 3), depth float32 (h, w) metres along the optical axis (far for sky),
        labels uint16 (h, w) (0 = not a building, i + 1 = scene.buildings[i]). roll, pitch: the body's
        (FRD sense, rad); up_tilt: the camera's on the body."""
        w, h = self.intr.w, self.intr.h
        _, _, rgba, depth, seg = p.getCameraImage(
            w, h, self.view_matrix(pos_enu, yaw_enu, roll, pitch, up_tilt), self.proj,
            renderer=p.ER_TINY_RENDERER, physicsClientId=world.client, **self.light)
        rgb = np.ascontiguousarray(np.asarray(rgba, np.uint8).reshape(h, w, 4)[:, :, :3])
        d = np.asarray(depth, np.float64).reshape(h, w)  # float64: f - (f - n) d cancels near d = 1
        seg = np.asarray(seg, np.int32).reshape(h, w)
        n, f = self.near, self.far
        depth_m = (f * n / (f - (f - n) * d)).astype(np.float32)
        sky = seg < 0
        np.copyto(rgb, self._sky(world, yaw_enu, roll, pitch, up_tilt), where=sky[..., None])
        depth_m[sky] = f
        return rgb, depth_m, world.building_label_image(seg)


def stereo_depth(depth_m: np.ndarray, rng: np.random.Generator, decimate: int = 4, noise: float = 0.01,
                 max_range: float = 10.0) -> np.ndarray:
    """A stereo depth sensor made from the rendered depth, not ground truth: decimated, with noise
    growing as z^2 (disparity error), and nothing beyond its range (reported as the range)."""
    k = max(1, int(decimate))
    d = depth_m[k // 2::k, k // 2::k].astype(np.float64)
    noisy = d + rng.normal(0.0, 1.0, d.shape) * noise * d * d
    # beyond range there is no match at all: the sensor reports its range, not a noisy guess
    # >= 0.1: no subnormals
    return np.where(d >= max_range, max_range, np.clip(noisy, 0.1, max_range)).astype(np.float16)

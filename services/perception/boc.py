"""The Building-of-Concern rule: the building the vehicle would hit first on its current course.

A bundle of rays parallel to the optical axis fills a corridor of +-half_width sideways and
+-half_height vertically around the camera, up to max_range; the building any ray hits first
is the BoC. Used for oracle masks and, later, as training labels. Buildings are boxes:
rows [cx, cy, sx, sy, height, yaw_enu_rad] standing on z = 0 (ENU). Pure numpy.
"""
from __future__ import annotations

import math

import numpy as np

from common.geometry import box_signed_distance


def corridor_rays(position: np.ndarray, yaw_enu: float, half_width: float, half_height: float,
                  n_lat: int = 9, n_vert: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Origins (n, 3) of the parallel corridor rays and their common unit direction (3,)."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    fwd = np.array([c, s, 0.0])
    right = np.array([s, -c, 0.0])
    lat = np.linspace(-half_width, half_width, n_lat)
    vert = np.linspace(-half_height, half_height, n_vert)
    a, b = np.meshgrid(lat, vert, indexing="ij")
    origins = np.asarray(position, float)[None, :] + a.reshape(-1, 1) * right + b.reshape(-1, 1) * np.array([0, 0, 1.0])
    return origins, fwd


def ray_box_distances(origins: np.ndarray, direction: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Entry distance of each ray into each box, (n_rays, n_boxes), inf where it misses. `direction`
    is one unit vector (3,) for all origins, or one per ray (n_rays, 3) from one origin or each.

    Slab test in each box's own frame (yaw about its centre). A ray starting inside a box
    enters at distance 0: the vehicle is already in it.
    """
    if len(boxes) == 0:
        return np.full((len(origins), 0), np.inf)
    cx, cy, sx, sy, h, yaw = (boxes[:, k] for k in range(6))
    cos, sin = np.cos(yaw), np.sin(yaw)
    # box-local coordinates: rotate by -yaw around the centre
    dx = origins[:, 0:1] - cx
    dy = origins[:, 1:2] - cy
    lo = np.stack([cos * dx + sin * dy, -sin * dx + cos * dy, np.broadcast_to(origins[:, 2:3], dx.shape)], -1)
    d = np.atleast_2d(np.asarray(direction, float))[:, None, :]  # (1 or n_rays, 1, 3)
    ld = np.stack(np.broadcast_arrays(cos * d[..., 0] + sin * d[..., 1], -sin * d[..., 0] + cos * d[..., 1],
                                      d[..., 2]), -1)
    bmin = np.stack([-sx / 2, -sy / 2, np.zeros_like(h)], -1)[None]
    bmax = np.stack([sx / 2, sy / 2, h], -1)[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / ld
        t1 = (bmin - lo) * inv
        t2 = (bmax - lo) * inv
    # a ray parallel to a slab is inside it for all t or never
    parallel = ld == 0
    inside = (lo >= bmin) & (lo <= bmax)
    tmin = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    t_enter = tmin.max(-1)
    t_exit = tmax.min(-1)
    hit = (t_enter <= t_exit) & (t_exit >= 0)
    return np.where(hit, np.maximum(t_enter, 0.0), np.inf)


def building_of_concern(position: np.ndarray, yaw_enu: float, boxes: np.ndarray, half_width: float = 4.0,
                        half_height: float = 3.0, max_range: float = 80.0) -> tuple[int | None, float | None]:
    """(index of the BoC in `boxes`, distance along the heading to its first hit) or (None, None)."""
    origins, direction = corridor_rays(position, yaw_enu, half_width, half_height)
    d = ray_box_distances(origins, direction, np.asarray(boxes, float).reshape(-1, 6))
    if d.size == 0:
        return None, None
    first = d.min(axis=0)  # per box
    idx = int(np.argmin(first))
    if not first[idx] <= max_range:
        return None, None
    return idx, float(first[idx])


def seen_depth(position: np.ndarray, yaw_enu: float, box: np.ndarray, tans: np.ndarray) -> float | None:
    """Forward depth (m, along the heading) of the nearest point of `box` on the level rays at the
    camera's height through image columns of horizontal tangent `tans` (right positive), or None
    where none of them hits it (a building lower than the camera)."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    t = np.asarray(tans, float)
    n = np.hypot(1.0, t)
    directions = np.stack([c + t * s, s - t * c, np.zeros_like(t)], -1) / n[:, None]
    hit = ray_box_distances(np.asarray(position, float)[None, :], directions, np.asarray(box, float).reshape(1, 6))
    z = hit[:, 0] / n
    return float(z.min()) if np.isfinite(z).any() else None


def boc_mask(labels: np.ndarray, index: int | None) -> np.ndarray:
    """uint8 0/255 mask of the BoC's pixels in a label image (0 = no building, i + 1 = building i)."""
    if index is None:
        return np.zeros(labels.shape, np.uint8)
    return np.where(labels == index + 1, 255, 0).astype(np.uint8)


def box_distance(position: np.ndarray, box: np.ndarray) -> float:
    """Euclidean distance from a point to a box row [cx, cy, sx, sy, height, yaw] (0 inside)."""
    return max(0.0, float(box_signed_distance(position, box[0:2], box[2:5], float(box[5]))))

"""Frames and conversions — the one place where conventions meet.

World: ENU (x east, y north, z up), metres; yaw counter-clockwise from +x, radians.
Body commands: FRD (x forward, y right, z down); yaw rate positive = turning right
(clockwise seen from above), i.e. yaw_rate_frd = -d(yaw_enu)/dt.
Camera: x right, y down, z forward (see common.camera); it looks along the body heading.
Altitudes in GpsFix / Goal: metres above mean sea level; the scene origin is at z = 0.
NED (MAVLink) converts here and nowhere else.
"""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

EARTH_RADIUS_M = 6378137.0  # WGS84 semi-major axis; local tangent plane is enough at city scale


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def body_frd_to_enu(vx: float, vy: float, vz: float, yaw_enu: float) -> np.ndarray:
    """Body FRD velocity at heading yaw_enu -> world ENU velocity."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    # forward = (c, s), right = (s, -c) in ENU; down = -up
    return np.array([vx * c + vy * s, vx * s - vy * c, -vz])


def enu_to_body_frd(v_enu: np.ndarray, yaw_enu: float) -> np.ndarray:
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    e, n, u = float(v_enu[0]), float(v_enu[1]), float(v_enu[2])
    return np.array([e * c + n * s, e * s - n * c, -u])


def enu_to_ned(v: npt.ArrayLike) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return np.array([v[1], v[0], -v[2]])


ned_to_enu = enu_to_ned  # the swap is its own inverse


def yaw_enu_to_ned(yaw_enu: float) -> float:
    """ENU yaw (CCW from east) -> NED heading (CW from north)."""
    return wrap_pi(math.pi / 2.0 - yaw_enu)


yaw_ned_to_enu = yaw_enu_to_ned  # reflection about the NE diagonal: its own inverse


def enu_to_geodetic(p_enu: np.ndarray, lat0: float, lon0: float, alt0: float) -> tuple[float, float, float]:
    """Local ENU metres -> (lat deg, lon deg, alt m AMSL); flat-earth tangent plane."""
    e, n, u = float(p_enu[0]), float(p_enu[1]), float(p_enu[2])
    lat = lat0 + math.degrees(n / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 + u


def geodetic_to_enu(lat: float, lon: float, alt: float, lat0: float, lon0: float, alt0: float) -> np.ndarray:
    n = math.radians(lat - lat0) * EARTH_RADIUS_M
    e = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return np.array([e, n, alt - alt0])


def cross3(a, b) -> np.ndarray:
    """a x b for two 3-vectors: np.cross costs ~20 us a call in its axis handling, and the rigid
    airframe takes four per physics step."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def body_rotation_world(roll: float, pitch: float, yaw_enu: float) -> np.ndarray:
    """Rotation whose columns are the body's forward, left and up axes in ENU.

    roll and pitch in the FRD sense of common.messages.Attitude (roll + = right side down,
    pitch + = nose up), applied yaw, then pitch, then roll (aerospace Z-Y-X order)."""
    cy, sy = math.cos(yaw_enu), math.sin(yaw_enu)
    cp, sp = math.cos(-pitch), math.sin(-pitch)  # about the left axis, + is nose down
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def attitude_of(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw_enu) of a body rotation (body_rotation_world's inverse)."""
    pitch = math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    return math.atan2(float(R[2, 1]), float(R[2, 2])), pitch, math.atan2(float(R[1, 0]), float(R[0, 0]))


def camera_rotation_world(yaw_enu: float, roll: float = 0.0, pitch: float = 0.0, up_tilt: float = 0.0) -> np.ndarray:
    """Rotation whose columns are the camera axes (x right, y down, z forward) in ENU.

    The camera sits on the body looking forward, tilted up by up_tilt (rad) about the body's
    right axis; roll = pitch = up_tilt = 0 is a level camera along the heading."""
    b = body_rotation_world(roll, pitch, yaw_enu)
    fwd, left, up = b[:, 0], b[:, 1], b[:, 2]
    c, s = math.cos(up_tilt), math.sin(up_tilt)
    return np.stack([-left, -(c * up - s * fwd), c * fwd + s * up], axis=1)


def world_to_camera(p_world: np.ndarray, cam_pos: np.ndarray, yaw_enu: float, roll: float = 0.0,
                    pitch: float = 0.0, up_tilt: float = 0.0) -> np.ndarray:
    R = camera_rotation_world(yaw_enu, roll, pitch, up_tilt)
    return (np.asarray(p_world, dtype=np.float64) - np.asarray(cam_pos, dtype=np.float64)) @ R


def box_signed_distance(p: np.ndarray, center_xy, size, yaw_enu: float) -> np.ndarray:
    """Exact signed distance from point(s) (..., 3) to a building box (negative inside).

    The box stands on z = 0: footprint centre `center_xy`, extents `size` = (sx, sy, height) on
    its own axes, turned by yaw_enu. In the box frame it is axis-aligned, so the outside distance
    is the norm of how far each coordinate exceeds its half-extent.
    """
    p = np.asarray(p, dtype=np.float64)
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    dx, dy = p[..., 0] - center_xy[0], p[..., 1] - center_xy[1]
    half = np.array([size[0] / 2.0, size[1] / 2.0, size[2] / 2.0])
    q = np.stack([c * dx + s * dy, -s * dx + c * dy, p[..., 2] - half[2]], axis=-1)
    d = np.abs(q) - half
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(np.max(d, axis=-1), 0.0)

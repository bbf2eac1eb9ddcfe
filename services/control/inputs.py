"""Control's inputs as the policy sees them: messages -> Observation, no transport.

Shared by the control service and the offline tools that replay what it saw, so both build
exactly the same Observation.
"""
from __future__ import annotations

import math

import numpy as np

from common.geometry import geodetic_to_enu, ned_to_enu, wrap_pi
from common.messages import DEFAULT_GOAL_RADIUS_M, Attitude, FlowField, Goal, GpsFix, Mask
from common.samples import attitude_at
from services.control.observation import Observation

# The policy works in pixels per POLICY_DT_S whatever the camera rate: flow is rescaled to it and
# L(Z) v is scaled by it, so Λ, μ and the CEM's tuning mean the same at 10, 20 and 30 Hz.
POLICY_DT_S = 0.1


def flow_factor(flow_hw, camera_hw) -> int | None:
    """k when the flow field is the camera image decimated k times (k = 1: full size), else None."""
    (fh, fw), (h, w) = flow_hw, camera_hw
    k = h // fh if fh else 0
    return k if k >= 1 and (fh * k, fw * k) == (h, w) else None


def flow_per_period(flow: FlowField, attitudes, dt: float, camera_hw, max_s: float = 0.3
                    ) -> tuple[np.ndarray | None, float | None]:
    """Flow rescaled to `dt` at the camera's size, and the yaw rate (FRD) that takes its rotation out.

    A flow can span several camera periods (perception skipped frames) or a fraction of dt (a fast
    camera); the first frame has no flow at all (prev_seq < 0) and must not read as "nothing
    moves". A decimated field (perception.flow_decimate) is repeated over its blocks.

    The yaw rate is the heading's change between the flow's two frames (attitudes: a History of
    Attitude; each end the last sample at or before it, carried forward at most max_s) over the
    flow's dt_s, not the body's mean yaw rate: perception's views are level, so the rotation between
    them is the change of heading alone, which a pitched or rolled body's z rate is not; and the
    flow is rescaled by dt / dt_s, so the rotation it holds is the heading change times that, right
    whatever error the frames' stamps carry, where a mean rate times dt is off by the stamps' error
    (in a real-time flight the two differed by up to 0.29 rad/s, about nine times the parallax,
    v / Z, of the tower 17 m ahead at 0.57 m/s).
    None when either end has no attitude.
    """
    if flow.prev_seq < 0 or flow.dt_s <= 0:
        return None, None
    end = flow.shown_ns  # the views' instants: [stamp - dt_s, stamp] is a render's time late, and in a gust
    # the heading's change over that interval was not the flow's (flank bands read p90 7-12 sigmas off, docs/world.md)
    start = end - int(round(flow.dt_s * 1e9))
    a0, a1 = attitudes.at(start), attitudes.at(end)
    yaw = None
    if a0 is not None and a1 is not None:
        turned = wrap_pi(attitude_at(a1, end, max_s).yaw_enu_rad - attitude_at(a0, start, max_s).yaw_enu_rad)
        yaw = -turned / flow.dt_s  # ENU yaw grows turning left; FRD yaw rate is positive turning right
    data = flow.data.astype(np.float32) * np.float32(dt / flow.dt_s)
    k = flow_factor(data.shape[:2], camera_hw)
    if k is not None and k > 1:
        data = np.repeat(np.repeat(data, k, axis=0), k, axis=1)
    return data, yaw


def home_of(fix: GpsFix) -> tuple[float, float, float]:
    """(lat, lon, alt AMSL) of home: the ground below this fix when the fix says how high above home
    it is (the sim's and an autopilot's do), else the fix itself (a vehicle standing at home)."""
    ground = fix.alt_amsl - fix.relative_alt_m if fix.relative_alt_m is not None else fix.alt_amsl
    return fix.lat_deg, fix.lon_deg, ground


def goal_beyond(goal: Goal, home, max_distance_m: float, min_altitude_m: float) -> str | None:
    """Why a goal is out of the mission's bounds around home, or None: farther than max_distance_m
    horizontally, or lower than min_altitude_m above home. A goal that passes goal_problem can still
    be 10 000 km away or underground: a faulty publisher (a zeroed altitude, a swapped lat/lon) is
    bounded here, whoever it is."""
    e, n, up = geodetic_to_enu(goal.lat_deg, goal.lon_deg, goal.alt_amsl, *home)
    d = math.hypot(e, n)
    if d > max_distance_m:
        return f"{d:.0f} m from home, farther than mission.max_goal_distance_m {max_distance_m:g} m"
    if up < min_altitude_m:
        return f"{up:.1f} m above home, lower than mission.min_altitude_m {min_altitude_m:g} m"
    return None


def observation(mask: Mask, flow_px, flow_yaw, gps: GpsFix, att: Attitude, goal: Goal | None, origin,
                last_command, depth_m=None, flow_dt_s: float | None = None) -> Observation:
    """origin: (lat, lon) of the local ENU frame, z = metres AMSL. flow_dt_s: the flow message's dt_s."""
    def enu(lat, lon, alt):
        return geodetic_to_enu(lat, lon, alt, origin[0], origin[1], 0.0)
    return Observation(mask=mask.probabilities(), flow=flow_px, flow_yaw_rate=flow_yaw, depth_m=depth_m,
                       boc_distance_m=mask.boc_distance_m, track_id=mask.track_id,
                       position_enu=enu(gps.lat_deg, gps.lon_deg, gps.alt_amsl), yaw_enu=att.yaw_enu_rad,
                       velocity_enu=ned_to_enu(gps.vel_ned),
                       goal_enu=None if goal is None else enu(goal.lat_deg, goal.lon_deg, goal.alt_amsl),
                       goal_radius=goal.radius_m if goal else DEFAULT_GOAL_RADIUS_M, last_command=last_command,
                       time_s=mask.header.stamp_ns * 1e-9,
                       flow_dt_s=flow_dt_s if flow_px is not None and (flow_dt_s or 0.0) > 0 else None)

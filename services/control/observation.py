"""What the controller sees of one camera frame, and what the Policy hands an avoidance law.

The Policy (services/control/policy.py) builds a law (services/control/laws/) once with a Setup,
and each frame turns the Observation into a Frame: the quantities its mode rules and the law both
read (body velocity, derotation yaw rate, altitude hold, the BoC's distance), worked out once. The
laws import this module and never the Policy, so the Policy can import them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.camera import Intrinsics
from common.geometry import enu_to_body_frd
from common.messages import DEFAULT_GOAL_RADIUS_M
from services.control.flow_depth import FlowDepth


@dataclass
class Observation:
    mask: np.ndarray | None  # (h, w) float32 in [0, 1], soft BoC mask
    flow: np.ndarray | None  # (h, w, 2) px/frame, previous -> this frame
    boc_distance_m: float | None
    track_id: int | None
    position_enu: np.ndarray  # (3,)
    yaw_enu: float
    velocity_enu: np.ndarray | None = None
    goal_enu: np.ndarray | None = None
    goal_radius: float = DEFAULT_GOAL_RADIUS_M
    last_command: np.ndarray | None = None  # (4,) FRD [vx, vy, vz, yaw_rate]
    flow_yaw_rate: float | None = None  # FRD rad/s: the heading's change over the flow interval, if known
    depth_m: np.ndarray | None = None  # short-range stereo depth (m), for depth_reactive only
    time_s: float | None = None  # the frame's stamp; None: one Policy dt per step
    flow_dt_s: float | None = None  # s the flow's two frames were apart (flow is rescaled to the Policy's dt)


def velocity_body(obs: Observation) -> np.ndarray:
    """(3,) body FRD velocity, m/s: the measured one, else the command in force, else at rest."""
    if obs.velocity_enu is not None:
        return enu_to_body_frd(np.asarray(obs.velocity_enu, dtype=np.float64), obs.yaw_enu)
    if obs.last_command is not None:
        return np.asarray(obs.last_command[:3], dtype=np.float64)
    return np.zeros(3)


@dataclass(frozen=True)
class Setup:
    """What a law is built with, fixed for a flight: the camera, the control period, and the
    Policy's settings that every law shares (control.policy.*)."""
    intr: Intrinsics
    dt: float  # s, the Policy's period (flow is in pixels per dt)
    R: np.ndarray  # (h, w, 2) radial flow at control.policy.lam
    grid: tuple[np.ndarray, np.ndarray]  # intr.normalized_grid()
    max_speed: np.ndarray  # (4,) float64 |vx|, |vy|, |vz| m/s, |yaw_rate| rad/s
    cruise_speed: float  # m/s
    avoid_alt_hold: float  # weight of the altitude hold added to an avoidance command
    distance_from_flow: bool  # the Policy estimates an unknown BoC distance from flow (then Frame.boc)
    depth: FlowDepth  # the Policy's: metric inverse depth from a frame's flow


@dataclass
class Frame:
    """One frame as the Policy saw it, for the law. Only a goal-seeking frame is one (no idle, no
    arrival), so the altitude hold and the heading error are always defined."""
    obs: Observation
    velocity: np.ndarray  # (3,) velocity_body(obs)
    yaw_rate: float  # FRD rad/s the vehicle turned at during the flow interval, for derotation
    vz_hold: float  # m/s, the altitude hold's P-term toward the goal's altitude
    heading_error: float  # rad, goal bearing - yaw (+ = goal to the left)
    centre_cov: float  # mean mask over the centre patch
    # (distance, sigma) m of the BoC: the mask's own distance, else (mask rules only) the flow estimate;
    # None while unknown
    boc: tuple[float, float] | None

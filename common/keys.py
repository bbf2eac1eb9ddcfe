"""Every Zenoh key expression of the system: `skyservo/<vehicle>/<service>/<topic>`.

`sensors` is whoever owns the hardware (sim_bridge in simulation, the camera driver and
vehicle_io on a real vehicle), so control never cares where GPS comes from. `sim_bridge/truth/*`
exists only in simulation and is read by evaluation and the oracle mask, never by control.
"""
from __future__ import annotations

ROOT = "skyservo"

TOPICS = {
    # sensors
    "image": "sensors/camera/image",
    "camera_info": "sensors/camera/info",
    "gps": "sensors/gps",
    "attitude": "sensors/attitude",
    "stereo_depth": "sensors/stereo_depth",  # short-range noisy depth sensor (the depth_reactive baseline)
    "clock": "sensors/clock",  # Header only: the sensor time base (sim time in lockstep)
    "vehicle_state": "sensors/state",  # the autopilot's position estimate (vehicle_io, MAVLink backend)
    # simulator ground truth (evaluation / oracle only)
    "odometry": "sim_bridge/truth/odometry",
    "depth": "sim_bridge/truth/depth",
    "labels": "sim_bridge/truth/labels",
    "scene": "sim_bridge/truth/scene",  # queryable: the scene's buildings, for the oracle
    "sim_event": "sim_bridge/event",
    # pipeline
    "mask": "perception/mask",
    "flow": "perception/flow",
    "command": "control/command",
    "setpoint": "vehicle_io/setpoint",  # clamped command forwarded to the vehicle backend
    "vehicle_status": "vehicle_io/status",
    "vehicle_request": "vehicle_io/request",  # engage / release, from the operator or the launcher
    "goal": "mission/goal",
    "launcher_event": "launcher/event",
}


def key(vehicle: str, topic: str) -> str:
    if topic not in TOPICS:
        raise KeyError(f"unknown topic {topic!r}; known: {sorted(TOPICS)}")
    return f"{ROOT}/{vehicle}/{TOPICS[topic]}"


def stats(vehicle: str, service: str) -> str:
    """Queryable of every service: its counters and stage timings."""
    return f"{ROOT}/{vehicle}/{service}/stats"


def alive(vehicle: str, service: str) -> str:
    return f"{ROOT}/{vehicle}/alive/{service}"


def alive_prefix(vehicle: str) -> str:
    return f"{ROOT}/{vehicle}/alive/*"

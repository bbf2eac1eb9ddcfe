"""Every topic of the system, one row each: its key below `skyservo/<vehicle>/`, the message it
carries, and the roles that may put, sub, serve or ask it.

The rest is read from these rows, so a new topic, use or type is one edit here and cannot drift:
the router's access control (common/acl.py, `skyservo secrets table`); the Bus, which refuses to
declare what its role may not, or to subscribe expecting another type (common/bus.py); and every
reader, which decodes a payload as its topic's type, never as the type the payload claims (the
recorder and live view, the studies, the flight report; replay names what it reads by key).

`sensors` is whoever owns the hardware (sim_bridge in simulation, the camera driver and vehicle_io on
a real vehicle), so control never cares where GPS comes from. `sim_bridge/truth/*` exists only in
simulation and is read by evaluation and the oracle mask, never by control.

Rights: put / sub: publish / subscribe; serve / ask: declare a queryable (and reply to its queries) /
query it. The READERS also subscribe to every topic of their vehicle: reading flies nothing. Besides
these rows every service serves its own `<service>/stats` (a Stats) and holds its `alive/<service>`
liveliness token, and the operator asks and watches them all (common/keys.py spells those keys,
common/acl.py grants them).
"""
from __future__ import annotations

from dataclasses import dataclass

from common.messages import (
    Attitude,
    CameraInfo,
    DepthImage,
    FlowField,
    Goal,
    GpsFix,
    Header,
    Image,
    LabelImage,
    Mask,
    Odometry,
    SceneInfo,
    SimEvent,
    VehicleRequest,
    VehicleState,
    VehicleStatus,
    VelocityCommand,
)

# operator: the launcher, mission, bench, goto, engage, health. recorder: `skyservo record` / `view` on a
# vehicle, may subscribe and nothing else (a recording box holds no right to fly). monitor: authenticates
# and may do nothing else (the router container's healthcheck: "does it answer?").
ROLES = ("sim_bridge", "camera", "perception", "control", "vehicle_io", "operator", "recorder", "monitor")
SERVICES = ("sim_bridge", "camera", "perception", "control", "vehicle_io")  # each serves its stats, holds its token
ROUTER = "router"  # serves <vehicle>/router/stats too: what it refused and denied (deploy/stack/zenoh_log.py)
OBSERVER = "operator"  # asks every service's stats, watches every token
READERS = ("operator", "recorder")  # may subscribe to every topic of their vehicle
VERBS = ("put", "sub", "serve", "ask")


@dataclass(frozen=True)
class Topic:
    key: str  # below skyservo/<vehicle>/
    type: type  # what its payloads are decoded as
    put: tuple[str, ...] = ()
    sub: tuple[str, ...] = ()  # besides the READERS
    serve: tuple[str, ...] = ()
    ask: tuple[str, ...] = ()


TOPICS = {
    # sensors
    "image": Topic("sensors/camera/image", Image, put=("sim_bridge", "camera"), sub=("perception",)),
    "camera_info": Topic("sensors/camera/info", CameraInfo, put=("sim_bridge", "camera"), sub=("control",)),
    "gps": Topic("sensors/gps", GpsFix, put=("sim_bridge", "vehicle_io"), sub=("control",)),
    "gps_raw": Topic("sensors/gps_raw", GpsFix, put=("sim_bridge",)),  # raw fixes beside the estimate, for recordings
    "attitude": Topic("sensors/attitude", Attitude, put=("sim_bridge", "vehicle_io"), sub=("control", "perception")),
    # a short-range noisy depth sensor (the depth_reactive baseline)
    "stereo_depth": Topic("sensors/stereo_depth", DepthImage, put=("sim_bridge",), sub=("control",)),
    # a bare Header: the sensor time base (sim time in lockstep)
    "clock": Topic("sensors/clock", Header, put=("sim_bridge", "camera"), sub=("control", "vehicle_io")),
    # the autopilot's position estimate (vehicle_io, MAVLink backend)
    "vehicle_state": Topic("sensors/state", VehicleState, put=("vehicle_io",)),
    # simulator ground truth (evaluation / oracle only)
    "odometry": Topic("sim_bridge/truth/odometry", Odometry, put=("sim_bridge",), sub=("perception",)),
    "depth": Topic("sim_bridge/truth/depth", DepthImage, put=("sim_bridge",)),
    "labels": Topic("sim_bridge/truth/labels", LabelImage, put=("sim_bridge",), sub=("perception",)),
    # asked, not published: the scene's buildings, for the oracle
    "scene": Topic("sim_bridge/truth/scene", SceneInfo, serve=("sim_bridge",), ask=("perception",)),
    "sim_event": Topic("sim_bridge/event", SimEvent, put=("sim_bridge",)),
    # pipeline
    "mask": Topic("perception/mask", Mask, put=("perception",), sub=("control",)),
    "flow": Topic("perception/flow", FlowField, put=("perception",), sub=("control",)),
    "command": Topic("control/command", VelocityCommand, put=("control",), sub=("vehicle_io",)),
    # the command, clamped, forwarded to the vehicle backend
    "setpoint": Topic("vehicle_io/setpoint", VelocityCommand, put=("vehicle_io",), sub=("sim_bridge",)),
    "vehicle_status": Topic("vehicle_io/status", VehicleStatus, put=("vehicle_io",)),
    # engage / release, from the operator or the launcher
    "vehicle_request": Topic("vehicle_io/request", VehicleRequest, put=("operator",), sub=("vehicle_io",)),
    # the operator's: put, and latched (served): a service that starts or restarts late asks for them
    "goal": Topic("mission/goal", Goal, put=("operator",), serve=("operator",), sub=("control",), ask=("control",)),
    "launcher_event": Topic("launcher/event", SimEvent, put=("operator",), serve=("operator",), sub=SERVICES,
                            ask=SERVICES),
}
BY_KEY = {t.key: name for name, t in TOPICS.items()}  # key below the vehicle -> topic name


def allowed(role: str, verb: str, topic: str) -> bool:
    """May `role` `verb` (put / sub / serve / ask) `topic`? The readers may subscribe to anything."""
    if verb not in VERBS:
        raise ValueError(f"unknown right {verb!r}; rights: {', '.join(VERBS)}")
    if role in READERS and verb == "sub":
        return True
    return role in getattr(TOPICS[topic], verb)

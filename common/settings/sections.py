"""The settings sections every process reads, except control's (common/settings/policy.py)."""
from __future__ import annotations

from typing import Literal

from pydantic import Field

from common.settings.base import Section, setting

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


class Zenoh(Section):
    router: str | None = setting(None, f"Zenoh router endpoint; unset: the config_file's connect endpoint, else "
                                 f"{DEFAULT_ROUTER}")
    config_file: str | None = setting(None, "this process's Zenoh client config (JSON5), e.g. DIR/control.json5 "
                                      "from `skyservo secrets init`")
    secrets: str | None = setting(None, "a `skyservo secrets init` folder: a launcher then runs a tls/ router "
                                  "with its router.json5 and gives every process its own DIR/<role>.json5")
    connect_timeout_ms: int = setting(2000, "how long opening a session waits for the router, ms; a process "
                                      "that cannot reach it exits with one line and its supervisor restarts it",
                                      gt=0)


class Timing(Section):
    mode: Literal["lockstep", "realtime"] = setting("lockstep", "time base: lockstep (the sim waits for each "
                                                    "command) or realtime (wall clock)")
    frame_period_s: float = setting(0.1, "camera frame period, s", gt=0)
    stale_s: float = setting(0.3, "an input older than this is stale, s", gt=0)
    max_lead_s: float = setting(0.5, "a command or setpoint stamped further ahead of the receiver's clock is "
                                "refused (a faulty clock or a forged stamp), s; between hosts it covers their "
                                "clock skew", ge=0)


class Camera(Section):
    width: int = setting(320, "image width, pixels", ge=16, le=4096)
    height: int = setting(240, "image height, pixels", ge=16, le=4096)
    hfov_deg: float = setting(90.0, "horizontal field of view, degrees", gt=0, lt=180)


class Sim(Section):
    scene: str | None = setting(None, "scene file: a name in scenes/ or a path; unset: scenes/default.yaml")
    out: str | None = setting(None, "folder for the flight's trajectory.csv and pictures")
    lockstep_timeout_s: float = setting(2.0, "in lockstep, how long the sim waits for a command before it "
                                        "steps without one, s", gt=0)
    gps_noise_m: float = setting(0.0, "GPS position noise (1 sigma), m", ge=0)
    seed: int = setting(0, "random seed of the sim's noise", ge=0)
    max_setpoint_age_s: float = setting(1.0, "a setpoint stamped longer ago is refused, s (vehicle_io forwards "
                                        "none older than its max_command_age_s; the rest is slack)", gt=0)
    autostart: bool = setting(False, "start flying without waiting for the launcher's go")
    tau_s: float = setting(0.3, "time constant of the velocity response, s", gt=0)
    stereo_range_m: float = setting(10.0, "range of the simulated short-range stereo sensor, m", gt=0)
    stereo_noise: float = setting(0.01, "stereo depth noise, relative (sigma / depth)", ge=0)
    stereo_decimate: int = setting(4, "stereo depth image decimation, pixels per side", ge=1)
    max_hspeed: float = setting(5.0, "the simulated airframe's horizontal speed limit, m/s (scaled, not clipped "
                                "per axis)", gt=0)
    max_vspeed: float = setting(2.0, "the simulated airframe's vertical speed limit, m/s", gt=0)
    max_accel: float = setting(4.0, "the simulated airframe's acceleration limit, m/s^2", gt=0)
    truth: bool | Literal["auto"] = setting("auto", "publish ground truth (sim_bridge/truth/*): true, false, or "
                                            "auto = only for the oracle mask, which needs it")
    mavlink: str | None = setting(None, "behave like a PX4 autopilot on this MAVLink link (e.g. "
                                  "udpout:127.0.0.1:14540): setpoints come from it and physics runs in real time")
    mavlink_system_id: int = setting(1, "MAVLink system id of the simulated autopilot", ge=1, le=255)
    mavlink_signing_key_file: str | None = setting(None, "as a PX4 holding this MAVLink 2 signing key (secrets "
                                                   "init's mavlink.key): only signed messages count")


class Perception(Section):
    mask_backend: Literal["learned", "oracle"] = setting(
        "learned", "learned: the network, from the image alone; oracle: the BoC rule on the sim's ground truth "
        "(ablations and the benchmark's yardstick)")
    corridor_half_width_m: float = setting(4.0, "oracle: half width of the corridor ahead that a BoC is in, m", gt=0)
    corridor_half_height_m: float = setting(3.0, "oracle: half height of that corridor, m", gt=0)
    corridor_range_m: float = setting(80.0, "oracle: length of that corridor, m", gt=0)
    flank_m: float = setting(8.0, "oracle: buildings nearer than this join the BoC's mask while it is engaged, "
                             "m (0 = the BoC only)", ge=0)
    hold_area: float = setting(0.01, "oracle: the engaged BoC stays the BoC while it covers this fraction of "
                               "the image", ge=0, le=1)
    flow_preset: Literal["ultrafast", "fast", "medium"] = setting("medium", "OpenCV DIS optical flow preset")
    flow_scale: float = setting(1.0, "DIS runs on an image this much smaller (fraction), the field upsampled",
                                gt=0, le=1)
    flow_decimate: int = setting(2, "the flow goes out averaged over k x k blocks, pixels (2 gives the same "
                                 "commands within 1 % on 99.4-100 % of frames)", ge=1, le=16)
    threads: int = setting(1, "OpenCV threads (a second DIS thread costs 50 % more CPU for 20 % less latency)",
                           ge=1, le=64)
    model_path: str = setting("models/boc_saliency.pt", "the saliency network (learned mask), relative to the "
                              "project or absolute; inference onnx reads the .onnx beside it")
    saliency_threads: int = setting(1, "threads of the saliency network's runtime", ge=1, le=64)
    inference: Literal["onnx", "torch"] = setting("onnx", "runtime of the network: onnx (ONNX Runtime, no torch "
                                                  "on the vehicle) or torch (the checkpoint itself)")
    concurrent: bool = setting(True, "flow and mask at the same time on two threads (false: one after the other)")


class Mission(Section):
    max_goal_distance_m: float = setting(2000.0, "control refuses a goal farther than this from home "
                                         "(horizontal), m", gt=0)
    min_altitude_m: float = setting(2.0, "control refuses a goal lower than this above home, m", ge=0)


class Mavlink(Section):
    url: str = setting("udpin:0.0.0.0:14540", "pymavlink connection string of the autopilot link")
    baud: int = setting(57600, "serial link speed, bit/s", gt=0)
    autopilot: Literal["px4", "ardupilot"] = setting("px4", "autopilot firmware (its offboard mode's name)")
    system_id: int = setting(1, "our MAVLink system id", ge=1, le=255)
    component_id: int = setting(191, "our MAVLink component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)", ge=0, le=255)
    setpoint_hz: float = setting(20.0, "setpoint stream rate, Hz (PX4 leaves offboard below 2 Hz)", ge=2, le=1000)
    telemetry_hz: float = setting(20.0, "telemetry rate asked of the autopilot, Hz", gt=0, le=1000)
    link_timeout_s: float = setting(2.0, "no autopilot heartbeat for this long: the link is lost, s", gt=0)
    ack_timeout_s: float = setting(1.0, "how long a command waits for its acknowledgement, s", gt=0)
    ack_retries: int = setting(3, "command retries before it counts as refused", ge=0, le=100)
    takeoff_alt_m: float = setting(10.0, "take-off altitude above home, m", gt=0)
    signing_key_file: str | None = setting(None, "MAVLink 2 signing key (secrets init's mavlink.key): sign all "
                                           "we send, drop what arrives unsigned")


class VehicleIO(Section):
    backend: Literal["sim", "mavlink"] = setting("sim", "the vehicle: the pybullet sim or a MAVLink autopilot")
    watchdog_s: float = setting(0.3, "no fresh command for this long: hover, s", gt=0)
    max_command_age_s: float = setting(0.5, "a command answering a camera frame older than this is refused "
                                       "(the watchdog then hovers), s", gt=0)
    max_vx: float = setting(3.0, "forward speed clamp, m/s", gt=0)
    max_vy: float = setting(2.0, "sideways speed clamp, m/s", gt=0)
    max_vz: float = setting(1.0, "vertical speed clamp, m/s", gt=0)
    max_yaw_rate: float = setting(1.0, "yaw rate clamp, rad/s", gt=0)
    min_alt_m: float = setting(2.0, "MAVLink: no descent below this above the take-off point, m", ge=0)
    geofence_m: float = setting(1000.0, "MAVLink: no flight beyond this from home, m", gt=0)
    mavlink: Mavlink = Field(default_factory=Mavlink, description="the MAVLink backend's link")


class Airframe(Section):
    top_speed: float = setting(20.0, "the airframe's top airspeed, m/s (fast multirotors); no speed limit or "
                               "--speed may exceed it", gt=0, le=100)

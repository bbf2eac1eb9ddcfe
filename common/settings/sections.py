"""The settings sections every process reads, except control's (common/settings/policy.py)."""
from __future__ import annotations

import typing
from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from common.settings.base import Section

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


class Zenoh(Section):
    router: Annotated[str | None, Meta(description="Zenoh router endpoint; unset: the config_file's connect "
                                                   f"endpoint, else {DEFAULT_ROUTER}")] = None
    config_file: Annotated[str | None, Meta(description="this process's Zenoh client config (JSON5), e.g. "
                                                        "DIR/control.json5 from `skyservo secrets init`")] = None
    secrets: Annotated[str | None, Meta(description="a `skyservo secrets init` folder: a launcher then runs a tls/ "
                                                    "router with its router.json5 and gives every process its "
                                                    "own DIR/<role>.json5")] = None
    connect_timeout_ms: Annotated[int, Meta(gt=0, description="how long opening a session waits for the router, "
                                                              "ms; a process that cannot reach it exits with one "
                                                              "line and its supervisor restarts it")] = 2000


class Timing(Section):
    mode: Annotated[Literal["lockstep", "realtime"], Meta(description="time base: lockstep (the sim waits for each "
                                                                      "command) or realtime (wall clock)")] = "lockstep"
    frame_period_s: Annotated[float, Meta(gt=0, description="camera frame period, s")] = 0.1
    stale_s: Annotated[float, Meta(gt=0, description="an input older than this is stale, s")] = 0.3
    position_stale_s: Annotated[float, Meta(gt=0, description="the position (GPS or the estimate's) is stale "
                                                              "when older than this, s: a 5 Hz fix 0.2 s late "
                                                              "is up to 0.4 s old at a frame, and is carried "
                                                              "forward by its velocity")] = 0.8
    max_lead_s: Annotated[float, Meta(ge=0, description="a command or setpoint stamped further ahead of the "
                                                        "receiver's clock is refused (a faulty clock or a forged "
                                                        "stamp), s; between hosts it covers their clock skew")] = 0.5


class Camera(Section):
    width: Annotated[int, Meta(ge=16, le=4096, description="image width, pixels")] = 320
    height: Annotated[int, Meta(ge=16, le=4096, description="image height, pixels")] = 240
    hfov_deg: Annotated[float, Meta(gt=0, lt=180, description="horizontal field of view, degrees")] = 90.0
    mount: Annotated[Literal["body", "gimbal"], Meta(description="body: bolted to the frame, it pitches and rolls "
                                                                 "with it (perception rectifies each frame to a "
                                                                 "level view by the attitude); gimbal: it stays "
                                                                 "level and turns with the heading")] = "body"
    tilt_deg: Annotated[float, Meta(ge=-45, le=45, description="the camera's fixed up-tilt on the body (or the "
                                                               "gimbal), degrees")] = 0.0


class Sim(Section):
    scene: Annotated[str | None, Meta(description="scene file: a name in scenes/ or a path; unset: "
                                                  "scenes/default.yaml")] = None
    out: Annotated[str | None, Meta(description="folder for the flight's trajectory.csv and pictures")] = None
    lockstep_timeout_s: Annotated[float, Meta(gt=0, description="in lockstep, how long the sim waits for a command "
                                                                "before it steps without one, s")] = 2.0
    gps_noise_m: Annotated[float, Meta(ge=0, description="GPS position noise (1 sigma), m")] = 0.0
    seed: Annotated[int, Meta(ge=0, description="random seed of the sim's noise")] = 0
    max_setpoint_age_s: Annotated[float, Meta(gt=0, description="a setpoint stamped longer ago is refused, s "
                                                                "(vehicle_io forwards none older than its "
                                                                "max_command_age_s; the rest is slack)")] = 1.0
    autostart: Annotated[bool, Meta(description="start flying without waiting for the launcher's go")] = False
    tau_s: Annotated[float, Meta(gt=0, description="time constant of the velocity response, s")] = 0.3
    stereo_range_m: Annotated[float, Meta(gt=0, description="range of the simulated short-range stereo sensor, m")] = \
        10.0
    stereo_noise: Annotated[float, Meta(ge=0, description="stereo depth noise, relative (sigma / depth)")] = 0.01
    stereo_decimate: Annotated[int, Meta(ge=1, description="stereo depth image decimation, pixels per side")] = 4
    max_hspeed: Annotated[float, Meta(gt=0, description="the simulated airframe's horizontal speed limit, m/s "
                                                        "(scaled, not clipped per axis)")] = 5.0
    max_vspeed: Annotated[float, Meta(gt=0, description="the simulated airframe's vertical speed limit, m/s")] = 2.0
    max_accel: Annotated[float, Meta(gt=0, description="the simulated airframe's acceleration limit, m/s^2")] = 4.0
    vehicle_model: Annotated[Literal["rigid", "kinematic"],
                             Meta(description="rigid: a multirotor body under thrust, drag and its own PX4-like "
                                              "cascade, which tilts to accelerate (sim_bridge/airframe.py); "
                                              "kinematic: a level point following the setpoint through tau_s "
                                              "(fast tests)")] = "rigid"
    truth: Annotated[bool | Literal["auto"], Meta(description="publish ground truth (sim_bridge/truth/*): true, "
                                                              "false, or auto = only for the oracle mask, which "
                                                              "needs it")] = "auto"
    mavlink: Annotated[str | None, Meta(description="the MAVLink backend's link")] = None
    mavlink_system_id: Annotated[int, Meta(ge=1, le=255,
                                           description="MAVLink system id of the simulated autopilot")] = 1
    mavlink_signing_key_file: Annotated[str | None, Meta(description="as a PX4 holding this MAVLink 2 signing key "
                                                                     "(secrets init's mavlink.key): only signed "
                                                                     "messages count")] = None


class Perception(Section):
    mask_backend: Annotated[Literal["learned", "oracle"], Meta(description="learned: the network, from the image "
                                                                           "alone; oracle: the BoC rule on the "
                                                                           "sim's ground truth (ablations and "
                                                                           "the benchmark's yardstick)")] = "learned"
    corridor_half_width_m: Annotated[float, Meta(gt=0, description="oracle: half width of the corridor ahead that "
                                                                   "a BoC is in, m")] = 4.0
    corridor_half_height_m: Annotated[float, Meta(gt=0, description="oracle: half height of that corridor, m")] = 3.0
    corridor_range_m: Annotated[float, Meta(gt=0, description="oracle: length of that corridor, m")] = 80.0
    flank_m: Annotated[float, Meta(ge=0, description="oracle: buildings nearer than this join the BoC's mask while "
                                                     "it is engaged, m (0 = the BoC only)")] = 8.0
    hold_area: Annotated[float, Meta(ge=0, le=1, description="oracle: the engaged BoC stays the BoC while it "
                                                             "covers this fraction of the image")] = 0.01
    flow_preset: Annotated[Literal["ultrafast", "fast", "medium"], Meta(description="OpenCV DIS optical flow "
                                                                                    "preset")] = "medium"
    flow_scale: Annotated[float, Meta(gt=0, le=1, description="DIS runs on an image this much smaller (fraction), "
                                                              "the field upsampled (0.5: p50 17.6 ms against "
                                                              "41.1, but the dead-end safety test passes "
                                                              "0.64 m from a wall: docs/latency.md)")] = 1.0
    flow_decimate: Annotated[int, Meta(ge=1, le=16, description="the flow goes out averaged over k x k blocks, "
                                                                "pixels (2 gives the same commands within 1 % on "
                                                                "99.4-100 % of frames)")] = 2
    threads: Annotated[int, Meta(ge=1, le=64, description="OpenCV threads (a second DIS thread costs 50 % more CPU "
                                                          "for 20 % less latency)")] = 1
    model_path: Annotated[str, Meta(description="the saliency network (learned mask), relative to the project or "
                                                "absolute; inference onnx reads the "
                                                ".onnx beside it")] = "models/boc_saliency.pt"
    saliency_threads: Annotated[int, Meta(ge=1, le=64, description="threads of the saliency network's runtime")] = 1
    inference: Annotated[Literal["onnx", "torch"], Meta(description="runtime of the network: onnx (ONNX Runtime, "
                                                                    "no torch on the vehicle) or torch (the "
                                                                    "checkpoint itself)")] = "onnx"
    concurrent: Annotated[bool, Meta(description="flow and mask at the same time on two threads (false: one after "
                                                 "the other)")] = True
    rectify: Annotated[bool, Meta(description="warp each frame to a level camera by the attitude at its stamp before "
                                              "flow and mask (camera.mount body): the mask network was trained on "
                                              "level views, and the flow then holds no roll or pitch")] = True


class Mission(Section):
    max_goal_distance_m: Annotated[float, Meta(gt=0, description="control refuses a goal farther than this from "
                                                                 "home (horizontal), m")] = 2000.0
    min_altitude_m: Annotated[float, Meta(ge=0, description="control refuses a goal lower than this above home, m")] = \
        2.0


class Mavlink(Section):
    url: Annotated[str, Meta(description="pymavlink connection string of the autopilot link")] = "udpin:0.0.0.0:14540"
    baud: Annotated[int, Meta(gt=0, description="serial link speed, bit/s")] = 57600
    autopilot: Annotated[Literal["px4", "ardupilot"], Meta(description="autopilot firmware (its offboard mode's "
                                                                       "name)")] = "px4"
    system_id: Annotated[int, Meta(ge=1, le=255, description="our MAVLink system id")] = 1
    component_id: Annotated[int, Meta(ge=0, le=255, description="our MAVLink component id (191 = "
                                                                "MAV_COMP_ID_ONBOARD_COMPUTER)")] = 191
    setpoint_hz: Annotated[float, Meta(ge=2, le=1000, description="setpoint stream rate, Hz (PX4 leaves offboard "
                                                                  "below 2 Hz)")] = 20.0
    telemetry_hz: Annotated[float, Meta(gt=0, le=1000, description="telemetry rate asked of the autopilot, Hz")] = 20.0
    attitude_hz: Annotated[float, Meta(gt=0, le=1000, description=(
        "ATTITUDE's rate asked of the autopilot, Hz: a body camera's frame is rectified by the sample before its "
        "exposure, carried to it (PX4 streams 100 Hz on an onboard link)"))] = 100.0
    link_timeout_s: Annotated[float, Meta(gt=0, description="no autopilot heartbeat for this long: the link is "
                                                            "lost, s")] = 2.0
    ack_timeout_s: Annotated[float, Meta(gt=0, description="how long a command waits for its acknowledgement, s")] = 1.0
    ack_retries: Annotated[int, Meta(ge=0, le=100, description="command retries before it counts as refused")] = 3
    takeoff_alt_m: Annotated[float, Meta(gt=0, description="take-off altitude above home, m")] = 10.0
    signing_key_file: Annotated[str | None, Meta(description="MAVLink 2 signing key (secrets init's mavlink.key): "
                                                             "sign all we send, drop what arrives unsigned")] = None


class VehicleIO(Section):
    backend: Annotated[Literal["sim", "mavlink"], Meta(description="the vehicle: the pybullet sim or a MAVLink "
                                                                   "autopilot")] = "sim"
    watchdog_s: Annotated[float, Meta(gt=0, description="no fresh command for this long: hover, s")] = 0.3
    max_command_age_s: Annotated[float, Meta(gt=0, description="a command answering a camera frame older than this "
                                                               "is refused (the watchdog then hovers), s")] = 0.5
    max_vx: Annotated[float, Meta(gt=0, description="forward speed clamp, m/s")] = 3.0
    max_vy: Annotated[float, Meta(gt=0, description="sideways speed clamp, m/s")] = 2.0
    max_vz: Annotated[float, Meta(gt=0, description="vertical speed clamp, m/s")] = 1.0
    max_yaw_rate: Annotated[float, Meta(gt=0, description="yaw rate clamp, rad/s")] = 1.0
    min_alt_m: Annotated[float, Meta(ge=0,
                                     description="MAVLink: no descent below this above the take-off point, m")] = 2.0
    geofence_m: Annotated[float, Meta(gt=0, description="MAVLink: no flight beyond this from home, m")] = 1000.0
    mavlink: Annotated[Mavlink, Meta(description="the MAVLink backend's link")] = msgspec.field(default_factory=Mavlink)


class Airframe(Section):
    """The simulated multirotor (sim.vehicle_model rigid) and what control counts on of it."""
    top_speed: Annotated[float, Meta(gt=0, le=100, description="the airframe's top airspeed, m/s: level flight "
                                                               "at the tilt limit, where thrust against drag "
                                                               "gives out (the rigid model's quadratic drag "
                                                               "is set by it); no speed limit or --speed may "
                                                               "exceed it")] = 18.0
    mass_kg: Annotated[float, Meta(gt=0, description="take-off mass, kg")] = 1.5
    thrust_to_weight: Annotated[float, Meta(gt=1, description="full thrust over weight")] = 2.0
    drag_linear: Annotated[float, Meta(ge=0, description="linear (rotor) drag, N per m/s of airspeed; the quadratic "
                                                         "part follows from top_speed")] = 0.15
    tilt_max_deg: Annotated[float, Meta(gt=0, lt=90, description="the flight controller's tilt limit, degrees "
                                                                 "(PX4 MPC_TILTMAX_AIR)")] = 35.0
    physics_hz: Annotated[float, Meta(ge=50, le=2000, description="rate of the rigid model's physics and of "
                                                                  "its flight controller's inner loops, Hz")] = 250.0
    brake_decel_mps2: Annotated[float, Meta(gt=0, description="deceleration the safety envelope counts on when it "
                                                              "plans to stop short of a wall, m/s^2 (the sim's "
                                                              "max_accel today)")] = 4.0
    response_s: Annotated[float, Meta(ge=0, description="time the airframe takes to follow a new velocity "
                                                        "setpoint, s (the sim's tau_s)")] = 0.3


class World(Section):
    """What the simulated world does to the vehicle (docs/world.md); `--world NAME` sets a preset of these."""
    preset: Annotated[Literal["calm", "breezy", "gusty", "harsh"] | None,
                      Meta(description="the --world preset these values came from (recorded with each flight); "
                                       "unset: set one by one")] = None
    wind_speed_mps: Annotated[float, Meta(ge=0, le=40, description="mean wind, m/s (acts through the rigid "
                                                                   "airframe's drag)")] = 0.0
    wind_direction_deg: Annotated[Annotated[float, Meta(ge=-360, le=360)] | None,
                                  Meta(description="where the mean wind blows from, degrees CCW from east (ENU); "
                                                   "unset: drawn from sim.seed per flight, so a bench sees "
                                                   "headwinds, tailwinds and crosswinds")] = None
    gust_sigma_mps: Annotated[float, Meta(ge=0, le=20, description="turbulence intensity, horizontal, 1 sigma, "
                                                                   "m/s (Dryden scales; vertical by the "
                                                                   "MIL-F-8785C ratio)")] = 0.0
    estimate: Annotated[bool, Meta(description="control gets an autopilot's estimate with the errors below, on its "
                                               "own clocks (sim_bridge/estimate.py); false: the exact state, one "
                                               "sample per camera frame")] = False
    position_hz: Annotated[float, Meta(gt=0, le=400, description="rate of the estimate's position and velocity, "
                                                                 "Hz (an EKF's output: 30-50; raw GPS: 5)")] = 50.0
    position_delay_s: Annotated[float, Meta(ge=0, le=1, description="how late the position reaches control after "
                                                                    "the instant it describes, s")] = 0.0
    attitude_hz: Annotated[float, Meta(gt=0, le=400, description="rate of the estimate's attitude, Hz")] = 50.0
    gps_bias_sigma_m: Annotated[float, Meta(ge=0, le=50, description="the position's wandering bias, horizontal "
                                                                     "1 sigma, m (vertical twice it)")] = 0.0
    gps_bias_tau_s: Annotated[float, Meta(gt=0, description="that bias's correlation time, s")] = 60.0
    height_bias_sigma_m: Annotated[float, Meta(ge=0, le=20, description="the estimate's height bias, 1 sigma, m: "
                                                                        "the barometer's, which a PX4 EKF takes "
                                                                        "its height from (the raw fixes carry "
                                                                        "twice the GPS bias vertically)")] = 0.0
    position_noise_m: Annotated[float, Meta(ge=0, le=10, description="white noise on the position, 1 sigma, m")] = 0.0
    velocity_noise_mps: Annotated[float, Meta(ge=0, le=5, description="white noise on the velocity, 1 sigma, "
                                                                      "m/s")] = 0.0
    heading_bias_deg: Annotated[float, Meta(ge=0, le=45, description="constant heading error (sign drawn from the "
                                                                     "seed), degrees: a magnetometer near steel")] = 0.0
    tilt_noise_deg: Annotated[float, Meta(ge=0, le=10, description="sigma of the roll and pitch error, degrees")] = 0.0
    tilt_tau_s: Annotated[float, Meta(gt=0, le=3600, description=(
        "correlation time of the roll and pitch error, s (the EKF's slow tilt correction)"))] = 5.0
    gyro_bias_dps: Annotated[float, Meta(ge=0, le=10, description="the yaw rate's bias (sign drawn), deg/s")] = 0.0
    gyro_noise_dps: Annotated[float, Meta(ge=0, le=10, description="white noise on the yaw rate, deg/s")] = 0.0
    gps_delay_s: Annotated[float, Meta(ge=0, le=1, description="raw GPS fixes (sensors/gps_raw, 5 Hz): how late, "
                                                               "s")] = 0.2
    gps_dropouts_per_min: Annotated[float, Meta(ge=0, le=60, description="GPS outages per minute: raw fixes stop, "
                                                                         "the estimate dead-reckons")] = 0.0
    gps_dropout_s: Annotated[float, Meta(gt=0, le=60, description="length of each outage, s")] = 2.0


Role = Literal["router", "perception", "control", "vehicle_io", "camera"]  # the chain from camera to autopilot
VEHICLE_ROLES: tuple[Role, ...] = typing.get_args(Role)


class Scheduling(Section):
    """How the vehicle-side processes share the CPU with the rest of the machine (common/scheduling.py).
    The sim (sim_bridge and its renderer) is the world: it is no role here and never gets any of it."""

    roles: Annotated[list[Role], Meta(description="the processes these settings apply to, each to itself at start "
                                                  "(the sim is never one)")] = \
        msgspec.field(default_factory=lambda: list(VEHICLE_ROLES))
    nice: Annotated[int, Meta(ge=-20, le=19, description="nice value of the roles, -20 (first) to 19; 0 leaves it "
                                                         "as started; below 0 needs root or CAP_SYS_NICE (systemd: "
                                                         "Nice=)")] = 0
    policy: Annotated[Literal["other", "rr", "fifo"], Meta(description="Linux scheduling policy of the roles: other "
                                                                       "(time sharing, as started), rr or fifo (real "
                                                                       "time at rt_priority, ahead of every normal "
                                                                       "process; needs root or CAP_SYS_NICE, "
                                                                       "systemd: CPUSchedulingPolicy=)")] = "other"
    rt_priority: Annotated[int, Meta(ge=1, le=99, description="real-time priority under rr or fifo, 1-99: low, so "
                                                              "the kernel's own real-time threads stay ahead "
                                                              "(systemd: CPUSchedulingPriority=)")] = 1
    cpus: Annotated[float, Meta(ge=0, le=1024, description="cores the roles may use, as on a slower companion "
                                                           "computer: N pins them to the first N cores, a fraction "
                                                           "(0.5) also to a cgroup v1 CPU quota they share; 0: "
                                                           "every core")] = 0.0
    cpu_group: Annotated[Annotated[str, Meta(pattern=r"^[A-Za-z0-9_.-]{1,128}$")] | None,
                         Meta(description="the cgroup v1 cpu group (under /sys/fs/cgroup/cpu) a fractional cpus "
                                          "puts the roles in; unset: skyservo-<vehicle>, a launcher's own per "
                                          "stack")] = None

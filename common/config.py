"""The one config loader: built-in defaults <- YAML file <- environment <- --set overrides.

Environment: SKYSERVO_CONFIG (YAML path), SKYSERVO_VEHICLE, SKYSERVO_ROUTER (Zenoh endpoint),
SKYSERVO_TIMING (lockstep | realtime), ZENOH_CONFIG (a Zenoh JSON5 file used instead of the
built-in client settings), and any leaf as SKYSERVO__<section>__<key>=<yaml value>.
"""
from __future__ import annotations

import argparse
import copy
import os

import yaml

DEFAULTS: dict = {
    "vehicle": "uav1",
    # connect_timeout_ms: how long opening a session waits for the router; a process that cannot reach
    # it exits with one line, and its supervisor (stack, compose, systemd) starts it again
    "zenoh": {"router": "tcp/127.0.0.1:7447", "config_file": None, "connect_timeout_ms": 2000},
    "timing": {"mode": "lockstep", "frame_period_s": 0.1, "stale_s": 0.3},
    "camera": {"width": 320, "height": 240, "hfov_deg": 90.0},
    "sim": {"scene": None, "out": None, "lockstep_timeout_s": 2.0, "gps_noise_m": 0.0, "seed": 0,
            "autostart": False, "tau_s": 0.3, "stereo_range_m": 10.0, "stereo_noise": 0.01, "stereo_decimate": 4,
            # ground-truth keys (sim_bridge/truth/*): auto = only for the oracle mask, which needs them
            "truth": "auto",
            # behave like a PX4 autopilot on this MAVLink link (e.g. udpout:127.0.0.1:14540): setpoints
            # come from it, not from Zenoh, and physics runs in real time
            "mavlink": None, "mavlink_system_id": 1},
    # mask_backend: learned (the network, from the image alone) or oracle (the BoC rule on the sim's
    # ground truth: ablations and the benchmark's yardstick)
    "perception": {"mask_backend": "learned", "corridor_half_width_m": 4.0, "corridor_half_height_m": 3.0,
                   "corridor_range_m": 80.0,
                   # buildings nearer than this join the BoC's mask while it is engaged (0 = BoC only)
                   "flank_m": 8.0, "flow_preset": "medium",
                   # DIS on an image this much smaller, the field upsampled to the camera's size
                   "flow_scale": 1.0,
                   # the flow field goes out averaged over k x k blocks (k^2 times smaller); 2 gives the same
                   # commands within 1 % on 99.4-100 % of frames (python -m deploy.flow_decimation)
                   "flow_decimate": 2,
                   # OpenCV threads: the services share the cores, and a second DIS thread costs
                   # 50 % more CPU for 20 % less latency (measured: 11.4 vs 7.5 ms CPU per frame)
                   "threads": 1,
                   # mask_backend learned: the network shipped in models/ (see models/README.md)
                   "model_path": "models/boc_saliency.pt", "saliency_threads": 1,
                   # runtime of the network: onnx (ONNX Runtime on models/*.onnx, no torch needed on
                   # the vehicle) or torch (the checkpoint itself)
                   "inference": "onnx",
                   # flow and mask at the same time on two threads (false: one after the other)
                   "concurrent": True},
    # control.policy is open: its keys are the fields of services.control.policy.PolicyConfig
    # blind_distance_m: the forward speed is capped so that speed x measured latency (camera frame
    # -> command) stays below it (services/control/governor.py); in lockstep the latency is 0
    "control": {"policy": {}, "blind_distance_m": 0.3},
    # max_command_age_s: a command answering a camera frame older than this is refused (the
    # watchdog then hovers); the time base is the timing mode's clock
    "vehicle_io": {"backend": "sim", "watchdog_s": 0.3, "max_command_age_s": 0.5, "max_vx": 3.0, "max_vy": 2.0, "max_vz": 1.0,
                   "max_yaw_rate": 1.0,
                   # safety limits that need the vehicle's position (MAVLink backend): no descent below
                   # min_alt_m above the take-off point, no flight beyond geofence_m from home
                   "min_alt_m": 2.0, "geofence_m": 1000.0,
                   "mavlink": {"url": "udpin:0.0.0.0:14540", "baud": 57600, "autopilot": "px4",
                               "system_id": 1, "component_id": 191,  # MAV_COMP_ID_ONBOARD_COMPUTER
                               "setpoint_hz": 20.0, "telemetry_hz": 20.0, "link_timeout_s": 2.0,
                               "ack_timeout_s": 1.0, "ack_retries": 3, "takeoff_alt_m": 10.0}},
}

ENV_SHORTCUTS = {
    "SKYSERVO_VEHICLE": ("vehicle",),
    "SKYSERVO_ROUTER": ("zenoh", "router"),
    "SKYSERVO_TIMING": ("timing", "mode"),
    "ZENOH_CONFIG": ("zenoh", "config_file"),
}


class ConfigError(ValueError):
    pass


def _merge(base: dict, over: dict, where: str = "") -> None:
    for k, v in over.items():
        path = f"{where}{k}"
        if k not in base:
            raise ConfigError(f"unknown config key {path!r}")
        if isinstance(base[k], dict):
            if not isinstance(v, dict):
                raise ConfigError(f"config key {path!r} must be a mapping")
            if base[k] == {} or k == "policy":  # open mapping: its owner validates the keys
                base[k].update(v)
            else:
                _merge(base[k], v, path + ".")
        else:
            base[k] = v


def _set_path(cfg: dict, path: tuple[str, ...], value) -> None:
    node = {}
    leaf = node
    for p in path[:-1]:
        leaf[p] = {}
        leaf = leaf[p]
    leaf[path[-1]] = value
    _merge(cfg, node)


def load(path: str | None = None, overrides: list[str] | None = None, env=None) -> dict:
    env = os.environ if env is None else env
    cfg = copy.deepcopy(DEFAULTS)
    path = path or env.get("SKYSERVO_CONFIG")
    if path:
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: top level must be a mapping")
        _merge(cfg, data)
    for name, dest in ENV_SHORTCUTS.items():
        if env.get(name):
            _set_path(cfg, dest, env[name])
    for name, value in env.items():
        if name.startswith("SKYSERVO__"):
            _set_path(cfg, tuple(p.lower() for p in name[len("SKYSERVO__"):].split("__")), yaml.safe_load(value))
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"--set expects section.key=value, got {item!r}")
        k, v = item.split("=", 1)
        _set_path(cfg, tuple(k.split(".")), yaml.safe_load(v))
    if cfg["timing"]["mode"] not in ("lockstep", "realtime"):
        raise ConfigError(f"timing.mode must be lockstep or realtime, got {cfg['timing']['mode']!r}")
    return cfg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every process shares."""
    parser.add_argument("--config", help="YAML config file (default: $SKYSERVO_CONFIG or built-in defaults)")
    parser.add_argument("--vehicle-id", dest="vehicle_id", help="vehicle id in key expressions (env SKYSERVO_VEHICLE)")
    parser.add_argument("--router", help="Zenoh router endpoint, e.g. tcp/127.0.0.1:7447 (env SKYSERVO_ROUTER)")
    parser.add_argument("--timing", choices=["lockstep", "realtime"], help="time base (env SKYSERVO_TIMING)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one config value, e.g. --set vehicle_io.watchdog_s=0.5 or "
                        "--set control.policy.cruise_speed=1.5")


def from_args(args: argparse.Namespace) -> dict:
    sets = list(args.set)
    if args.vehicle_id:
        sets.append(f"vehicle={args.vehicle_id}")
    if args.router:
        sets.append(f"zenoh.router={args.router}")
    if args.timing:
        sets.append(f"timing.mode={args.timing}")
    return load(args.config, sets)

"""The one config loader: built-in defaults <- YAML file <- environment <- --set overrides.

Environment: SKYSERVO_CONFIG (YAML path), SKYSERVO_VEHICLE, SKYSERVO_ROUTER (Zenoh endpoint),
SKYSERVO_TIMING (lockstep | realtime), ZENOH_CONFIG (a Zenoh JSON5 file used instead of the
built-in client settings), and any leaf as SKYSERVO__<section>__<key>=<yaml value>.
YAML is read as YAML 1.2 (Yaml12Loader: `1e-3` is a number, `yes` a string). Every error is a
ConfigError whose message starts with the file, variable or --set at fault.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import os
import re
from typing import IO

import yaml

DEFAULTS: dict = {
    "vehicle": "uav1",
    # connect_timeout_ms: how long opening a session waits for the router; a process that cannot reach
    # it exits with one line, and its supervisor (stack, compose, systemd) starts it again
    # router None: the config file's connect endpoint (skyservo secrets init writes one), else DEFAULT_ROUTER
    # secrets: a `skyservo secrets init` folder; a launcher (demo, stack, bench) then runs a tls/ router with
    # its router.json5 and gives every process it starts its own DIR/<role>.json5
    "zenoh": {"router": None, "config_file": None, "secrets": None, "connect_timeout_ms": 2000},
    # max_lead_s: a command or setpoint stamped further ahead of the receiver's clock than this is
    # refused (a faulty clock, or a forged stamp that would pass every age check while it stays ahead);
    # between hosts it must cover their clock skew
    "timing": {"mode": "lockstep", "frame_period_s": 0.1, "stale_s": 0.3, "max_lead_s": 0.5},
    "camera": {"width": 320, "height": 240, "hfov_deg": 90.0},
    "sim": {"scene": None, "out": None, "lockstep_timeout_s": 2.0, "gps_noise_m": 0.0, "seed": 0,
            # a setpoint stamped longer ago than this is refused (vehicle_io forwards none older than
            # vehicle_io.max_command_age_s; the rest is slack for its hop to us)
            "max_setpoint_age_s": 1.0,
            "autostart": False, "tau_s": 0.3, "stereo_range_m": 10.0, "stereo_noise": 0.01, "stereo_decimate": 4,
            # the simulated airframe's limits (horizontal speed scaled, not clipped per axis)
            "max_hspeed": 5.0, "max_vspeed": 2.0, "max_accel": 4.0,
            # ground-truth keys (sim_bridge/truth/*): auto = only for the oracle mask, which needs them
            "truth": "auto",
            # behave like a PX4 autopilot on this MAVLink link (e.g. udpout:127.0.0.1:14540): setpoints
            # come from it, not from Zenoh, and physics runs in real time
            "mavlink": None, "mavlink_system_id": 1,
            # as a PX4 holding this MAVLink 2 signing key (secrets init's mavlink.key): only signed messages count
            "mavlink_signing_key_file": None},
    # mask_backend: learned (the network, from the image alone) or oracle (the BoC rule on the sim's
    # ground truth: ablations and the benchmark's yardstick)
    "perception": {"mask_backend": "learned", "corridor_half_width_m": 4.0, "corridor_half_height_m": 3.0,
                   "corridor_range_m": 80.0,
                   # buildings nearer than this join the BoC's mask while it is engaged (0 = BoC only)
                   "flank_m": 8.0, "hold_area": 0.01, "flow_preset": "medium",
                   # DIS on an image this much smaller, the field upsampled to the camera's size
                   "flow_scale": 1.0,
                   # the flow field goes out averaged over k x k blocks (k^2 times smaller); 2 gives the same
                   # commands within 1 % on 99.4-100 % of frames (python -m deploy.studies.flow_decimation)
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
    # control refuses a goal farther than max_goal_distance_m (horizontal) from home or lower than
    # min_altitude_m above it; home = the ground below the first GPS fix (the fix's altitude minus its
    # height above home when the fix carries one, as the sim's and MAVLink's do)
    "mission": {"max_goal_distance_m": 2000.0, "min_altitude_m": 2.0},
    # control.policy is open: its keys are those of services.control.policy.PolicyConfig and of each
    # law's settings in services/control/laws/ (`python -m services.control --help` lists them)
    # blind_distance_m: the forward speed is capped so that speed x measured latency (camera frame
    # -> command) stays below it (services/control/governor.py); in lockstep the latency is 0
    "control": {"policy": {}, "blind_distance_m": 0.3},
    # max_command_age_s: a command answering a camera frame older than this is refused (the
    # watchdog then hovers); the time base is the timing mode's clock
    "vehicle_io": {"backend": "sim", "watchdog_s": 0.3, "max_command_age_s": 0.5,
                   "max_vx": 3.0, "max_vy": 2.0, "max_vz": 1.0, "max_yaw_rate": 1.0,
                   # safety limits that need the vehicle's position (MAVLink backend): no descent below
                   # min_alt_m above the take-off point, no flight beyond geofence_m from home
                   "min_alt_m": 2.0, "geofence_m": 1000.0,
                   "mavlink": {"url": "udpin:0.0.0.0:14540", "baud": 57600, "autopilot": "px4",
                               "system_id": 1, "component_id": 191,  # MAV_COMP_ID_ONBOARD_COMPUTER
                               "setpoint_hz": 20.0, "telemetry_hz": 20.0, "link_timeout_s": 2.0,
                               "ack_timeout_s": 1.0, "ack_retries": 3, "takeoff_alt_m": 10.0,
                               # MAVLink 2 signing (mavlink.key of `skyservo secrets init`): sign all we
                               # send, drop what arrives unsigned; the autopilot must hold the same key
                               "signing_key_file": None}},
}

ENV_SHORTCUTS = {
    "SKYSERVO_VEHICLE": ("vehicle",),
    "SKYSERVO_ROUTER": ("zenoh", "router"),
    "SKYSERVO_TIMING": ("timing", "mode"),
    "ZENOH_CONFIG": ("zenoh", "config_file"),
}


DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


class ConfigError(ValueError):
    """A config file, environment variable or --set the processes cannot run with; the message names it."""


# ---------------------------------------------------------------- YAML 1.2 scalars

_CORE = ("tag:yaml.org,2002:bool", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
         "tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:value")


class Yaml12Loader(yaml.SafeLoader):
    """yaml.SafeLoader with the YAML 1.2 core schema's plain scalars instead of YAML 1.1's.

    PyYAML resolves YAML 1.1, where `1e1` and `1E-3` are strings and `yes`, `on`, `010` (octal),
    `1:20` (sexagesimal) and `2001-12-14` (a date) are not what most people mean. Here, as in
    YAML 1.2 (and JSON): a number is `[-+]?(.digits|digits[.digits])([eE][-+]?digits)?`, `.inf`,
    `.nan`, `0o17` or `0x1F`; a boolean is true or false; everything else is a string. Config
    files, --set values and scene files all read through this one class.
    """

    yaml_implicit_resolvers = {ch: [(tag, rx) for tag, rx in rs if tag not in _CORE]
                               for ch, rs in yaml.SafeLoader.yaml_implicit_resolvers.items()}

    def _int12(self, node):
        v = self.construct_scalar(node)
        try:
            if v[:2] in ("0o", "0x"):
                return int(v[2:], 8 if v[1] == "o" else 16)
            return int(v, 10)
        except ValueError:
            raise yaml.constructor.ConstructorError(None, None, f"not an integer: {v!r}", node.start_mark) from None

    def _float12(self, node):
        v = self.construct_scalar(node)
        low = v.lower()
        if low.lstrip("+-") == ".inf":
            return -math.inf if low.startswith("-") else math.inf
        if low == ".nan":
            return math.nan
        try:
            return float(v)
        except ValueError:
            raise yaml.constructor.ConstructorError(None, None, f"not a number: {v!r}", node.start_mark) from None


Yaml12Loader.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                                   list("tTfF"))
Yaml12Loader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"),
                                   list("-+0123456789"))  # before float: `10` is an int
Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
               r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))
Yaml12Loader.add_constructor("tag:yaml.org,2002:int", Yaml12Loader._int12)
Yaml12Loader.add_constructor("tag:yaml.org,2002:float", Yaml12Loader._float12)


def yaml_load(text: str | IO[str]):
    """Parse YAML text with the YAML 1.2 core schema (Yaml12Loader); raises yaml.YAMLError."""
    return yaml.load(text, Loader=Yaml12Loader)  # noqa: S506  (a SafeLoader subclass)


def yaml_problem(e: yaml.YAMLError) -> str:
    """A YAML error on one line: 'line L, column C: problem'."""
    mark = getattr(e, "problem_mark", None)
    problem = getattr(e, "problem", None) or str(e)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return " ".join(f"{where}{problem}".split())


# ---------------------------------------------------------------- layering

# settings with a fixed set of values, checked wherever the value comes from
CHOICES = {"timing.mode": ("lockstep", "realtime")}


def _check_leaf(path: str, default, value, source: str):
    """The value for a leaf, or ConfigError naming the source and the setting. Numbers and booleans
    must keep their type (a typo such as `watchdog_s: 0,5` is a string); strings and open
    settings (default None) are checked by the service that reads them."""
    def bad(expected: str):
        return ConfigError(f"{source}: {path} expects {expected}, got {value!r}")
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad("true or false")
    elif isinstance(default, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("an integer" if isinstance(default, int) else "a number")
        if not math.isfinite(value):
            raise bad("a finite number")
        if isinstance(default, int) and not float(value).is_integer():
            raise bad("an integer")
        value = int(value) if isinstance(default, int) else value
    if path in CHOICES and value not in CHOICES[path]:
        raise bad(" or ".join(CHOICES[path]))
    return value


def _merge(base: dict, over: dict, source: str, where: str = "") -> None:
    for k, v in over.items():
        path = f"{where}{k}"
        if k not in base:
            scope = f"in {where[:-1]}" if where else "sections"
            raise ConfigError(f"{source}: unknown config key {path!r} (known {scope}: {', '.join(sorted(base))})")
        if isinstance(base[k], dict):
            if not isinstance(v, dict):
                raise ConfigError(f"{source}: config key {path!r} must be a mapping, got {v!r}")
            if base[k] == {} or k == "policy":  # open mapping: its owner validates the keys
                base[k].update(v)
            else:
                _merge(base[k], v, source, path + ".")
        elif isinstance(v, dict):
            raise ConfigError(f"{source}: config key {path!r} is a single setting, not a section")
        else:
            base[k] = _check_leaf(path, DEFAULTS_LEAF.get(path, base[k]), v, source)


def _set_path(cfg: dict, path: tuple[str, ...], value, source: str) -> None:
    node: dict = {}
    leaf = node
    for p in path[:-1]:
        leaf[p] = {}
        leaf = leaf[p]
    leaf[path[-1]] = value
    _merge(cfg, node, source)


def _leaves(d: dict, where: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and v and k != "policy":
            out.update(_leaves(v, f"{where}{k}."))
        else:
            out[f"{where}{k}"] = v
    return out


DEFAULTS_LEAF = _leaves(DEFAULTS)  # dotted path -> built-in default, for the type of each setting


def _value(raw: str, path: tuple[str, ...], source: str):
    """A value given as text (--set, environment): YAML 1.2, except that a string setting given a
    number keeps the text as it is (`--set vehicle=007` is the id '007', not the number 7)."""
    try:
        value = yaml_load(raw)
    except yaml.YAMLError as e:
        raise ConfigError(f"{source}: not a YAML value ({yaml_problem(e)})") from None
    if isinstance(DEFAULTS_LEAF.get(".".join(path)), str) and isinstance(value, (int, float)) \
            and not isinstance(value, bool):
        return raw
    return value


def load(path: str | None = None, overrides: list[str] | None = None, env=None) -> dict:
    """Defaults <- file <- environment <- overrides; ConfigError names the file, variable or --set at fault."""
    env = os.environ if env is None else env
    cfg = copy.deepcopy(DEFAULTS)
    if not path and env.get("SKYSERVO_CONFIG"):
        path, source = env["SKYSERVO_CONFIG"], f"config file {env['SKYSERVO_CONFIG']} (SKYSERVO_CONFIG)"
    else:
        source = f"config file {path}"
    if path:
        try:
            with open(path, encoding="utf-8") as f:
                data = yaml_load(f) or {}
        except OSError as e:
            raise ConfigError(f"{source}: cannot read it ({e.strerror or e})") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{source}: not a UTF-8 text file") from None
        except yaml.YAMLError as e:
            raise ConfigError(f"{source}: not valid YAML ({yaml_problem(e)})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: top level must be a mapping of sections, got {type(data).__name__}")
        _merge(cfg, data, source)
    for name, dest in ENV_SHORTCUTS.items():
        if env.get(name):
            _set_path(cfg, dest, env[name], f"environment {name}={env[name]}")
    for name, value in env.items():
        if name.startswith("SKYSERVO__"):
            dest = tuple(p.lower() for p in name[len("SKYSERVO__"):].split("__"))
            where = f"environment {name}={value}"
            _set_path(cfg, dest, _value(value, dest, where), where)
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"--set {item}: expected SECTION.KEY=VALUE, e.g. --set vehicle_io.watchdog_s=0.5")
        k, v = item.split("=", 1)
        dest = tuple(k.split("."))
        if not all(dest):
            raise ConfigError(f"--set {item}: {k!r} is not a setting name (SECTION.KEY)")
        _set_path(cfg, dest, _value(v, dest, f"--set {item}"), f"--set {item}")
    if not cfg["zenoh"].get("router"):
        cfg["zenoh"]["router"] = _file_endpoint(cfg["zenoh"].get("config_file")) or DEFAULT_ROUTER
    return cfg


def _file_endpoint(path: str | None) -> str | None:
    """The first connect endpoint of a Zenoh client config file (JSON5), so its TLS endpoint is the
    one used unless --router says otherwise."""
    if not path:
        return None
    import zenoh  # here, not at the top: the config tools that never open a session stay light

    try:
        listed = json.loads(zenoh.Config.from_file(path).get_json("connect/endpoints"))
    except Exception as e:  # zenoh raises its own error type for unreadable and invalid files alike
        raise ConfigError(f"zenoh.config_file {path}: not a Zenoh config it can open "
                          f"({' '.join(str(e).split(' at ')[0].split())})") from None
    listed = listed.get("client") if isinstance(listed, dict) else listed
    return listed[0] if listed else None


def add_arguments(parser: argparse.ArgumentParser, router: bool | str = True) -> None:
    """The options every process shares. router: False leaves --router out (a command that starts its
    own router on a free port), a string is its help text."""
    parser.add_argument("--config", metavar="FILE",
                        help="YAML config file (default: $SKYSERVO_CONFIG, else the built-in defaults)")
    parser.add_argument("--vehicle-id", dest="vehicle_id", metavar="ID",
                        help=f"vehicle id in key expressions (default: $SKYSERVO_VEHICLE, else {DEFAULTS['vehicle']})")
    if router:
        parser.add_argument("--router", metavar="ENDPOINT", help=router if isinstance(router, str) else
                            f"Zenoh router endpoint (default: $SKYSERVO_ROUTER, else the --zenoh-config file's, else "
                            f"{DEFAULT_ROUTER})")
    parser.add_argument("--zenoh-config", dest="zenoh_config", metavar="FILE",
                        help="this process's Zenoh client config, e.g. DIR/control.json5 from `skyservo secrets "
                        "init` (TLS certificate, password; its endpoint unless --router) (default: $ZENOH_CONFIG)")
    parser.add_argument("--timing", choices=["lockstep", "realtime"],
                        help=f"time base (default: $SKYSERVO_TIMING, else {DEFAULTS['timing']['mode']})")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one config value (repeatable), e.g. --set vehicle_io.watchdog_s=0.5 or "
                        "--set control.policy.cruise_speed=1.5")


def from_args(args: argparse.Namespace) -> dict:
    sets = list(args.set)
    if args.vehicle_id:
        sets.append(f"vehicle={args.vehicle_id}")
    if getattr(args, "router", None):
        sets.append(f"zenoh.router={args.router}")
    if getattr(args, "secure", None):
        sets.append(f"zenoh.secrets={args.secure}")
    if getattr(args, "zenoh_config", None):
        sets.append(f"zenoh.config_file={args.zenoh_config}")
    if args.timing:
        sets.append(f"timing.mode={args.timing}")
    return load(args.config, sets)

"""A cruise speed and the limits that must follow it.

Three limits sit below a fast cruise: the policy's forward `max_speed[0]`, vehicle_io's `max_vx`
and the simulated airframe's `max_hspeed`. `with_speed` raises each one still at its default to
what the speed needs (never above the airframe's `airframe.top_speed`), and refuses (SpeedError) a
speed above the top speed or above a limit the user set: a limit is never lifted, and a speed never
clamped, in silence (a config whose cruise is above a limit is refused by the settings schema
itself, common/settings/). A limit counts as set by the user when it differs from its default (a
limit set to exactly its default value is lifted like the default).
"""
from __future__ import annotations

import copy

from common import config
from common.config import DEFAULTS

SIDESTEP_HEADROOM = 1.25  # the airframe's horizontal limit covers a sidestep on top of the cruise


class SpeedError(ValueError):
    """A speed the config's own limits forbid; the message names the limit."""


def _limits(cfg: dict) -> list[tuple[str, float, float, float]]:
    """(name, value in cfg, its default, what a cruise of 1 m/s needs of it) per limit."""
    fwd, default_fwd = cfg["control"]["policy"]["max_speed"][0], DEFAULTS["control"]["policy"]["max_speed"][0]
    return [("control.policy.max_speed[0]", float(fwd), default_fwd, 1.0),
            ("vehicle_io.max_vx", float(cfg["vehicle_io"]["max_vx"]), DEFAULTS["vehicle_io"]["max_vx"], 1.0),
            ("sim.max_hspeed", float(cfg["sim"]["max_hspeed"]), DEFAULTS["sim"]["max_hspeed"], SIDESTEP_HEADROOM)]


def cruise(cfg: dict) -> float:
    return float(cfg["control"]["policy"]["cruise_speed"])


def with_speed(cfg: dict, speed: float) -> dict:
    """A copy of cfg cruising at `speed`, its default limits raised as far as the speed needs."""
    if not speed > 0:
        raise SpeedError(f"speed {speed:g} m/s: expected a positive speed")
    top = float(cfg["airframe"]["top_speed"])
    if speed > top:
        raise SpeedError(f"speed {speed:g} m/s is above airframe.top_speed {top:g} m/s, the fastest this "
                         "airframe flies")
    out = copy.deepcopy(cfg)
    out["control"]["policy"]["cruise_speed"] = float(speed)
    for name, value, default, need in _limits(cfg):
        want = min(round(speed * need, 3), top)
        if value >= want:
            continue
        if value != default:
            raise SpeedError(f"speed {speed:g} m/s needs {name} >= {want:g}, which is set to {value:g}: "
                             f"raise it (--set {name.replace('[0]', '')}=...) or fly slower")
        if name.startswith("control."):
            m = list(out["control"]["policy"]["max_speed"])
            m[0] = want
            out["control"]["policy"]["max_speed"] = m
        else:
            section, key = name.split(".")
            out[section][key] = want
    try:
        return config.validate(out)
    except config.ConfigError as e:
        raise SpeedError("; ".join(e.lines)) from None


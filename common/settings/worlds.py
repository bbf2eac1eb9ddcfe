"""The `--world` presets: one switch for how hard the simulated world fights back (docs/world.md).

Each is a list of settings applied under the command line's own --set (an explicit --set wins).
Every preset flies the rigid airframe; `calm` with `--set sim.vehicle_model=kinematic` is the world
before the airframe existed (a level point, no wind, exact sensors).
"""
from __future__ import annotations

WORLDS: dict[str, dict[str, object]] = {
    "calm": {"sim.vehicle_model": "rigid", "world.wind_speed_mps": 0.0, "world.gust_sigma_mps": 0.0},
    "breezy": {"sim.vehicle_model": "rigid", "world.wind_speed_mps": 3.0, "world.gust_sigma_mps": 1.0},
    "gusty": {"sim.vehicle_model": "rigid", "world.wind_speed_mps": 5.0, "world.gust_sigma_mps": 2.0},
    "harsh": {"sim.vehicle_model": "rigid", "world.wind_speed_mps": 7.0, "world.gust_sigma_mps": 3.0},
}


def world_sets(name: str) -> list[str]:
    """The preset as --set items (KEY=VALUE), led by its name."""
    if name not in WORLDS:
        raise ValueError(f"unknown world {name!r} (available: {', '.join(WORLDS)})")
    return [f"world.preset={name}"] + [f"{k}={v}" for k, v in WORLDS[name].items()]

"""The `--world` presets: one switch for how hard the simulated world fights back (docs/world.md).

Each is a list of settings applied under the command line's own --set (an explicit --set wins).
Every preset flies the rigid airframe; `calm` with `--set sim.vehicle_model=kinematic` is the world
before the airframe existed (a level point, no wind, exact sensors).
"""
from __future__ import annotations

# PX4 SITL's GPS plugin and IMU defaults, as an EKF passes them on (docs/world.md, world-facts)
_PX4_SITL = {"world.estimate": True, "world.gps_bias_sigma_m": 1.0, "world.height_bias_sigma_m": 0.5,
             "world.position_noise_m": 0.05,
             "world.velocity_noise_mps": 0.05, "world.tilt_noise_deg": 0.2, "world.gyro_bias_dps": 0.5,
             "world.gyro_noise_dps": 0.05}
_GPS_RATE = {"world.position_hz": 5.0, "world.position_delay_s": 0.2}  # the position at a raw fix's rate

WORLDS: dict[str, dict[str, object]] = {
    "calm": {"sim.vehicle_model": "rigid", "world.wind_speed_mps": 0.0, "world.gust_sigma_mps": 0.0},
    "breezy": {"sim.vehicle_model": "rigid", "world.wind_speed_mps": 3.0, "world.gust_sigma_mps": 1.0, **_PX4_SITL},
    "gusty": {"sim.vehicle_model": "rigid", "world.wind_speed_mps": 5.0, "world.gust_sigma_mps": 2.0, **_PX4_SITL,
              "world.heading_bias_deg": 3.0, **_GPS_RATE},
    "harsh": {"sim.vehicle_model": "rigid", "world.wind_speed_mps": 7.0, "world.gust_sigma_mps": 3.0, **_PX4_SITL,
              "world.gps_bias_sigma_m": 2.0, "world.height_bias_sigma_m": 1.0, "world.heading_bias_deg": 5.0,
              **_GPS_RATE,
              "world.gps_dropouts_per_min": 1.0, "world.gps_dropout_s": 2.0},
}


def world_name(cfg: dict) -> str:
    """What a result calls the world it was flown in: the preset, else `kinematic` for the level point
    in still air with exact sensors (the world before the airframe), else `rigid` for the rigid
    airframe in that world, else `custom`."""
    w = cfg["world"]
    if w.get("preset"):
        return str(w["preset"])
    still = not w["wind_speed_mps"] and not w["gust_sigma_mps"] and not w["estimate"]
    if still:
        return "kinematic" if cfg["sim"]["vehicle_model"] == "kinematic" else "rigid"
    return "custom"


def world_sets(name: str) -> list[str]:
    """The preset as --set items (KEY=VALUE), led by its name."""
    if name not in WORLDS:
        raise ValueError(f"unknown world {name!r} (available: {', '.join(WORLDS)})")
    return [f"world.preset={name}"] + [f"{k}={v}" for k, v in WORLDS[name].items()]

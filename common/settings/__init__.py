"""The one settings schema: every setting's type, unit, range and default (msgspec Structs).

common/config.py layers the sources (file, environment, --set) over these defaults and validates
the result here; `skyservo config show` prints it with each value's source and `skyservo config
schema` writes its JSON Schema for editors. msgspec rather than pydantic: both give types, ranges,
unknown keys refused at every depth and a JSON Schema from one declaration, and every process
imports this at start, where msgspec costs a sixth of pydantic (docs/libraries.md).
"""
from __future__ import annotations

from typing import Annotated

import msgspec
from msgspec import Meta

from common.settings.base import Mismatch, Section
from common.settings.policy import (
    LAW_SETTINGS,
    METHODS,
    Control,
    DepthReactiveSettings,
    FlowBalanceSettings,
    FsvsSettings,
    PolicySettings,
    RadialFlowBalanceSettings,
)
from common.settings.sections import (
    DEFAULT_ROUTER,
    Airframe,
    Camera,
    Mission,
    Perception,
    Scheduling,
    Sim,
    Timing,
    VehicleIO,
    World,
    Zenoh,
)

__all__ = ["DEFAULT_ROUTER", "LAW_SETTINGS", "METHODS", "DepthReactiveSettings", "FlowBalanceSettings",
           "FsvsSettings", "PolicySettings", "RadialFlowBalanceSettings", "Section", "Settings"]


class Settings(Section):
    """Every process's settings (the YAML file's top level)."""

    vehicle: Annotated[str, Meta(pattern=r"^[A-Za-z0-9_-]{1,64}$", description="vehicle id in key expressions")] = \
        "uav1"
    zenoh: Annotated[Zenoh, Meta(description="the Zenoh session")] = msgspec.field(default_factory=Zenoh)
    timing: Annotated[Timing, Meta(description="time base and staleness")] = msgspec.field(default_factory=Timing)
    camera: Annotated[Camera, Meta(description="the forward camera")] = msgspec.field(default_factory=Camera)
    sim: Annotated[Sim, Meta(description="the simulator (sim_bridge)")] = msgspec.field(default_factory=Sim)
    perception: Annotated[Perception, Meta(description="mask and optical flow")] = \
        msgspec.field(default_factory=Perception)
    mission: Annotated[Mission, Meta(description="the goals control accepts")] = msgspec.field(default_factory=Mission)
    control: Annotated[Control, Meta(description="the controller")] = msgspec.field(default_factory=Control)
    vehicle_io: Annotated[VehicleIO, Meta(description="clamps, watchdog, vehicle backend")] = \
        msgspec.field(default_factory=VehicleIO)
    airframe: Annotated[Airframe, Meta(description="the vehicle's physical limits")] = \
        msgspec.field(default_factory=Airframe)
    scheduling: Annotated[Scheduling, Meta(description="CPU priority and cores of the vehicle-side processes")] = \
        msgspec.field(default_factory=Scheduling)
    world: Annotated[World, Meta(description="wind and the state estimate's errors in the simulated world")] = \
        msgspec.field(default_factory=World)

    def __post_init__(self):
        w = self.world
        if (w.wind_speed_mps > 0 or w.gust_sigma_mps > 0) and self.sim.vehicle_model != "rigid":
            raise Mismatch("world.wind_speed_mps", "wind acts through drag, which the kinematic point has none of: "
                           "set sim.vehicle_model rigid (every --world preset does)")
        top = self.airframe.top_speed
        limits = {"control.policy.cruise_speed": self.control.policy.cruise_speed,
                  "control.policy.max_speed[0]": self.control.policy.max_speed[0],
                  "control.policy.max_speed[1]": self.control.policy.max_speed[1],
                  "vehicle_io.max_vx": self.vehicle_io.max_vx, "vehicle_io.max_vy": self.vehicle_io.max_vy,
                  "sim.max_hspeed": self.sim.max_hspeed}
        for name, value in limits.items():
            if value > top:
                raise Mismatch(name.split("[")[0], f"{name} {value:g} m/s is above airframe.top_speed {top:g} m/s, "
                               "the fastest this airframe flies")
        cruise = self.control.policy.cruise_speed
        for name, value in (("vehicle_io.max_vx", self.vehicle_io.max_vx), ("sim.max_hspeed", self.sim.max_hspeed)):
            if cruise > value:
                raise Mismatch("control.policy.cruise_speed", f"control.policy.cruise_speed {cruise:g} m/s is above "
                               f"{name} {value:g} m/s: it would be clamped in silence (skyservo demo|bench --speed "
                               "raises both)")

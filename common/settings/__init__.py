"""The one settings schema: every setting's type, unit, range and default (pydantic v2 models).

common/config.py layers the sources (file, environment, --set) over these defaults and validates
the result here; `skyservo config show` prints it with each value's source and `skyservo config
schema` writes its JSON Schema for editors. pydantic, because it gives ranges, `extra="forbid"`
at every depth and the JSON Schema from one declaration (docs/libraries.md has the start-up cost).
"""
from __future__ import annotations

from pydantic import Field, model_validator

from common.settings.base import Section, setting
from common.settings.policy import (
    LAW_SETTINGS,
    METHODS,
    Control,
    DepthReactiveSettings,
    FlowBalanceSettings,
    FsvsSettings,
    PolicySettings,
    RadialFlowBalanceSettings,
    mismatch,
)
from common.settings.sections import (
    DEFAULT_ROUTER,
    Airframe,
    Camera,
    Mission,
    Perception,
    Sim,
    Timing,
    VehicleIO,
    Zenoh,
)

__all__ = ["DEFAULT_ROUTER", "LAW_SETTINGS", "METHODS", "DepthReactiveSettings", "FlowBalanceSettings",
           "FsvsSettings", "PolicySettings", "RadialFlowBalanceSettings", "Section", "Settings"]


class Settings(Section):
    """Every process's settings (the YAML file's top level)."""

    vehicle: str = setting("uav1", "vehicle id in key expressions", pattern=r"^[A-Za-z0-9_-]{1,64}$")
    zenoh: Zenoh = Field(default_factory=Zenoh, description="the Zenoh session")
    timing: Timing = Field(default_factory=Timing, description="time base and staleness")
    camera: Camera = Field(default_factory=Camera, description="the forward camera")
    sim: Sim = Field(default_factory=Sim, description="the simulator (sim_bridge)")
    perception: Perception = Field(default_factory=Perception, description="mask and optical flow")
    mission: Mission = Field(default_factory=Mission, description="the goals control accepts")
    control: Control = Field(default_factory=Control, description="the controller")
    vehicle_io: VehicleIO = Field(default_factory=VehicleIO, description="clamps, watchdog, vehicle backend")
    airframe: Airframe = Field(default_factory=Airframe, description="the vehicle's physical limits")

    @model_validator(mode="after")
    def _within_the_airframe(self):
        top = self.airframe.top_speed
        limits = {"control.policy.cruise_speed": self.control.policy.cruise_speed,
                  "control.policy.max_speed[0]": self.control.policy.max_speed[0],
                  "control.policy.max_speed[1]": self.control.policy.max_speed[1],
                  "vehicle_io.max_vx": self.vehicle_io.max_vx, "vehicle_io.max_vy": self.vehicle_io.max_vy,
                  "sim.max_hspeed": self.sim.max_hspeed}
        for name, value in limits.items():
            if value > top:
                raise mismatch(name.split("[")[0], f"{name} {value:g} m/s is above airframe.top_speed {top:g} m/s, "
                               "the fastest this airframe flies")
        cruise = self.control.policy.cruise_speed
        for name, value in (("vehicle_io.max_vx", self.vehicle_io.max_vx), ("sim.max_hspeed", self.sim.max_hspeed)):
            if cruise > value:
                raise mismatch("control.policy.cruise_speed", f"control.policy.cruise_speed {cruise:g} m/s is above "
                               f"{name} {value:g} m/s: it would be clamped in silence (skyservo demo|bench --speed "
                               "raises both)")
        return self

"""Vehicle backends: the only code that talks to a vehicle.

`sim` forwards setpoints over Zenoh to sim_bridge (lockstep or real time); `mavlink` drives a
PX4 or ArduPilot autopilot (services/vehicle_io/mavlink_backend.py). Both take send(cmd),
request("engage" | "release"), status(), position_from_home_enu() and close().
"""
from __future__ import annotations

from common.bus import Bus
from common.messages import VelocityCommand


class SimBackend:
    name = "sim"

    def __init__(self, bus: Bus):
        self._pub = bus.command("setpoint")

    def send(self, cmd: VelocityCommand) -> None:
        self._pub.send(cmd)

    def request(self, action: str) -> None:
        """The sim flies whatever it is sent: nothing to arm or switch."""

    def status(self) -> dict:
        return {"link": "sim", "armed": True, "autopilot_mode": "", "engaged": True, "error": ""}

    def position_from_home_enu(self):
        return None  # the sim's position is ground truth, which vehicle_io must not read

    def close(self) -> None:
        pass


def make_backend(name: str, bus: Bus, cfg: dict, counters, log):
    if name == "sim":
        return SimBackend(bus)
    if name == "mavlink":
        from services.vehicle_io.mavlink_backend import MavlinkBackend
        return MavlinkBackend(bus, cfg, counters, log)
    raise ValueError(f"unknown vehicle backend {name!r} (available: sim, mavlink)")

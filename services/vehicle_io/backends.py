"""Vehicle backends: the only code that talks to a vehicle.

`sim` forwards setpoints over Zenoh to sim_bridge (lockstep or real time); `mavlink` drives a
PX4 or ArduPilot autopilot (services/vehicle_io/mavlink_backend.py). Both take send(cmd),
request("engage" | "release"), status(), position_from_home_enu() and close(); a request,
failed or not, ends by counting "<action>_done", which is how a requester knows its answer came.
"""
from __future__ import annotations

from common.bus import Bus
from common.messages import VelocityCommand


class SimBackend:
    name = "sim"

    def __init__(self, bus: Bus, counters):
        self._pub = bus.command("setpoint")
        self._counters = counters

    def send(self, cmd: VelocityCommand) -> None:
        self._pub.send(cmd)

    def request(self, action: str) -> None:
        """The sim flies whatever it is sent: nothing to arm or switch, done at once."""
        self._counters.inc(f"{action}_done")

    def status(self) -> dict:
        return {"link": "sim", "armed": True, "autopilot_mode": "", "engaged": True, "error": ""}

    def position_from_home_enu(self):
        return None  # the sim's position is ground truth, which vehicle_io must not read

    def close(self) -> None:
        pass


def make_backend(name: str, bus: Bus, cfg: dict, counters, log):
    if name == "sim":
        return SimBackend(bus, counters)
    if name == "mavlink":
        from services.vehicle_io.mavlink_backend import MavlinkBackend
        return MavlinkBackend(bus, cfg, counters, log)
    raise ValueError(f"unknown vehicle backend {name!r} (available: sim, mavlink)")

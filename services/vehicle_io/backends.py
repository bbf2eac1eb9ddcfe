"""Vehicle backends: the only code that talks to a vehicle. `sim` forwards over Zenoh to sim_bridge."""
from __future__ import annotations

from common.bus import Bus
from common.messages import VelocityCommand


class SimBackend:
    name = "sim"

    def __init__(self, bus: Bus):
        self._pub = bus.command("setpoint")

    def send(self, cmd: VelocityCommand) -> None:
        self._pub.send(cmd)

    def close(self) -> None:
        pass


def make_backend(name: str, bus: Bus):
    if name == "sim":
        return SimBackend(bus)
    raise ValueError(f"unknown vehicle backend {name!r} (available: sim)")

"""Command limits and the watchdog: the last line before the vehicle, pure logic."""
from __future__ import annotations

from dataclasses import dataclass

from common.messages import VelocityCommand


@dataclass(frozen=True)
class Limits:
    max_vx: float
    max_vy: float
    max_vz: float
    max_yaw_rate: float

    @classmethod
    def from_config(cls, c: dict) -> "Limits":
        return cls(c["max_vx"], c["max_vy"], c["max_vz"], c["max_yaw_rate"])

    def clamp(self, cmd: VelocityCommand) -> tuple[VelocityCommand, bool]:
        """Command with every axis inside its limit, and whether anything was cut."""
        def cut(v, m):
            return max(-m, min(m, v))
        out = VelocityCommand(header=cmd.header, vx=cut(cmd.vx, self.max_vx), vy=cut(cmd.vy, self.max_vy),
                              vz=cut(cmd.vz, self.max_vz), yaw_rate=cut(cmd.yaw_rate, self.max_yaw_rate),
                              mode=cmd.mode, failsafe=cmd.failsafe, answers_seq=cmd.answers_seq)
        changed = (out.vx, out.vy, out.vz, out.yaw_rate) != (cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate)
        return out, changed


class Watchdog:
    """Trips when no valid command came for `timeout_s` on the given time base."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.last_ns: int | None = None

    def feed(self, now_ns: int) -> None:
        self.last_ns = now_ns

    def tripped(self, now_ns: int) -> bool:
        return self.last_ns is None or (now_ns - self.last_ns) * 1e-9 > self.timeout_s


def hover(header, answers_seq: int, mode: str = "failsafe") -> VelocityCommand:
    return VelocityCommand(header=header, mode=mode, failsafe=True, answers_seq=answers_seq)

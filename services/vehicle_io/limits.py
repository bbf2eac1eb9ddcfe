"""Command limits and the watchdog: the last line before the vehicle, pure logic."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from common.geometry import body_frd_to_enu, enu_to_body_frd
from common.messages import VelocityCommand


@dataclass(frozen=True)
class Limits:
    max_vx: float
    max_vy: float
    max_vz: float
    max_yaw_rate: float

    @classmethod
    def from_config(cls, c: dict) -> Limits:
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


@dataclass(frozen=True)
class Fence:
    """Minimum altitude above the take-off point and a radius around home, both in metres.

    A setpoint is cut so that flying it for `horizon_s` keeps the vehicle inside: the descent
    rate near the floor and the outward speed near the fence shrink to zero at the limit (and
    turn into a return beyond it)."""
    min_alt_m: float
    radius_m: float
    horizon_s: float = 1.0

    @classmethod
    def from_config(cls, c: dict) -> Fence:
        return cls(float(c["min_alt_m"]), float(c["geofence_m"]))

    def apply(self, cmd: VelocityCommand, pos_enu, yaw_enu: float) -> tuple[VelocityCommand, list[str]]:
        """-> command inside the fence, and which limits cut it ("min_alt", "geofence")."""
        vx, vy, vz = cmd.vx, cmd.vy, cmd.vz
        cuts: list[str] = []
        max_down = (float(pos_enu[2]) - self.min_alt_m) / self.horizon_s  # FRD: vz > 0 descends
        if vz > max_down:
            vz, cuts = max_down, cuts + ["min_alt"]
        e, n = float(pos_enu[0]), float(pos_enu[1])
        d = math.hypot(e, n)
        if d > 0:
            v_enu = body_frd_to_enu(vx, vy, 0.0, yaw_enu)
            out = (v_enu[0] * e + v_enu[1] * n) / d
            max_out = (self.radius_m - d) / self.horizon_s
            if out > max_out:
                v_enu[:2] -= (out - max_out) * np.array([e, n]) / d
                vx, vy = (float(x) for x in enu_to_body_frd(v_enu, yaw_enu)[:2])
                cuts.append("geofence")
        if not cuts:
            return cmd, cuts
        return dataclasses.replace(cmd, vx=vx, vy=vy, vz=vz), cuts

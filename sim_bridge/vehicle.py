"""Kinematic 4-DoF quadrotor that tracks body-frame velocity + yaw-rate setpoints (sim.vehicle_model
kinematic; the rigid body is sim_bridge/airframe.py).

State: position ENU (3,), yaw_enu (rad, CCW from +x), velocity ENU (3,), yaw_rate (rad/s,
FRD sign like the command: positive = turning right; yaw_rate_enu = -yaw_rate).
Response: first order toward the commanded velocity (time constant tau) with an
acceleration cap; the FRD command is turned into ENU with the heading of every sub-step,
so a constant "forward" command follows the turning nose. Exact exponential update per
sub-step (no Euler lag), trapezoidal position update. Roll and pitch are not simulated:
the camera stays level; attitude() can report the tilt a real quad would need.
"""
from __future__ import annotations

import math

import numpy as np

from common.geometry import body_frd_to_enu, enu_to_body_frd, wrap_pi

GRAVITY = 9.81


class Airframe:
    """What every simulated airframe offers the sim: the setpoint limits and the frames of its state.
    A subclass has position, velocity (ENU), yaw_enu, yaw_rate (FRD), the max_* limits and step()."""

    RADIUS = 0.3  # collision sphere, metres
    tilt_rates = (0.0, 0.0)  # roll and pitch rates: a kinematic point stays level

    @property
    def yaw_rate_enu(self) -> float:
        return -self.yaw_rate

    @property
    def velocity_frd(self) -> np.ndarray:
        return enu_to_body_frd(self.velocity, self.yaw_enu)

    def limit(self, cmd_frd) -> tuple[float, float, float, float]:
        """Clip a (vx, vy, vz, yaw_rate) FRD command to the limits; non-finite entries -> 0 (hover)."""
        vx, vy, vz, r = (float(c) if math.isfinite(float(c)) else 0.0 for c in cmd_frd)
        hs = math.hypot(vx, vy)
        if hs > self.max_hspeed:  # scale, don't clip per axis: keeps the commanded direction
            vx, vy = vx * self.max_hspeed / hs, vy * self.max_hspeed / hs
        vz = min(max(vz, -self.max_vspeed), self.max_vspeed)
        r = min(max(r, -self.max_yaw_rate), self.max_yaw_rate)
        return vx, vy, vz, r


class Vehicle(Airframe):

    def __init__(self, position, yaw_enu: float = 0.0, *, tau: float = 0.3, tau_yaw: float | None = None,
                 max_accel: float = 4.0, max_hspeed: float = 5.0, max_vspeed: float = 2.0,
                 max_yaw_rate: float = 1.5, substep: float = 0.02):
        if tau <= 0 or substep <= 0:
            raise ValueError("Vehicle: tau and substep must be positive")
        self.tau = float(tau)
        self.tau_yaw = float(tau if tau_yaw is None else tau_yaw)
        self.max_accel, self.max_hspeed, self.max_vspeed = float(max_accel), float(max_hspeed), float(max_vspeed)
        self.max_yaw_rate, self.substep = float(max_yaw_rate), float(substep)
        self.reset(position, yaw_enu)

    def reset(self, position, yaw_enu: float = 0.0) -> None:
        self.position = np.array(position, dtype=np.float64).reshape(3)
        self.yaw_enu = wrap_pi(float(yaw_enu))
        self.velocity = np.zeros(3)
        self.yaw_rate = 0.0
        self.accel = np.zeros(3)  # ENU acceleration of the last sub-step (for attitude())

    @property
    def airspeed(self) -> float:
        """No air here: the ground speed."""
        return float(np.linalg.norm(self.velocity))

    def step(self, cmd_frd, dt: float) -> None:
        """Advance dt seconds holding the FRD command (vx fwd, vy right, vz down m/s, yaw_rate right rad/s)."""
        if dt <= 0:
            return
        vx, vy, vz, r_cmd = self.limit(cmd_frd)
        n = max(1, math.ceil(dt / self.substep - 1e-9))
        h = dt / n
        k_v = 1.0 - math.exp(-h / self.tau)
        k_r = 1.0 - math.exp(-h / self.tau_yaw)
        dv_max = self.max_accel * h
        for _ in range(n):
            target = body_frd_to_enu(vx, vy, vz, self.yaw_enu)
            dv = (target - self.velocity) * k_v
            norm = float(np.linalg.norm(dv))
            if norm > dv_max:
                dv *= dv_max / norm
            v_new = self.velocity + dv
            self.position = self.position + 0.5 * (self.velocity + v_new) * h
            self.accel = dv / h
            self.velocity = v_new
            r_new = self.yaw_rate + (r_cmd - self.yaw_rate) * k_r
            self.yaw_enu = wrap_pi(self.yaw_enu - 0.5 * (self.yaw_rate + r_new) * h)  # FRD right = ENU clockwise
            self.yaw_rate = r_new

    def attitude(self, tilt: bool = False) -> tuple[float, float, float]:
        """(roll, pitch, yaw_enu) rad. Roll/pitch are 0 (level sim) unless tilt: then the tilt that
        produces the last horizontal acceleration (FRD sense: roll + = right side down, pitch + = nose up)."""
        if not tilt:
            return 0.0, 0.0, self.yaw_enu
        a = enu_to_body_frd(self.accel, self.yaw_enu)
        return math.atan2(a[1], GRAVITY), -math.atan2(a[0], GRAVITY), self.yaw_enu

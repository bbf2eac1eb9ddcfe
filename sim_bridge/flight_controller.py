"""The autopilot's cascade, in the PX4 manner, run inside every physics step of the rigid airframe.

velocity (PI, on a reference that follows the setpoint as a critically damped second order
with its acceleration limited to `max_accel`, that acceleration fed forward: PX4's jerk-limited
trajectory generator in spirit) -> the thrust vector, tilt-limited with the vertical part first (PX4's
priority: hold altitude, give up horizontal acceleration) -> the attitude (geometric error on
SO(3), Lee et al. 2010; yaw from the integrated yaw-rate setpoint) -> body rates (P with the
gyroscopic term) -> torques, within the airframe's limits. The integrator stops growing while the
tilt limit holds the output (anti-windup), so a headwind beyond the limit does not wind it up.
Gains are PX4's defaults where they have a meaning here (MPC_XY_VEL_P_ACC 1.8, MC_ROLL_P 6.5,
MC_YAW_P 2.8); the velocity integrator is stiffer than PX4's 0.4 so a steady wind is rejected
in a few seconds rather than ten.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import cross3, wrap_pi

GRAVITY = 9.81
YAW_LEAD_MAX = 0.05  # rad: the yaw setpoint leads the heading by at most this (a lagging turn does not wind it up)


@dataclass(frozen=True)
class Gains:
    vel_p_xy: float = 1.8  # 1/s
    vel_i_xy: float = 2.0  # 1/s^2
    vel_p_z: float = 4.0
    vel_i_z: float = 2.0
    att_p: tuple[float, float, float] = (6.5, 6.5, 2.8)  # 1/s: rate setpoint per rad of attitude error
    rate_p: tuple[float, float, float] = (20.0, 20.0, 8.0)  # 1/s: angular acceleration per rad/s of rate error
    i_limit: float = 7.0  # m/s^2 the integrator may contribute: g tan(35 deg), all the tilt can give
    ref_omega: float = 4.0  # rad/s: how fast the velocity reference follows a setpoint step


class FlightController:
    def __init__(self, params, gains: Gains):
        self.p, self.g = params, gains
        self._J = np.array(params.inertia_kgm2, float)
        self._tan_tilt = math.tan(math.radians(params.tilt_max_deg))
        self._att_p, self._rate_p = np.array(gains.att_p), np.array(gains.rate_p)
        self._torque_max = np.array(params.max_torque_nm, float)
        self.reset(np.zeros(3), 0.0)

    def reset(self, velocity, yaw_enu: float) -> None:
        self.v_ref = np.array(velocity, float)
        self.a_ref = np.zeros(3)
        self.integral = np.zeros(3)  # m/s^2
        self.yaw_sp = float(yaw_enu)
        self.tilt_limited = False

    def update(self, v_sp, yaw_rate_enu_sp: float, body, h: float) -> tuple[float, np.ndarray]:
        """Thrust (N) and body torques (forward-left-up, N m) for one step of h seconds."""
        p, g = self.p, self.g
        w = g.ref_omega  # the reference: critically damped second order, acceleration-limited
        self.a_ref = self.a_ref + (w * w * (np.asarray(v_sp, float) - self.v_ref) - 2.0 * w * self.a_ref) * h
        a = float(np.linalg.norm(self.a_ref))
        if a > p.max_accel:
            self.a_ref *= p.max_accel / a
        self.v_ref = self.v_ref + self.a_ref * h
        err = self.v_ref - body.velocity
        kp = np.array([g.vel_p_xy, g.vel_p_xy, g.vel_p_z])
        ki = np.array([g.vel_i_xy, g.vel_i_xy, g.vel_i_z])
        grow = ki * err * h
        if self.tilt_limited:
            grow[:2] = 0.0
        self.integral = np.clip(self.integral + grow, -g.i_limit, g.i_limit)
        acc = self.a_ref + kp * err + self.integral
        f = p.mass_kg * acc
        f[2] = min(max(f[2] + p.mass_kg * GRAVITY, 0.2 * p.mass_kg * GRAVITY), p.max_thrust_n)
        fh = math.hypot(f[0], f[1])
        fh_max = min(f[2] * self._tan_tilt, math.sqrt(max(p.max_thrust_n ** 2 - f[2] ** 2, 0.0)))
        self.tilt_limited = fh > fh_max
        if self.tilt_limited:
            f[:2] *= fh_max / fh
        z_d = f / np.linalg.norm(f)
        yaw = math.atan2(body.R[1, 0], body.R[0, 0])
        self.yaw_sp = yaw + max(-YAW_LEAD_MAX, min(YAW_LEAD_MAX, wrap_pi(self.yaw_sp + yaw_rate_enu_sp * h - yaw)))
        x_c = np.array([math.cos(self.yaw_sp), math.sin(self.yaw_sp), 0.0])
        y_d = cross3(z_d, x_c)
        y_d /= np.linalg.norm(y_d)
        R_d = np.stack([cross3(y_d, z_d), y_d, z_d], axis=1)
        R = body.R
        E = R_d.T @ R - R.T @ R_d
        e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
        w_sp = -self._att_p * e_R + R.T @ np.array([0.0, 0.0, yaw_rate_enu_sp])
        w = body.rates
        torque = self._J * self._rate_p * (w_sp - w) + cross3(w, self._J * w)
        torque = np.clip(torque, -self._torque_max, self._torque_max)
        thrust = min(max(float(f @ R[:, 2]), 0.0), p.max_thrust_n)
        return thrust, torque

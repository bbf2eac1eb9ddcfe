"""A rigid-body multirotor behind the kinematic Vehicle's interface (body velocity + yaw rate in).

The body (mass, inertia, thrust along its up axis, three torques) is pushed by gravity and by an
air drag linear plus quadratic in the airspeed (the velocity relative to the air, so wind acts
through it); motors follow their commands through a first-order lag. Its flight controller
(sim_bridge/flight_controller.py) runs inside every physics step, as PX4's does on the
autopilot. Integration: semi-implicit Euler at `airframe.physics_hz` (velocity first, then
position; body rates first, then the rotation by their exact exponential), cheap enough in
numpy for a few hundred Hz (deploy/studies/airframe_cost.py measures it against pybullet's own).

Frames: world ENU; the body's axes forward-left-up (R: body -> world); roll and pitch reported
in the FRD sense of common.messages.Attitude. The quadratic drag is derived from the top speed:
at the tilt limit with thrust holding altitude the horizontal force m g tan(tilt) equals the
drag at `airframe.top_speed`, so the two numbers cannot disagree.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import attitude_of, body_frd_to_enu, body_rotation_world, cross3
from sim_bridge.flight_controller import FlightController, Gains
from sim_bridge.vehicle import Airframe

GRAVITY = 9.81


@dataclass(frozen=True)
class AirframeParams:
    mass_kg: float = 1.5
    inertia_kgm2: tuple[float, float, float] = (0.029, 0.029, 0.055)  # a 450-size quad with a battery
    thrust_to_weight: float = 2.0
    max_torque_nm: tuple[float, float, float] = (1.5, 1.5, 0.25)  # roll, pitch, yaw (yaw: rotor drag torque)
    motor_tau_s: float = 0.03
    drag_linear: float = 0.15  # N per m/s of airspeed (rotor drag)
    top_speed: float = 18.0  # m/s of airspeed at the tilt limit, level flight
    tilt_max_deg: float = 35.0
    max_accel: float = 4.0  # the velocity setpoint's slew limit, m/s^2 (PX4's MPC_ACC_HOR)
    physics_hz: float = 250.0

    @property
    def max_thrust_n(self) -> float:
        return self.thrust_to_weight * self.mass_kg * GRAVITY

    @property
    def drag_quadratic(self) -> float:
        """N per (m/s)^2, from the top speed at the tilt limit."""
        f = self.mass_kg * GRAVITY * math.tan(math.radians(self.tilt_max_deg))
        c2 = (f - self.drag_linear * self.top_speed) / self.top_speed ** 2
        if c2 < 0:
            raise ValueError(f"airframe: drag_linear {self.drag_linear} alone stops the vehicle below "
                             f"top_speed {self.top_speed} m/s")
        return c2

    @classmethod
    def from_settings(cls, af: dict, max_accel: float) -> AirframeParams:
        return cls(mass_kg=af["mass_kg"], thrust_to_weight=af["thrust_to_weight"], drag_linear=af["drag_linear"],
                   top_speed=af["top_speed"], tilt_max_deg=af["tilt_max_deg"], physics_hz=af["physics_hz"],
                   max_accel=max_accel)


class RigidVehicle(Airframe):
    """Same attributes and methods as sim_bridge.vehicle.Vehicle; roll and pitch are flown."""

    def __init__(self, position, yaw_enu: float = 0.0, *, params: AirframeParams | None = None,
                 max_hspeed: float = 5.0, max_vspeed: float = 2.0, max_yaw_rate: float = 1.5,
                 gains: Gains | None = None):
        self.params = params or AirframeParams()
        self.max_hspeed, self.max_vspeed, self.max_yaw_rate = float(max_hspeed), float(max_vspeed), float(max_yaw_rate)
        self.substep = 1.0 / self.params.physics_hz
        self._c2 = self.params.drag_quadratic
        self._J = np.array(self.params.inertia_kgm2, float)
        self.controller = FlightController(self.params, gains or Gains())
        self.wind = np.zeros(3)  # ENU air velocity at the vehicle, set by the world each step
        self.reset(position, yaw_enu)

    def reset(self, position, yaw_enu: float = 0.0) -> None:
        self.position = np.array(position, dtype=np.float64).reshape(3)
        self.velocity = np.zeros(3)
        self.R = body_rotation_world(0.0, 0.0, float(yaw_enu))
        self.rates = np.zeros(3)  # body angular velocity, forward-left-up, rad/s
        self.thrust = self.params.mass_kg * GRAVITY  # trimmed hover
        self.torque = np.zeros(3)
        self.accel = np.zeros(3)
        self.controller.reset(self.velocity, float(yaw_enu))

    # --- the kinematic Vehicle's interface -------------------------------------------------------
    @property
    def yaw_enu(self) -> float:
        return math.atan2(self.R[1, 0], self.R[0, 0])

    @property
    def yaw_rate(self) -> float:
        """FRD sign (positive turning right): minus the Euler yaw rate."""
        roll, pitch, _ = attitude_of(self.R)
        q, r = self.rates[1], self.rates[2]
        return -float((q * math.sin(roll) + r * math.cos(roll)) / max(math.cos(pitch), 1e-3))

    @property
    def tilt_rates(self) -> tuple[float, float]:
        """(roll rate, pitch rate) rad/s, FRD sense (pitch + = nose up): the Euler rates of the body rates."""
        roll, pitch, _ = attitude_of(self.R)
        p, q, r = self.rates
        roll_rate = p + (q * math.sin(roll) + r * math.cos(roll)) * math.tan(-pitch)
        return float(roll_rate), -float(q * math.cos(roll) - r * math.sin(roll))

    @property
    def airspeed(self) -> float:
        return float(np.linalg.norm(self.velocity - self.wind))

    def attitude(self, tilt: bool = False) -> tuple[float, float, float]:
        """(roll, pitch, yaw_enu) rad, flown (tilt is the kinematic model's option; here always true)."""
        return attitude_of(self.R)

    def step(self, cmd_frd, dt: float) -> None:
        """Advance dt seconds holding the FRD command (vx fwd, vy right, vz down m/s, yaw_rate right rad/s)."""
        if dt <= 0:
            return
        vx, vy, vz, r_cmd = self.limit(cmd_frd)
        n = max(1, math.ceil(dt / self.substep - 1e-9))
        h = dt / n
        for _ in range(n):
            v_sp = body_frd_to_enu(vx, vy, vz, self.yaw_enu)  # the heading turns under the command
            thrust_cmd, torque_cmd = self.controller.update(v_sp, -r_cmd, self, h)
            self._integrate(thrust_cmd, torque_cmd, h)

    def _force(self, thrust_cmd: float, torque_cmd: np.ndarray, h: float) -> np.ndarray:
        """The motors one step on toward their commands; thrust plus drag in ENU (not gravity), N."""
        p = self.params
        k = 1.0 - math.exp(-h / p.motor_tau_s)
        self.thrust += (thrust_cmd - self.thrust) * k
        self.torque += (torque_cmd - self.torque) * k
        air = self.velocity - self.wind
        return self.R[:, 2] * self.thrust - (p.drag_linear + self._c2 * float(np.linalg.norm(air))) * air

    def _integrate(self, thrust_cmd: float, torque_cmd: np.ndarray, h: float) -> None:
        p = self.params
        force = self._force(thrust_cmd, torque_cmd, h)
        force[2] -= p.mass_kg * GRAVITY
        self.accel = force / p.mass_kg
        v_new = self.velocity + self.accel * h
        self.position = self.position + 0.5 * (self.velocity + v_new) * h
        self.velocity = v_new
        w = self.rates
        self.rates = w + (self.torque - cross3(w, self._J * w)) / self._J * h
        self.R = self.R @ _exp_so3(self.rates * h)


def _exp_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation by the vector phi (Rodrigues): exact for a rate held over the step, stays orthonormal."""
    a = float(np.linalg.norm(phi))
    if a < 1e-12:
        return np.eye(3)
    x, y, z = phi / a
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * (K @ K)

"""The state estimate a companion computer gets from an autopilot, and the raw GPS beside it.

A PX4 hands the companion its EKF's output (position, velocity, attitude at 30-50 Hz), not raw GPS.
The EKF cannot see the GPS receiver's own slowly wandering bias, so its position carries it; it
smooths the noise. Error models (world-facts: PX4 SITL's GPS plugin, rotors_simulator's IMU):
- position: a first-order Gauss-Markov bias per axis (stationary sigma `gps_bias_sigma_m`
  horizontally, correlation time `gps_bias_tau_s`, started from its stationary distribution) plus
  white noise `position_noise_m`. The height is the barometer's, as PX4's EKF takes it by default
  (EKF2_HGT_REF): its own bias, `height_bias_sigma_m`, same time scale. A raw GPS fix carries the
  GPS bias on all three axes, twice the horizontal vertically;
- velocity: white noise `velocity_noise_mps` per axis;
- heading: a constant bias of `heading_bias_deg` (sign drawn), the magnetometer near steel;
- roll and pitch: an error of sigma `tilt_noise_deg` that wanders, a first-order Gauss-Markov
  process of correlation time `tilt_tau_s`: the EKF integrates the gyro (whose white noise,
  3.4e-4 rad/s/sqrt(Hz), moves the attitude by 0.003 deg in 20 ms) and corrects the tilt slowly
  from the accelerometer. White per sample, 0.2 deg was 0.28 deg between two frames (0.79 px of
  false flow at f = 160 px), rectified into every frame: in real time the loop retreated from walls of it
  (head_on in gusty at 20 Hz: 209 retreat frames; without the tilt error, 0). The yaw rate: a
  turn-on gyro bias of `gyro_bias_dps` (sign drawn) and white noise `gyro_noise_dps`;
- GPS dropouts (`gps_dropouts_per_min`, each `gps_dropout_s` long): the raw fixes stop and the
  estimate dead-reckons, its position drifting with a velocity error drawn at the outage's start.
The estimate's position reaches the companion at `position_hz`, `position_delay_s` after the
instant it describes (stamped with that instant); attitude at `attitude_hz`. Raw fixes: 5 Hz,
`gps_delay_s` late, silent during a dropout. Every draw comes from one seeded generator in step
order, so a lockstep flight's errors repeat.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RAW_GPS_HZ = 5.0
DROPOUT_DRIFT_MPS = 0.3  # sigma of the dead-reckoning velocity error during an outage


@dataclass(frozen=True)
class Sample:
    """One published sample: the instant it describes, and the truth-with-errors at it."""
    t: float
    position: np.ndarray
    velocity: np.ndarray
    roll: float
    pitch: float
    yaw: float
    yaw_rate: float
    roll_rate: float = 0.0
    pitch_rate: float = 0.0


class Estimator:
    def __init__(self, w: dict, seed: int):
        self.w = w
        self.rng = np.random.default_rng([seed, 0x45535449])  # a stream of its own
        self.tau = float(w["gps_bias_tau_s"])
        self.sigma_b = float(w["gps_bias_sigma_m"]) * np.array([1.0, 1.0, 2.0])  # the raw fixes' (GPS)
        self.bias = self.sigma_b * self.rng.standard_normal(3)
        self.sigma_h = float(w["height_bias_sigma_m"])
        self.height_bias = self.sigma_h * float(self.rng.standard_normal())
        sign = self.rng.choice([-1.0, 1.0], 2)
        self.heading_bias = sign[0] * math.radians(float(w["heading_bias_deg"]))
        self.gyro_bias = sign[1] * math.radians(float(w["gyro_bias_dps"]))
        self.sigma_t, self.tau_t = math.radians(float(w["tilt_noise_deg"])), float(w["tilt_tau_s"])
        self.tilt_error = self.sigma_t * self.rng.standard_normal(2)  # roll, pitch: stationary from the start
        self.drift = np.zeros(3)  # dead-reckoning error accumulated in outages (kept after: the EKF re-converges
        self.drift_v = np.zeros(3)  # slowly, modelled as the bias does)
        self.outage_left = 0.0
        self.outages = 0
        self.t = 0.0

    @property
    def in_outage(self) -> bool:
        return self.outage_left > 0.0

    def step(self, dt: float) -> None:
        """Advance the error processes by dt seconds."""
        if dt <= 0:
            return
        self.t += dt
        if self.tau > 0 and (self.sigma_b.any() or self.sigma_h):
            a = math.exp(-dt / self.tau)
            self.bias = a * self.bias + self.sigma_b * math.sqrt(1 - a * a) * self.rng.standard_normal(3)
            self.height_bias = a * self.height_bias + self.sigma_h * math.sqrt(1 - a * a) * float(
                self.rng.standard_normal())
        if self.sigma_t > 0 and self.tau_t > 0:
            a = math.exp(-dt / self.tau_t)
            self.tilt_error = a * self.tilt_error + self.sigma_t * math.sqrt(1 - a * a) * self.rng.standard_normal(2)
        rate = float(self.w["gps_dropouts_per_min"]) / 60.0
        if self.in_outage:
            self.outage_left -= dt
            self.drift += self.drift_v * dt
        elif rate > 0 and self.rng.random() < rate * dt:
            self.outage_left, self.outages = float(self.w["gps_dropout_s"]), self.outages + 1
            self.drift_v = DROPOUT_DRIFT_MPS * self.rng.standard_normal(3) * np.array([1.0, 1.0, 0.5])
        if not self.in_outage and self.drift.any():  # back on GPS: the drift is fused away over seconds
            self.drift *= math.exp(-dt / 5.0)

    def sample(self, t: float, position, velocity, roll: float, pitch: float, yaw: float,
               yaw_rate: float, tilt_rates: tuple[float, float] = (0.0, 0.0)) -> Sample:
        """The estimate of the truth given (at instant t)."""
        w, n = self.w, self.rng.standard_normal(6)
        bias = np.array([self.bias[0], self.bias[1], self.height_bias])
        pos = np.asarray(position, float) + bias + self.drift + float(w["position_noise_m"]) * n[:3]
        vel = np.asarray(velocity, float) + float(w["velocity_noise_mps"]) * n[3:6] + self.drift_v * self.in_outage
        gyro = math.radians(float(w["gyro_noise_dps"]))
        roll_error, pitch_error = self.tilt_error
        return Sample(t, pos, vel, roll + roll_error, pitch + pitch_error, yaw + self.heading_bias,
                      yaw_rate + self.gyro_bias + gyro * self.rng.standard_normal(), *tilt_rates)

    def raw_fix(self, t: float, position, velocity) -> Sample | None:
        """A raw GPS fix of instant t (bias and noise, no dead reckoning), None in an outage."""
        if self.in_outage:
            return None
        n = self.rng.standard_normal(6)
        pos = np.asarray(position, float) + self.bias + float(self.w["position_noise_m"]) * n[:3]
        vel = np.asarray(velocity, float) + float(self.w["velocity_noise_mps"]) * n[3:]
        return Sample(t, pos, vel, 0.0, 0.0, 0.0, 0.0)


class Grid:
    """The instants of a rate's grid (0, 1/hz, 2/hz, ...), taken in order."""

    def __init__(self, hz: float):
        self.period = 1.0 / float(hz)
        self.k = 0

    @property
    def next(self) -> float:
        return self.k * self.period

    def take(self) -> float:
        t, self.k = self.next, self.k + 1
        return t

"""What the simulated vehicle tells control about itself: GPS and attitude samples.

world.estimate false (the calm kinematic world): the truth, one GPS fix and one attitude per camera
frame, stamped with the frame (sim.gps_noise_m adds white noise to the position).
world.estimate true: an autopilot's estimate (sim_bridge/estimate.py) on clocks of its own,
nothing per frame: position and velocity on `gps` at world.position_hz, world.position_delay_s
late; attitude on `attitude` at world.attitude_hz; raw fixes on `gps_raw` at 5 Hz,
world.gps_delay_s late, silent in a dropout. The sim splits its physics at every sample instant,
so each sample is the truth of its own instant, and publishes it once its delay has passed. The
estimator has run before the flight: the first samples (instant 0) go out at once.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from common.geometry import enu_to_geodetic, enu_to_ned
from common.messages import Attitude, GpsFix, Header
from sim_bridge.estimate import RAW_GPS_HZ, Estimator, Grid, Sample


class Sensors:
    def __init__(self, cfg: dict, origin, vehicle_id: str, send: Callable[[str, object], None],
                 stamp_of: Callable[[float], int], rng: np.random.Generator):
        w = cfg["world"]
        self.on = bool(w["estimate"])
        self.origin, self.vid, self.send, self.stamp_of, self.rng = origin, vehicle_id, send, stamp_of, rng
        self.gps_noise_m = float(cfg["sim"]["gps_noise_m"])
        self.seq = {"gps": 0, "attitude": 0, "gps_raw": 0}
        self.pending: list[tuple[float, str, Sample]] = []  # (publish at, topic, sample), in publish order
        self.believed: np.ndarray | None = None  # the position of the newest estimate published (on: None before)
        self.latest: dict[str, Sample] = {}  # the newest estimate sample per topic (the MAVLink emulation reports it)
        if self.on:
            self.est = Estimator(w, int(cfg["sim"]["seed"]))
            self.grids = {"gps": Grid(w["position_hz"]), "attitude": Grid(w["attitude_hz"]),
                          "gps_raw": Grid(RAW_GPS_HZ)}
            self.delay = {"gps": float(w["position_delay_s"]), "attitude": 0.0, "gps_raw": float(w["gps_delay_s"])}

    def next_instant(self) -> float:
        """The next sample instant (sim seconds); inf when samples go per frame."""
        return min(g.next for g in self.grids.values()) if self.on else math.inf

    def next_due(self) -> float:
        """When physics must next reach (sim seconds) for a sample to be taken or published; inf per frame."""
        return min(self.next_instant(), self.pending[0][0]) if self.pending else self.next_instant()

    def step(self, dt: float) -> None:
        if self.on:
            self.est.step(dt)

    def at(self, t: float, vehicle, roll: float, pitch: float) -> None:
        """Physics is at t: take every sample due at t, publish every sample whose delay has passed."""
        if not self.on:
            return
        for name, grid in self.grids.items():
            while grid.next <= t + 1e-9:
                ti = grid.take()
                if name == "gps_raw":
                    s = self.est.raw_fix(ti, vehicle.position, vehicle.velocity)
                else:
                    s = self.est.sample(ti, vehicle.position, vehicle.velocity, roll, pitch, vehicle.yaw_enu,
                                        vehicle.yaw_rate, vehicle.tilt_rates)
                if s is not None:
                    self.pending.append((ti + self.delay[name] if ti > 0 else 0.0, name, s))
        self.pending.sort(key=lambda p: p[0])
        while self.pending and self.pending[0][0] <= t + 1e-9:
            _, name, s = self.pending.pop(0)
            self._publish(name, s)

    def frame(self, hdr: Header, vehicle, roll: float, pitch: float) -> None:
        """Per-frame samples (world.estimate false): the truth at the frame's instant, with its header."""
        if self.on:
            return
        pos = vehicle.position
        if self.gps_noise_m > 0:
            pos = pos + self.rng.normal(0.0, self.gps_noise_m, 3)
        self.send("gps", self.fix(hdr, pos, vehicle.velocity))
        roll_rate, pitch_rate = vehicle.tilt_rates
        self.send("attitude", Attitude(header=hdr, roll_rad=roll, pitch_rad=pitch, yaw_enu_rad=vehicle.yaw_enu,
                                       yaw_rate_frd=vehicle.yaw_rate, roll_rate_frd=roll_rate,
                                       pitch_rate_frd=pitch_rate))

    def fix(self, hdr: Header, position, velocity) -> GpsFix:
        # home is the flat ground below the spawn point, as for the MAVLink autopilot: z is the height above it
        o = self.origin
        lat, lon, alt = enu_to_geodetic(position, o.lat, o.lon, o.alt)
        return GpsFix(header=hdr, lat_deg=lat, lon_deg=lon, alt_amsl=alt, vel_ned=enu_to_ned(velocity),
                      relative_alt_m=float(position[2]))

    def _publish(self, name: str, s: Sample) -> None:
        hdr = Header(self.vid, self.seq[name], self.stamp_of(s.t), "base_link")
        self.seq[name] += 1
        self.latest[name] = s
        if name == "attitude":
            self.send(name, Attitude(header=hdr, roll_rad=s.roll, pitch_rad=s.pitch, yaw_enu_rad=s.yaw,
                                     yaw_rate_frd=s.yaw_rate, roll_rate_frd=s.roll_rate, pitch_rate_frd=s.pitch_rate))
        else:
            self.send(name, self.fix(hdr, s.position, s.velocity))
            if name == "gps":
                self.believed = s.position

    def report(self) -> dict:
        """What result.json records of the estimate."""
        if not self.on:
            return {"estimate": False}
        return {"estimate": True, "gps_outages": self.est.outages,
                "heading_bias_deg": round(math.degrees(self.est.heading_bias), 3),
                "gyro_bias_dps": round(math.degrees(self.est.gyro_bias), 4)}

"""The state estimate's error processes and the sensors' clocks: statistics, delays, dropouts."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common import config
from common.geometry import geodetic_to_enu
from common.settings.worlds import WORLDS
from sim_bridge.estimate import Estimator
from sim_bridge.scene import Origin
from sim_bridge.sensors import Sensors
from sim_bridge.vehicle import Vehicle


def _world(**kw) -> dict:
    w = config.load(env={})["world"]
    return {**w, "estimate": True, **kw}


def test_the_bias_walks_with_its_sigma_and_correlation_time():
    """A long seeded run: the GPS bias's sigma per axis (vertical twice the
    horizontal), the barometer's height bias, and the correlation time within 10 % of the settings."""
    est = Estimator(_world(gps_bias_sigma_m=1.5, gps_bias_tau_s=60.0, height_bias_sigma_m=0.5), seed=3)
    dt, n = 2.0, 90_000  # 3000 correlation times: the time scale's estimate is good to 3 % (1 sigma)
    b, h = np.empty((n, 3)), np.empty(n)
    for k in range(n):
        est.step(dt)
        b[k], h[k] = est.bias, est.height_bias
    assert h.std() == pytest.approx(0.5, rel=0.10)  # the estimate's height: the barometer's bias
    assert b[:, :2].std(axis=0) == pytest.approx([1.5, 1.5], rel=0.10)
    assert b[:, 2].std() == pytest.approx(3.0, rel=0.10)
    for axis in range(3):
        a = np.corrcoef(b[:-1, axis], b[1:, axis])[0, 1]
        assert -dt / math.log(a) == pytest.approx(60.0, rel=0.10)
    # the walk that drives it: sigma sqrt(2 / tau) per sqrt(s) (1.5 m and 60 s: 0.27 m per sqrt(s))
    walk = np.diff(b[:, 0]).std() / math.sqrt(dt)
    assert walk == pytest.approx(1.5 * math.sqrt(2.0 / 60.0), rel=0.10)


def test_white_noise_heading_and_gyro_bias():
    est = Estimator(_world(position_noise_m=0.3, velocity_noise_mps=0.2, heading_bias_deg=3.0, gyro_bias_dps=0.5,
                           tilt_noise_deg=0.4), seed=1)
    s = [est.sample(0.0, np.zeros(3), np.zeros(3), 0.0, 0.0, 1.0, 0.0) for _ in range(20_000)]
    assert np.std([x.position for x in s], axis=0) == pytest.approx([0.3] * 3, rel=0.05)
    assert np.std([x.velocity for x in s], axis=0) == pytest.approx([0.2] * 3, rel=0.05)
    assert {round(math.degrees(abs(x.yaw - 1.0)), 9) for x in s} == {3.0}  # a constant bias, sign drawn
    assert abs(np.mean([x.yaw_rate for x in s])) == pytest.approx(math.radians(0.5), rel=0.02)
    assert len({x.roll for x in s}) == 1  # no time passed: the tilt error did not move


def test_the_tilt_error_wanders_with_its_sigma_and_correlation_time_and_hardly_moves_in_a_frame():
    """An EKF's attitude error, not white noise per sample: two frames 50 ms apart see nearly the
    same error, so rectifying both by it leaves next to no false flow between them."""
    est = Estimator(_world(tilt_noise_deg=0.2, tilt_tau_s=5.0), seed=4)
    dt, n = 0.5, 60_000  # 6000 correlation times
    e = np.empty((n, 2))
    for k in range(n):
        est.step(dt)
        s = est.sample(0.0, np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0, 0.0)
        e[k] = s.roll, s.pitch
    assert np.degrees(e.std(axis=0)) == pytest.approx([0.2, 0.2], rel=0.10)
    for axis in range(2):
        a = np.corrcoef(e[:-1, axis], e[1:, axis])[0, 1]
        assert -dt / math.log(a) == pytest.approx(5.0, rel=0.10)
    frame = Estimator(_world(tilt_noise_deg=0.2, tilt_tau_s=5.0), seed=5)
    steps = []
    for _ in range(2000):
        before = frame.tilt_error.copy()
        frame.step(0.05)
        steps.append(frame.tilt_error - before)
    assert np.degrees(np.std(steps)) < 0.03  # white, it would be 0.28 deg between two samples


def test_dropouts_stop_the_raw_fixes_and_the_estimate_drifts():
    est = Estimator(_world(gps_dropouts_per_min=6.0, gps_dropout_s=2.0), seed=2)
    out, drift = 0, []
    for _ in range(6000):  # 10 simulated minutes at 10 Hz
        est.step(0.1)
        out += est.raw_fix(0.0, np.zeros(3), np.zeros(3)) is None
        drift.append(np.linalg.norm(est.drift))
    assert 40 <= est.outages <= 80  # 6 a minute
    assert out == pytest.approx(est.outages * 20, rel=0.15)  # 2 s each at 10 Hz
    assert max(drift) > 0.05


def test_the_same_seed_gives_the_same_errors():
    a, b = Estimator(_world(**_numbers("harsh")), 7), Estimator(_world(**_numbers("harsh")), 7)
    for _ in range(100):
        a.step(0.05)
        b.step(0.05)
    sa = a.sample(1.0, np.ones(3), np.ones(3), 0.1, 0.2, 0.3, 0.4)
    sb = b.sample(1.0, np.ones(3), np.ones(3), 0.1, 0.2, 0.3, 0.4)
    assert np.array_equal(sa.position, sb.position) and sa.yaw == sb.yaw


def _numbers(preset: str) -> dict:
    return {k.split(".")[1]: v for k, v in WORLDS[preset].items() if k.startswith("world.")}


class Sent:
    def __init__(self):
        self.items: list[tuple[float, str, object]] = []
        self.now = 0.0

    def __call__(self, topic, msg):
        self.items.append((self.now, topic, msg))


def _sensors(**world) -> tuple[Sensors, Sent]:
    cfg = config.load(env={})
    cfg["world"].update(estimate=True, **world)
    sent = Sent()
    return Sensors(cfg, Origin(), "uav1", sent, lambda t: round(t * 1e9), np.random.default_rng(0)), sent


def test_samples_on_their_own_clocks_late_by_their_delay():
    """5 Hz positions 0.2 s late and 50 Hz attitudes: each stamped with its instant and published once
    its delay has passed; the first (instant 0) goes out at once; nothing per camera frame."""
    sensors, sent = _sensors(position_hz=5.0, position_delay_s=0.2, attitude_hz=50.0, gps_delay_s=0.2)
    v = Vehicle([0.0, 0.0, 10.0], 0.0)
    t, truth = 0.0, {0.0: 0.0}
    sensors.at(0.0, v, 0.0, 0.0)
    while t < 2.0 - 1e-9:
        h = min(0.05, max(sensors.next_instant() - t, 0.0)) or 0.05
        v.step((2.0, 0, 0, 0), h)
        sensors.step(h)
        t += h
        truth[round(t, 6)] = float(v.position[0])
        sent.now = t
        sensors.at(t, v, 0.0, 0.0)
    gps = [(now, m) for now, topic, m in sent.items if topic == "gps"]
    att = [(now, m) for now, topic, m in sent.items if topic == "attitude"]
    raw = [(now, m) for now, topic, m in sent.items if topic == "gps_raw"]
    assert [round(m.header.stamp_ns * 1e-9, 3) for _, m in gps] == [round(0.2 * k, 3) for k in range(10)]
    assert gps[0][0] == 0.0 and all(now == pytest.approx(m.header.stamp_ns * 1e-9 + 0.2) for now, m in gps[1:])
    assert len(att) == 101 and all(now == pytest.approx(m.header.stamp_ns * 1e-9) for now, m in att)
    assert len(raw) == 10
    # each sample is its own instant's truth (no errors set): the east position at its stamp, not at its publishing
    o = Origin()
    for _, m in gps:
        e = geodetic_to_enu(m.lat_deg, m.lon_deg, m.alt_amsl, o.lat, o.lon, o.alt)[0]
        assert e == pytest.approx(truth[round(m.header.stamp_ns * 1e-9, 6)], abs=1e-6)
    assert truth[2.0] > 3.0  # it did move: a sample published late but describing now would differ

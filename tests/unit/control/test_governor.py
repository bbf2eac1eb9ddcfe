"""The speed governor: forward speed within the blind distance over the latency."""
import math

import pytest

from services.control.governor import SpeedGovernor


def test_speed_times_latency_stays_within_the_blind_distance():
    g = SpeedGovernor(0.3)
    assert g.max_forward() == math.inf  # nothing measured yet (lockstep: latency is always 0)
    g.observe(0.25, 0.0)
    assert g.limit(2.0) == pytest.approx(1.2)
    assert g.limit(2.0) * 0.25 == pytest.approx(0.3)
    assert g.limit(0.5) == 0.5  # slower than the cap: untouched
    assert g.limit(-0.2) == -0.2  # backing up is not capped


def test_latency_rises_at_once_and_recovers_over_time():
    g = SpeedGovernor(0.3, recover_s=1.0)
    g.observe(0.05, 0.0)
    g.observe(0.4, 0.1)
    assert g.latency_s == pytest.approx(0.4)  # a slow frame counts at once
    g.observe(0.05, 0.2)
    assert g.latency_s > 0.35  # one fast frame does not release the speed
    t = 0.2
    while t < 5.0:
        t += 0.05
        g.observe(0.05, t)
    assert g.latency_s == pytest.approx(0.05, abs=0.01)  # cruise speed back once latency stays low
    assert g.limit(2.0) == 2.0


def test_bad_settings_and_samples():
    with pytest.raises(ValueError, match="blind_distance_m"):
        SpeedGovernor(0.0)
    with pytest.raises(ValueError, match="blind_distance_m"):
        SpeedGovernor(float("nan"))
    g = SpeedGovernor(0.3)
    g.observe(0.2, 0.0)
    g.observe(float("nan"), 0.1)  # a bogus sample keeps the estimate
    assert g.latency_s == pytest.approx(0.2)

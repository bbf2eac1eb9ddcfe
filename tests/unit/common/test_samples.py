"""The samples control answers a frame with: the last at or before the frame's stamp, carried to it."""
import dataclasses
import math

import numpy as np
import pytest

from common.geometry import geodetic_to_enu
from common.messages import Attitude, GpsFix, Header
from common.samples import History, attitude_at, attitude_for_view, gps_at

S = 10**9  # ns per second
LAT, LON, ALT = 47.0, 8.0, 400.0


def _fix(t_s, vel_ned=(0.0, 0.0, 0.0), lat=LAT, lon=LON, alt=ALT, rel=20.0):
    return GpsFix(header=Header("v", 0, int(t_s * S), "base_link"), lat_deg=lat, lon_deg=lon, alt_amsl=alt,
                  vel_ned=np.array(vel_ned, float), relative_alt_m=rel)


def _att(t_s, yaw=0.0, rate=0.0):
    return Attitude(header=Header("v", 0, int(t_s * S), "base_link"), yaw_enu_rad=yaw, yaw_rate_frd=rate)


def test_a_frame_gets_the_last_sample_at_or_before_its_stamp_never_a_newer_one():
    h = History()
    for t in (1.0, 1.1, 1.2):
        h.add(_att(t, yaw=t))
    assert h.at(int(1.1 * S)).yaw_enu_rad == 1.1  # the one at the stamp itself
    assert h.at(int(1.15 * S)).yaw_enu_rad == 1.1  # the one before, not the nearer newer one
    assert h.at(int(5.0 * S)).yaw_enu_rad == 1.2
    assert h.at(int(0.9 * S)) is None  # only newer samples: none at all
    assert h.newest().yaw_enu_rad == 1.2


def test_a_repeated_stamp_keeps_the_first_and_one_going_back_starts_the_history_again():
    h = History(keep=3)
    h.add(_att(1.0, yaw=0.1))
    h.add(_att(1.0, yaw=0.2))
    assert [a.yaw_enu_rad for a in h.items()] == [0.1]
    for t in (1.1, 1.2, 1.3):
        h.add(_att(t, yaw=t))
    assert [a.yaw_enu_rad for a in h.items()] == [1.1, 1.2, 1.3]  # the oldest forgotten past keep
    h.add(_att(0.0, yaw=9.0))  # a restarted source
    assert [a.yaw_enu_rad for a in h.items()] == [9.0]


def test_a_sample_at_the_frames_stamp_is_used_as_it_is():
    fix, att = _fix(2.0, (1.0, 2.0, 0.5)), _att(2.0, 0.3, 0.4)
    assert gps_at(fix, 2 * S, 0.3) is fix and attitude_at(att, 2 * S, 0.3) is att


def test_gps_is_carried_forward_to_the_stamp_with_its_velocity():
    fix = _fix(2.0, vel_ned=(3.0, -1.0, 0.5))  # north 3, west 1, sinking 0.5 m/s
    moved = gps_at(fix, int(2.1 * S), 0.3)
    e, n, u = geodetic_to_enu(moved.lat_deg, moved.lon_deg, moved.alt_amsl, LAT, LON, ALT)
    assert (e, n, u) == pytest.approx((-0.1, 0.3, -0.05), abs=1e-6)
    assert moved.relative_alt_m == pytest.approx(20.0 - 0.05)
    assert moved.header.stamp_ns == int(2.1 * S) and np.array_equal(moved.vel_ned, fix.vel_ned)
    assert fix.header.stamp_ns == 2 * S and fix.lat_deg == LAT  # the stored sample is not changed


def test_yaw_is_carried_forward_at_its_rate_turning_right_is_clockwise():
    att = _att(2.0, yaw=0.5, rate=0.4)  # FRD: turning right, so ENU yaw decreases
    assert attitude_at(att, int(2.25 * S), 0.3).yaw_enu_rad == pytest.approx(0.5 - 0.1)
    near_pi = _att(2.0, yaw=-math.pi + 0.01, rate=0.4)
    assert attitude_at(near_pi, int(2.1 * S), 0.3).yaw_enu_rad == pytest.approx(math.pi - 0.03)  # wrapped


def test_roll_and_pitch_are_carried_forward_at_their_rates():
    """A 50 Hz attitude is up to 20 ms older than a frame; a rolling, pitching body has moved on."""
    att = dataclasses.replace(_att(2.0), roll_rad=0.1, pitch_rad=-0.2, roll_rate_frd=1.0, pitch_rate_frd=-2.0)
    at = attitude_at(att, int(2.02 * S), 0.3)
    assert at.roll_rad == pytest.approx(0.12) and at.pitch_rad == pytest.approx(-0.24)
    old = Attitude(header=att.header, roll_rad=0.1, pitch_rad=-0.2)  # a recording from before the rates: held
    assert attitude_at(old, int(2.02 * S), 0.3).roll_rad == 0.1


def test_extrapolation_is_bounded_and_a_stale_sample_goes_no_further():
    fix, att = _fix(2.0, vel_ned=(10.0, 0.0, 0.0)), _att(2.0, rate=1.0)
    far = gps_at(fix, 60 * S, 0.3)  # a minute later: carried 0.3 s, not 58
    _, n, _ = geodetic_to_enu(far.lat_deg, far.lon_deg, far.alt_amsl, LAT, LON, ALT)
    assert n == pytest.approx(3.0, abs=1e-6)
    assert attitude_at(att, 60 * S, 0.3).yaw_enu_rad == pytest.approx(-0.3)


def test_a_view_takes_its_frames_own_sample_else_the_one_before_its_exposure_carried_to_it():
    """The sim sends the state it rendered, stamped with the frame; an autopilot's telemetry has its
    own instants, and a frame sent 40 ms after its exposure was seen at the exposure, not when sent."""
    h = History()
    for t in (1.00, 1.05, 1.10):  # telemetry at 20 Hz, pitching at 0.5 rad/s
        h.add(dataclasses.replace(_att(t), pitch_rad=0.5 * t, pitch_rate_frd=0.5))
    own, carried = attitude_for_view(h, int(1.10 * S), int(1.06 * S), 0.2)  # a sample at the frame's stamp
    assert own.pitch_rad == pytest.approx(0.55) and not carried
    att, carried = attitude_for_view(h, int(1.12 * S), int(1.08 * S), 0.2)
    assert carried and att.header.stamp_ns == int(1.08 * S)  # from 1.05, not the later 1.10
    assert att.pitch_rad == pytest.approx(0.54)
    att, _ = attitude_for_view(h, int(1.12 * S), int(1.12 * S), 0.2)  # shown when sent
    assert att.pitch_rad == pytest.approx(0.56)
    assert attitude_for_view(h, int(1.5 * S), int(1.45 * S), 0.2) == (None, False)  # the newest 0.35 s old

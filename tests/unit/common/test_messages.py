"""The codec: every message round-trips; every kind of bad payload raises DecodeError only."""
import math

import msgpack
import numpy as np
import pytest

from common import messages as m
from common.messages import DecodeError, decode, encode


def samples():
    h = m.Header("uav1", 7, 123456789, "camera")
    return [
        m.Image(header=h, data=np.random.default_rng(0).integers(0, 255, (6, 8, 3), np.uint8)),
        m.CameraInfo(header=h, width=8, height=6, fx=4.0, fy=4.0, cx=4.0, cy=3.0),
        m.GpsFix(header=h, lat_deg=47.1, lon_deg=8.5, alt_amsl=420.0, vel_ned=np.array([1.0, 2.0, -0.5])),
        m.Attitude(header=h, roll_rad=0.01, pitch_rad=-0.02, yaw_enu_rad=1.2, yaw_rate_frd=0.1),
        m.Odometry(header=h, position_enu=np.arange(3.0), velocity_enu=np.ones(3), yaw_enu_rad=0.3),
        m.DepthImage(header=h, data=np.full((6, 8), 12.5, np.float32)),
        m.LabelImage(header=h, data=np.arange(48, dtype=np.uint16).reshape(6, 8)),
        m.Mask(header=h, data=np.full((6, 8), 0.25, np.float16), boc_distance_m=30.0, track_id=2),
        m.Mask(header=h, data=np.zeros((6, 8), np.uint8)),
        m.FlowField(header=h, data=np.full((6, 8, 2), -1.5, np.float16), prev_seq=6),
        m.VelocityCommand(header=h, vx=1.0, vy=-0.5, vz=0.1, yaw_rate=0.2, mode="avoid", answers_seq=7),
        m.VehicleStatus(header=h, mode="goal", failsafe=False, counters={"forwarded": 3}),
        m.Goal(header=h, lat_deg=47.0, lon_deg=8.0, alt_amsl=410.0, radius_m=3.0),
        m.SceneInfo(header=h, name="s", buildings=np.zeros((0, 6))),
        m.SimEvent(header=h, event="done", result={"success": True}),
    ]


def _equal(a, b):
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and all(_equal(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return a == b


@pytest.mark.parametrize("msg", samples(), ids=lambda x: type(x).__name__)
def test_round_trip(msg):
    assert _equal(decode(encode(msg), type(msg)), msg)


def _raw(msg):
    return msgpack.unpackb(encode(msg), raw=False)


def _bad(raw, cls):
    with pytest.raises(DecodeError):
        decode(msgpack.packb(raw, use_bin_type=True), cls)


def test_not_msgpack_and_not_a_map():
    with pytest.raises(DecodeError):
        decode(b"\xc1\xff garbage", m.Mask)
    with pytest.raises(DecodeError):
        decode(msgpack.packb([1, 2, 3]), m.Mask)
    with pytest.raises(DecodeError):
        decode(b"", m.Mask)


def test_wrong_type_and_version():
    gps = samples()[2]
    with pytest.raises(DecodeError, match="expected Mask"):
        decode(encode(gps), m.Mask)
    raw = _raw(gps)
    raw["_v"] = 99
    _bad(raw, m.GpsFix)


def test_oversized_payload_rejected_before_parsing():
    with pytest.raises(DecodeError, match="exceeds"):
        decode(b"\x00" * (m.MAX_PAYLOAD_BYTES + 1), m.Image)


def test_nan_scalar_and_nan_array():
    raw = _raw(m.VelocityCommand(vx=1.0, mode="goal"))
    raw["vx"] = math.nan
    _bad(raw, m.VelocityCommand)
    flow = m.FlowField(data=np.zeros((4, 4, 2), np.float16))
    flow.data = flow.data.copy()
    flow.data[1, 1, 0] = np.inf
    with pytest.raises(DecodeError, match="non-finite"):
        decode(encode(flow), m.FlowField)


def test_wrong_shape_dtype_and_length():
    flow = m.FlowField(data=np.zeros((4, 4, 3), np.float16))
    with pytest.raises(DecodeError, match="trailing"):
        decode(encode(flow), m.FlowField)
    with pytest.raises(DecodeError, match="dtype"):
        decode(encode(m.FlowField(data=np.zeros((4, 4, 2), np.float32))), m.FlowField)
    with pytest.raises(DecodeError, match="dims"):
        decode(encode(m.Mask(data=np.zeros((4, 4, 1), np.uint8))), m.Mask)
    raw = _raw(m.Mask(data=np.zeros((4, 4), np.uint8)))
    raw["data"]["bytes"] = raw["data"]["bytes"][:-1]
    _bad(raw, m.Mask)


def test_missing_extra_and_mistyped_fields():
    raw = _raw(m.Goal(radius_m=2.0))
    del raw["lat_deg"]
    _bad(raw, m.Goal)
    raw = _raw(m.Goal(radius_m=2.0))
    raw["surprise"] = 1
    _bad(raw, m.Goal)
    raw = _raw(m.VelocityCommand(mode="goal"))
    raw["answers_seq"] = True  # bool is not an int here
    _bad(raw, m.VelocityCommand)
    raw = _raw(m.VelocityCommand(mode="goal"))
    raw["header"] = "nope"
    _bad(raw, m.VelocityCommand)


def test_fields_added_since_old_recordings_may_be_absent_and_no_other():
    """A payload from before the rigid airframe (Attitude without its rates, Odometry without roll and
    pitch) decodes to the defaults; an older field missing is still refused."""
    raw = _raw(m.Attitude(roll_rad=0.1, roll_rate_frd=0.5, pitch_rate_frd=-0.5))
    del raw["roll_rate_frd"], raw["pitch_rate_frd"]
    att = decode(msgpack.packb(raw, use_bin_type=True), m.Attitude)
    assert att.roll_rad == 0.1 and att.roll_rate_frd == 0.0 and att.pitch_rate_frd == 0.0
    raw = _raw(m.Odometry(position_enu=np.zeros(3), velocity_enu=np.zeros(3), yaw_enu_rad=1.0, roll_rad=0.2))
    del raw["roll_rad"], raw["pitch_rad"]
    assert decode(msgpack.packb(raw, use_bin_type=True), m.Odometry).roll_rad == 0.0
    raw = _raw(m.Image(data=np.zeros((2, 2, 3), np.uint8), exposure_ns=5))  # and before the exposure stamp
    del raw["exposure_ns"]
    old = decode(msgpack.packb(raw, use_bin_type=True), m.Image)
    assert old.exposure_ns == 0 and old.shown_ns == old.header.stamp_ns  # shown when it was sent
    assert m.Image(header=m.Header(stamp_ns=9), exposure_ns=5).shown_ns == 5
    raw = _raw(m.FlowField(data=np.zeros((2, 2, 2), np.float16), exposure_ns=5))  # a flow too
    del raw["exposure_ns"]
    old_flow = decode(msgpack.packb(raw, use_bin_type=True), m.FlowField)
    assert old_flow.exposure_ns == 0 and old_flow.shown_ns == old_flow.header.stamp_ns
    raw = _raw(m.Attitude())
    del raw["yaw_rate_frd"]
    _bad(raw, m.Attitude)


def test_semantic_checks():
    with pytest.raises(DecodeError, match="probabilities"):
        decode(encode(m.Mask(data=np.full((2, 2), 1.5, np.float16))), m.Mask)
    with pytest.raises(DecodeError, match="radius"):
        decode(encode(m.Goal(radius_m=0.0)), m.Goal)
    with pytest.raises(DecodeError, match="positive"):
        decode(encode(m.CameraInfo(width=0, height=4, fx=1, fy=1)), m.CameraInfo)


def test_half_flushes_subnormals_and_keeps_the_rest():
    x = np.array([[1e-7, -3e-6, 0.5], [-2.25, 1e-3, 6e4]], np.float32)
    h = m.half(x)
    assert h.dtype == np.float16
    assert np.array_equal(h[:, :2], np.array([[0, 0], [-2.25, 1e-3]], np.float16))
    assert h[0, 2] == 0.5 and h[1, 2] == np.float16(6e4)
    assert x[0, 0] == np.float32(1e-7)  # the input is not modified

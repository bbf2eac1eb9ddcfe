"""Versioned message schemas and the one codec (msgpack) every process uses.

Each message is a dataclass; `encode(msg)` gives bytes, `decode(payload, Type)` gives the
dataclass back or raises `DecodeError` (never anything else) when the payload is oversized,
not msgpack, of another type or schema version, has missing/extra/mistyped fields, arrays of
the wrong dtype/shape, or non-finite numbers. Services count and log those, and go on. A field
added after recordings were made carries `since` in its metadata: a payload without it decodes to
its default, so those recordings still replay; every other field is required.

Conventions (see common.geometry): angles in radians, `*_enu` = ENU world frame (yaw CCW
from east), `*_frd` = body forward-right-down, `alt_amsl` = metres above mean sea level.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from dataclasses import dataclass, field

import msgpack
import numpy as np

SCHEMA_VERSION = 1
MAX_IMAGE_SIDE = 4096  # px; a camera model beyond this is a bug, and control would allocate per pixel
MAX_PAYLOAD_BYTES = 8 * 1024 * 1024  # a 640x480 float16 flow field is 1.2 MB; anything near this is an attack or a bug
SINCE_AIRFRAME = {"since": "the rigid airframe (issue 24)"}  # field metadata: absent from older recordings


def half(x: np.ndarray) -> np.ndarray:
    """float16 for the wire. Values below float16's normal range are flushed to zero first: numpy
    converts subnormals in software, and half of a DIS flow field is such noise (5 ms vs 0.6 ms)."""
    x = np.array(x, np.float32)
    x[np.abs(x) < np.float32(2.0 ** -14)] = 0.0
    return x.astype(np.float16)


class DecodeError(ValueError):
    """The one error decoding raises: the payload is not a valid message of the expected type."""


@dataclass
class Header:
    vehicle: str = ""
    seq: int = 0
    stamp_ns: int = 0  # sim time in lockstep, wall time (UNIX epoch) in real time
    frame_id: str = ""


def _arr(dtypes: tuple[str, ...], ndim: int, last: tuple[int, ...] = (), empty_ok: bool = False):
    """Field spec for an ndarray: allowed dtypes, number of dims, fixed trailing dims."""
    return field(default=None, metadata={"array": (dtypes, ndim, last, empty_ok)})


class _Shown:
    """exposure_ns / shown_ns of a message about one view (Image, FlowField)."""
    header: Header
    exposure_ns: int

    @property
    def shown_ns(self) -> int:
        """The instant the view shows: exposure_ns, or the stamp where the source gives none."""
        return self.exposure_ns or self.header.stamp_ns


@dataclass
class Image(_Shown):
    header: Header = field(default_factory=Header)
    encoding: str = "rgb8"
    data: np.ndarray = _arr(("uint8",), 3, (3,))  # (h, w, 3)
    # the instant the view shows, on the header's clock, where the source knows it and the header's
    # stamp (when it was sent, which ages the frame) is later: the sim's render takes 40 ms. 0: the stamp
    exposure_ns: int = field(default=0, metadata={"since": "the exposure stamp (issue 24)"})


@dataclass
class CameraInfo:
    header: Header = field(default_factory=Header)
    width: int = 0
    height: int = 0
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0


@dataclass
class GpsFix:
    header: Header = field(default_factory=Header)
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_amsl: float = 0.0
    vel_ned: np.ndarray = _arr(("float64", "float32"), 1, (3,))
    # height above home, the ground below the take-off point (MAVLink GLOBAL_POSITION_INT relative_alt):
    # control's altitude floor for goals stands on it; None when the source does not know it
    relative_alt_m: float | None = None


@dataclass
class Attitude:
    header: Header = field(default_factory=Header)
    roll_rad: float = 0.0  # FRD body: positive = right side down (0 for the sim's kinematic model)
    pitch_rad: float = 0.0  # FRD body: positive = nose up
    yaw_enu_rad: float = 0.0  # CCW from east; a MAVLink ATTITUDE yaw (NED) is converted at the boundary
    yaw_rate_frd: float = 0.0  # positive turning right
    # rates of roll and pitch, rad/s (FRD sense), to carry a sample forward to a frame's stamp; absent from
    # recordings made before the rigid airframe (0: held)
    roll_rate_frd: float = field(default=0.0, metadata=SINCE_AIRFRAME)
    pitch_rate_frd: float = field(default=0.0, metadata=SINCE_AIRFRAME)


@dataclass
class Odometry:
    """Simulator ground truth: evaluation and oracle only, never control."""
    header: Header = field(default_factory=Header)
    position_enu: np.ndarray = _arr(("float64",), 1, (3,))
    velocity_enu: np.ndarray = _arr(("float64",), 1, (3,))
    yaw_enu_rad: float = 0.0
    yaw_rate_frd: float = 0.0
    roll_rad: float = field(default=0.0, metadata=SINCE_AIRFRAME)  # as Attitude's
    pitch_rad: float = field(default=0.0, metadata=SINCE_AIRFRAME)


@dataclass
class DepthImage:
    """Ground-truth metric depth along the optical axis (evaluation only)."""
    header: Header = field(default_factory=Header)
    data: np.ndarray = _arr(("float32", "float16"), 2)


@dataclass
class LabelImage:
    """Ground-truth segmentation: 0 = not a building, i + 1 = building index i of the scene."""
    header: Header = field(default_factory=Header)
    data: np.ndarray = _arr(("uint16",), 2)


@dataclass
class Mask:
    """Building-of-Concern mask: uint8 (0/255) or float16 probabilities in [0, 1]."""
    header: Header = field(default_factory=Header)
    data: np.ndarray = _arr(("uint8", "float16"), 2)
    source: str = "oracle"
    boc_distance_m: float | None = None
    track_id: int | None = None

    def probabilities(self) -> np.ndarray:
        if self.data.dtype == np.uint8:
            return self.data.astype(np.float32) / 255.0
        return self.data.astype(np.float32)


@dataclass
class FlowField(_Shown):
    """Optical flow from frame prev_seq to header.seq, px per frame, [..., 0] = u, [..., 1] = v."""
    header: Header = field(default_factory=Header)
    data: np.ndarray = _arr(("float16",), 3, (2,))
    prev_seq: int = -1
    dt_s: float = 0.1  # between the two views' instants
    # the instant header.seq's view shows (Image.exposure_ns): the flow spans [shown - dt_s, shown], and a
    # rotation measured over [stamp - dt_s, stamp] instead is a render's time off (docs/world.md). 0: the stamp
    exposure_ns: int = field(default=0, metadata={"since": "the flow's exposure stamp (issue 24)"})


@dataclass
class VelocityCommand:
    """Body FRD velocity (m/s) and yaw rate (rad/s, positive turning right)."""
    header: Header = field(default_factory=Header)
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw_rate: float = 0.0
    mode: str = "hover"
    failsafe: bool = False
    answers_seq: int = -1  # camera frame this command answers (lockstep)


@dataclass
class VehicleStatus:
    """vehicle_io's report: control's mode as forwarded, and with a MAVLink autopilot its link,
    arming and flight mode (`link`: "sim" for the sim backend, else "waiting" | "ok" | "lost")."""
    header: Header = field(default_factory=Header)
    mode: str = ""
    failsafe: bool = False
    counters: dict = field(default_factory=dict)
    link: str = "sim"
    armed: bool = False
    autopilot_mode: str = ""
    engaged: bool = False  # vehicle_io is the one commanding (PX4 OFFBOARD / ArduPilot GUIDED, armed)
    error: str = ""  # the last engage failure, naming the command and the result code


@dataclass
class VehicleState:
    """The autopilot's own estimate (LOCAL_POSITION_NED and ATTITUDE), converted to ENU at
    vehicle_io: position relative to the autopilot's local origin, not ground truth."""
    header: Header = field(default_factory=Header)
    position_enu: np.ndarray = _arr(("float64",), 1, (3,))
    velocity_enu: np.ndarray = _arr(("float64",), 1, (3,))
    yaw_enu_rad: float = 0.0
    yaw_rate_frd: float = 0.0


VEHICLE_REQUESTS = ("engage", "release")


@dataclass
class VehicleRequest:
    """Operator -> vehicle_io: "engage" (take control: mode, arm, take-off as the autopilot needs)
    or "release" (stop commanding, hold). vehicle_io never engages by itself."""
    header: Header = field(default_factory=Header)
    action: str = ""


DEFAULT_GOAL_RADIUS_M = 3.0  # the one default of scenes, goals and the policy


@dataclass
class Goal:
    header: Header = field(default_factory=Header)
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_amsl: float = 0.0
    radius_m: float = DEFAULT_GOAL_RADIUS_M


def goal_problem(g: Goal) -> str | None:
    """Why a goal cannot be flown to, or None. Checked by control (a goal from the wire) and goto."""
    if not -90.0 <= g.lat_deg <= 90.0:
        return f"latitude {g.lat_deg} is outside -90..90"
    if not -180.0 <= g.lon_deg <= 180.0:
        return f"longitude {g.lon_deg} is outside -180..180"
    if not -500.0 <= g.alt_amsl <= 10000.0:
        return f"altitude {g.alt_amsl} m AMSL is outside -500..10000"
    if not 0.0 < g.radius_m <= 1000.0:
        return f"radius {g.radius_m} m must be in (0, 1000]"
    return None


@dataclass
class SceneInfo:
    """Simulator ground truth for the oracle: one row per building, [cx, cy, sx, sy, height, yaw_enu_rad]."""
    header: Header = field(default_factory=Header)
    name: str = ""
    buildings: np.ndarray = _arr(("float64",), 2, (6,), empty_ok=True)


@dataclass
class Stats:
    """A service's counters and per-stage timings (median/p95 ms), answered on <service>/stats."""
    header: Header = field(default_factory=Header)
    service: str = ""
    counters: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    trace: dict = field(default_factory=dict)  # {stage: [[seq, wall ns], ...]}, only when asked for


@dataclass
class SimEvent:
    """Launcher <-> sim: 'start' an episode; the sim answers 'done' with the result."""
    header: Header = field(default_factory=Header)
    event: str = ""
    result: dict = field(default_factory=dict)


MESSAGE_TYPES = {cls.__name__: cls for cls in (
    Image, CameraInfo, GpsFix, Attitude, Odometry, DepthImage, LabelImage, Mask, FlowField,
    VelocityCommand, VehicleStatus, VehicleState, VehicleRequest, Goal, SceneInfo, Stats, SimEvent)}


def _pack_value(v):
    if isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v)
        return {"dtype": a.dtype.name, "shape": list(a.shape), "bytes": a.tobytes()}
    if dataclasses.is_dataclass(v):
        return {f.name: _pack_value(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def encode(msg) -> bytes:
    body = _pack_value(msg)
    body["_type"] = type(msg).__name__
    body["_v"] = SCHEMA_VERSION
    return msgpack.packb(body, use_bin_type=True)


def _fail(cls, name, why):
    raise DecodeError(f"{cls.__name__}.{name}: {why}")


def _unpack_array(cls, name, raw, spec):
    dtypes, ndim, last, empty_ok = spec
    if not isinstance(raw, dict) or set(raw) != {"dtype", "shape", "bytes"}:
        _fail(cls, name, "expected an array record {dtype, shape, bytes}")
    dtype, shape, buf = raw["dtype"], raw["shape"], raw["bytes"]
    if dtype not in dtypes:
        _fail(cls, name, f"dtype {dtype!r} not in {dtypes}")
    if not isinstance(shape, list) or len(shape) != ndim or not all(
            isinstance(s, int) and (s > 0 or (empty_ok and s == 0)) for s in shape):
        _fail(cls, name, f"expected {ndim} positive dims, got {shape!r}")
    if last and tuple(shape[ndim - len(last):]) != last:
        _fail(cls, name, f"trailing dims must be {last}, got {shape}")
    if not isinstance(buf, bytes) or len(buf) != math.prod(shape) * np.dtype(dtype).itemsize:
        _fail(cls, name, f"byte length does not match shape {shape} and dtype {dtype}")
    a = np.frombuffer(buf, dtype=dtype).reshape(shape)
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        _fail(cls, name, "non-finite values")
    return a


def _unpack_scalar(cls, name, raw, tp):
    optional = typing.get_origin(tp) in (typing.Union, types.UnionType)
    if optional:
        if raw is None:
            return None
        tp = next(t for t in typing.get_args(tp) if t is not type(None))
    if tp is bool:
        ok = isinstance(raw, bool)
    elif tp is int:
        ok = isinstance(raw, int) and not isinstance(raw, bool)
    elif tp is float:
        ok = isinstance(raw, (int, float)) and not isinstance(raw, bool)
        if ok and not math.isfinite(raw):
            _fail(cls, name, "non-finite value")
        raw = float(raw) if ok else raw
    elif tp is str:
        ok = isinstance(raw, str)
    elif tp is dict:
        ok = isinstance(raw, dict)
    else:
        ok = False
    if not ok:
        _fail(cls, name, f"expected {tp.__name__}, got {type(raw).__name__}")
    return raw


@functools.cache
def _schema(cls):
    return typing.get_type_hints(cls), {f.name: f for f in dataclasses.fields(cls)}


def _unpack(cls, raw: dict):
    hints, fields = _schema(cls)
    extra = set(raw) - set(fields)
    if extra:
        raise DecodeError(f"{cls.__name__}: unknown fields {sorted(extra)}")
    kw = {}
    for name, f in fields.items():
        if name not in raw:
            if f.metadata.get("since"):  # added after recordings were made: those still decode
                continue
            _fail(cls, name, "missing")
        value = raw[name]
        if "array" in f.metadata:
            kw[name] = _unpack_array(cls, name, value, f.metadata["array"])
        elif dataclasses.is_dataclass(hints[name]):
            if not isinstance(value, dict):
                _fail(cls, name, "expected a map")
            kw[name] = _unpack(hints[name], value)
        else:
            kw[name] = _unpack_scalar(cls, name, value, hints[name])
    return cls(**kw)


def decode(payload: bytes, expected: type):
    """bytes -> message of type `expected`, or DecodeError."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise DecodeError(f"{expected.__name__}: payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        raw = msgpack.unpackb(payload, raw=False)
    except Exception as e:  # msgpack raises a zoo of types; all mean "not a message"
        raise DecodeError(f"{expected.__name__}: not msgpack ({type(e).__name__})") from None
    if not isinstance(raw, dict):
        raise DecodeError(f"{expected.__name__}: top level is not a map")
    kind, version = raw.pop("_type", None), raw.pop("_v", None)
    if kind != expected.__name__:
        raise DecodeError(f"expected {expected.__name__}, got type {kind!r}")
    if version != SCHEMA_VERSION:
        raise DecodeError(f"{expected.__name__}: schema version {version!r}, this build speaks {SCHEMA_VERSION}")
    msg = _unpack(expected, raw)
    for why in _CHECKS.get(expected, lambda m: ())(msg):
        raise DecodeError(f"{expected.__name__}: {why}")
    return msg


def _check_mask(m: Mask):
    if m.data.dtype == np.float16 and (m.data.min() < 0 or m.data.max() > 1):
        yield "probabilities outside [0, 1]"
    if m.boc_distance_m is not None and m.boc_distance_m < 0:
        yield "negative boc_distance_m"


def _check_camera_info(c: CameraInfo):
    if c.width <= 0 or c.height <= 0 or c.fx <= 0 or c.fy <= 0:
        yield "width, height, fx, fy must be positive"
    if c.width > MAX_IMAGE_SIDE or c.height > MAX_IMAGE_SIDE:
        yield f"width and height must be at most {MAX_IMAGE_SIDE}"


def _check_command(c: VelocityCommand):
    if c.mode == "":
        yield "empty mode"


_CHECKS = {
    Image: lambda m: ["encoding must be rgb8"] if m.encoding != "rgb8" else [],
    Mask: _check_mask,
    CameraInfo: _check_camera_info,
    VelocityCommand: _check_command,
    Goal: lambda g: ["radius_m must be positive"] if g.radius_m <= 0 else [],
    VehicleRequest: lambda r: [] if r.action in VEHICLE_REQUESTS else [f"action {r.action!r} is not one of "
                                                                       f"{VEHICLE_REQUESTS}"],
}

"""What vehicle_io's MAVLink backend and sim_bridge's PX4 endpoint share: the connection,
the setpoint encoding and the autopilots' flight-mode numbers.

MAVLink 2 needs MAVLINK20=1 before pymavlink is first imported, so import pymavlink through
this module only. Frames: MAVLink is NED / FRD; the project is ENU (common.geometry) and the
conversion happens where a MAVLink message is read or written, nowhere else.
"""
from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402  (after MAVLINK20)

mavlink = mavutil.mavlink

# SET_POSITION_TARGET_LOCAL_NED: ignore position, acceleration and yaw; use velocity and yaw rate
TYPE_MASK_VELOCITY_YAW_RATE = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE)  # = 1479

# PX4 custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h)
PX4_MODES = {"MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "READY": (4, 1), "TAKEOFF": (4, 2),
             "HOLD": (4, 3), "MISSION": (4, 4), "RTL": (4, 5), "LAND": (4, 6), "ACRO": (5, 0),
             "OFFBOARD": (6, 0), "STABILIZED": (7, 0)}
# ArduCopter flight modes (custom_mode is the mode number)
ARDUCOPTER_MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
                    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "POSHOLD": 16, "BRAKE": 17,
                    "SMART_RTL": 21}


def px4_custom_mode(name: str) -> int:
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or m != 4):
            return name
    return f"PX4({main}.{sub})"


def mode_name(autopilot: int, custom_mode: int) -> str:
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return px4_mode_name(custom_mode)
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return next((n for n, v in ARDUCOPTER_MODES.items() if v == custom_mode), f"ARDU({custom_mode})")
    return f"{autopilot}:{custom_mode}"


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


def read_signing_key(path: str) -> bytes:
    """A MAVLink 2 signing key: 32 bytes as 64 hex digits in a file (`skyservo secrets init` writes
    mavlink.key; the autopilot gets the same key once, over a trusted link, with SETUP_SIGNING)."""
    try:
        text = open(path, encoding="ascii").read().strip()
        key = bytes.fromhex(text)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"MAVLink signing key {path}: {getattr(e, 'strerror', None) or e}") from None
    if len(key) != 32:
        raise ValueError(f"MAVLink signing key {path}: {len(key)} bytes, expected 32 (64 hex digits)")
    return key


def connect(url: str, source_system: int, source_component: int, baud: int = 57600, signing_key: bytes | None = None):
    """A pymavlink connection from `udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcp:HOST:PORT`,
    `tcpin:HOST:PORT`, or a serial device (`/dev/ttyACM0`, optionally `/dev/ttyACM0:921600`).
    With a signing key every message sent is signed, and every message received without a valid
    signature is dropped (pymavlink returns it as BAD_DATA, which the caller counts)."""
    device = url
    if url.startswith("/dev/") or url.startswith("serial:"):
        device = url.removeprefix("serial:")
        if ":" in device:
            device, b = device.rsplit(":", 1)
            baud = int(b)
    elif url.split(":", 1)[0] not in ("udpin", "udpout", "udp", "tcp", "tcpin", "udpbcast"):
        raise ValueError(f"MAVLink connection {url!r}: expected udpin:, udpout:, tcp:, tcpin: or a /dev/ device")
    conn = mavutil.mavlink_connection(device, baud=baud, source_system=source_system,
                                      source_component=source_component, autoreconnect=True)
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None)
    return conn

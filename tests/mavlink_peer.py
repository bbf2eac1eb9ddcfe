"""A flight controller scripted to PX4's or ArduPilot's documented MAVLink behaviour, for the
tests of vehicle_io's MAVLink backend (no SITL installs here). It answers on a real UDP link
with pymavlink and records what it received; tests script failures (lost ACKs, refusals,
silence, a pilot's mode switch) that a real autopilot would need a real fault for.

PX4: DO_SET_MODE to OFFBOARD is refused unless setpoints arrived in the last 0.5 s; ArduPilot:
GUIDED, arming, and NAV_TAKEOFF only when armed in GUIDED (param7 = altitude above home).
"""
from __future__ import annotations

import collections
import threading
import time

from common.mavlink import ARDUCOPTER_MODES, connect, mavlink, mode_name, px4_custom_mode


class ScriptedAutopilot:
    def __init__(self, url: str, kind: str = "px4", alt_m: float = 10.0, signing_key: bytes | None = None):
        self.kind = kind
        self.autopilot = mavlink.MAV_AUTOPILOT_PX4 if kind == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.conn = connect(url, 1, 1, signing_key=signing_key)
        self.custom_mode = px4_custom_mode("HOLD") if kind == "px4" else ARDUCOPTER_MODES["LOITER"]
        self.armed = False
        self.alt_m, self.takeoff_target = alt_m, None
        self.position_ned = [0.0, 0.0, -alt_m]
        self.heartbeat = True  # False: the link goes silent from our side
        self.drop_acks: collections.Counter = collections.Counter()  # command -> ACKs to swallow
        self.refuse: dict[int, int] = {}  # command -> MAV_RESULT to answer instead of ACCEPTED
        self.received: list[tuple[float, object]] = []
        self._running = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    @property
    def mode(self) -> str:
        return mode_name(self.autopilot, self.custom_mode)

    def set_mode(self, name: str) -> None:
        """What a pilot's switch (or a failsafe) does."""
        self.custom_mode = px4_custom_mode(name) if self.kind == "px4" else ARDUCOPTER_MODES[name]

    def of_type(self, kind: str, since: float = 0.0) -> list:
        return [m for t, m in list(self.received) if m.get_type() == kind and t >= since]

    def times(self, kind: str, since: float = 0.0) -> list[float]:
        return [t for t, m in list(self.received) if m.get_type() == kind and t >= since]

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self.conn.close()

    def _loop(self) -> None:
        last_hb = last_tel = 0.0
        last = time.monotonic()
        while self._running:
            m = self.conn.recv_match(blocking=True, timeout=0.005)
            now = time.monotonic()
            if m is not None and m.get_type() != "BAD_DATA":
                self.received.append((now, m))
                if m.get_type() == "COMMAND_LONG":
                    self._command(m)
            if self.takeoff_target is not None and self.alt_m < self.takeoff_target:
                self.alt_m = min(self.takeoff_target, self.alt_m + 3.0 * (now - last))  # climbs at 3 m/s
            last = now
            if self.heartbeat and now - last_hb >= 1.0:
                last_hb = now
                armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, self.autopilot, base, self.custom_mode,
                                             mavlink.MAV_STATE_ACTIVE)
            if self.heartbeat and now - last_tel >= 0.05:
                last_tel = now
                ms = int(now * 1000) & 0xFFFFFFFF
                self.conn.mav.global_position_int_send(ms, 473977420, 85455940, int((488 + self.alt_m) * 1000),
                                                       int(self.alt_m * 1000), 100, -50, 0, 9000)
                self.conn.mav.attitude_send(ms, 0.0, 0.0, 1.5707963, 0.0, 0.0, 0.25)
                self.position_ned[2] = -self.alt_m
                self.conn.mav.local_position_ned_send(ms, *self.position_ned, 1.0, -0.5, 0.0)

    def _recent_setpoints(self, window_s: float = 0.5) -> int:
        return len(self.times("SET_POSITION_TARGET_LOCAL_NED", time.monotonic() - window_s))

    def _command(self, m) -> None:
        if self.drop_acks[m.command] > 0:
            self.drop_acks[m.command] -= 1
            return
        result = self.refuse.get(m.command, mavlink.MAV_RESULT_ACCEPTED)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            result = self._apply(m)
        self.conn.mav.command_ack_send(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())

    def _apply(self, m) -> int:
        if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = m.param1 == 1
        elif m.command == mavlink.MAV_CMD_DO_SET_MODE:
            custom = (int(m.param2) << 16 | int(m.param3) << 24) if self.kind == "px4" else int(m.param2)
            if self.kind == "px4" and custom == px4_custom_mode("OFFBOARD") and self._recent_setpoints() < 2:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self.custom_mode = custom
        elif m.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            if self.kind == "px4" or not self.armed or self.custom_mode != ARDUCOPTER_MODES["GUIDED"]:
                return mavlink.MAV_RESULT_DENIED
            self.takeoff_target = m.param7
        elif m.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return mavlink.MAV_RESULT_ACCEPTED

"""A PX4 autopilot, emulated on a MAVLink link, for the simulated vehicle.

`Px4Autopilot` speaks MAVLink 2 over a pymavlink connection the way PX4 does towards an offboard
computer or a ground station (MAVSDK, vehicle_io's MAVLink backend): it owns the flight mode and
arming state, answers commands, takes velocity setpoints and streams telemetry. It knows nothing
of Zenoh and nothing of physics.

Threads: `start()` runs one link thread that alone reads and writes the connection: HEARTBEAT
at 1 Hz, COMMAND_ACKs, telemetry on its own schedule, the offboard-loss failsafe, all on the
wall clock, whatever the physics loop does (it may be busy rendering or stopped). The physics
loop talks to it through two thread-safe calls:
  setpoint_for(now) -> (vx, vy, vz, yaw_rate) body FRD command, or None = hold (hover)
  update_state(position_enu, velocity_enu, yaw_enu, yaw_rate_frd, roll, pitch, roll_rate, pitch_rate)
Telemetry extrapolates the last state by its velocity (at most MAX_EXTRAPOLATION_S).

Frames (MAVLink is NED / FRD, the project ENU; converted here at the boundary only):
  LOCAL_POSITION_NED: origin = the scene's geodetic origin (scene.origin lat/lon at its alt AMSL,
    i.e. ENU (0, 0, 0)); ENU (x, y, z) -> NED (y, x, -z). GPS_GLOBAL_ORIGIN says the same.
  GLOBAL_POSITION_INT: lat/lon 1e7 deg from the origin by common.geometry.enu_to_geodetic, alt mm
    AMSL, relative_alt mm above home (the ground below the spawn point), vx/vy/vz cm/s NED, hdg cdeg.
  ATTITUDE: yaw NED = pi/2 - yaw_enu (wrapped), yawspeed = FRD yaw rate (> 0 turning right).
  Setpoints: SET_POSITION_TARGET_LOCAL_NED velocity (+ yaw rate or yaw), any type_mask that ignores
    position and acceleration; MAV_FRAME_BODY_NED / BODY_OFFSET_NED: velocity in body FRD (heading
    only, as PX4); MAV_FRAME_LOCAL_NED / LOCAL_OFFSET_NED: world NED, turned into body FRD with
    the current heading. A used yaw field is an absolute NED heading, steered with a P-gain.

PX4 behaviour emulated (PX4 1.14/1.15 Commander and mavlink module):
  - boots disarmed in HOLD (AUTO.LOITER); HOLD/disarmed = hold still (the vehicle spawns airborne
    and never falls); home = the ground below the spawn point.
  - DO_SET_MODE (COMMAND_LONG/COMMAND_INT, and the SET_MODE message): ACCEPTED for HOLD, TAKEOFF,
    LAND, RTL and OFFBOARD; OFFBOARD only while setpoints stream: as PX4's offboard check, the newest
    setpoint must be younger than COM_OF_LOSS_T = 0.5 s (a stream must run > 2 Hz to stay there;
    MAVSDK switches right after its first setpoint), else MAV_RESULT_TEMPORARILY_REJECTED as PX4 answers
    any refused mode change (Commander: TRANSITION_DENIED -> TEMPORARILY_REJECTED), with the
    STATUSTEXT PX4 would send. Manual modes (no RC here), MISSION (no mission) and modes not
    emulated (READY, PRECLAND, FOLLOW_TARGET, unknown numbers) are refused the same way. PX4 quirk
    kept: a request without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED changes nothing and is ACCEPTED.
  - COMPONENT_ARM_DISARM: arm ACCEPTED; disarm ACCEPTED unless in the air, where PX4 refuses
    (TEMPORARILY_REJECTED) unless forced (param2 = 21196).
  - OFFBOARD flies setpoints only when armed; setpoints older than COM_OF_LOSS_T = 0.5 s switch
    to HOLD (heartbeat shows it, STATUSTEXT says it), never back by itself.
  - SET_MESSAGE_INTERVAL (-1 off, 0 default, > 0 us), GET_MESSAGE_INTERVAL, REQUEST_MESSAGE (and the
    legacy REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION) for the messages below; others
    DENIED (PX4: no such stream). NAV_TAKEOFF (param7 AMSL, NaN = 2.5 m above home; climbs when
    armed, then HOLD), NAV_LAND (descends at 0.7 m/s, disarms 2 s after touchdown),
    NAV_RETURN_TO_LAUNCH (climbs to the home altitude if below, flies above home, lands).
    Anything else: MAV_RESULT_UNSUPPORTED. ACKs target the sender's system/component; commands
    for another system or component are left to it (no ACK).
  - TIMESYNC and PING requests answered. PARAM_* not served (no parameter protocol).
Not emulated: missions, position/attitude/acceleration setpoints (ignored, counted), RC, geofence,
battery drain, PX4's land detector (landed = within TOUCHDOWN_M of the ground).
"""
from __future__ import annotations

import collections
import logging
import math
import threading
import time

import numpy as np

from common.geometry import enu_to_body_frd, enu_to_geodetic, wrap_pi, yaw_enu_to_ned
from common.mavlink import PX4_MODES, command_name, mavlink, px4_custom_mode

M = mavlink
HEARTBEAT_PERIOD_S = 1.0
OFFBOARD_LOSS_S = 0.5  # PX4 COM_OF_LOSS_T
TAKEOFF_DEFAULT_M = 2.5  # PX4 MIS_TAKEOFF_ALT, above home
LAND_SPEED = 0.7  # PX4 MPC_LAND_SPEED, m/s
DISARM_AFTER_LAND_S = 2.0  # PX4 COM_DISARM_LAND
RTL_SPEED = 5.0  # PX4 MPC_XY_CRUISE, m/s
CLIMB_SPEED = 1.5  # PX4 MPC_TKO_SPEED, m/s
TOUCHDOWN_M = 0.6  # height above the ground (z = 0) that counts as landed (vehicle radius 0.3 m + margin)
YAW_GAIN = 2.0  # rad/s per rad of heading error, for setpoints that give a yaw instead of a yaw rate
MAX_EXTRAPOLATION_S = 0.2
FORCE_MAGIC = 21196  # PX4: param2 of ARM_DISARM that forces it
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # 1.15.0 official release, as AUTOPILOT_VERSION encodes it

# telemetry PX4 streams on an onboard link, at the default rates here (Hz)
DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0, M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20.0, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0, M.MAVLINK_MSG_ID_SYS_STATUS: 2.0, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.1,
}
ON_REQUEST_ONLY = (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)
MAX_RATE_HZ = 100.0

# SYS_STATUS: what a healthy PX4 multicopter with GPS reports (no RC receiver here)
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)

FLYABLE_MODES = ("HOLD", "OFFBOARD", "TAKEOFF", "LAND", "RTL")
NOT_AVAILABLE = {"MANUAL": "no manual control input", "ALTCTL": "no manual control input",
                 "POSCTL": "no manual control input", "STABILIZED": "no manual control input",
                 "ACRO": "no manual control input", "MISSION": "no valid mission", "READY": "unsupported auto mode"}
BODY_FRAMES = (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
WORLD_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED)
MASK_POSITION = 0b111
MASK_VELOCITY = 0b111000
MASK_ACCEL = 0b111000000
MASK_YAW, MASK_YAW_RATE = 1024, 2048


class _Counters:
    """Stand-in for common.log.Counters when the emulator runs on its own (tests)."""

    def __init__(self, log):
        self.log, self.counts = log, collections.Counter()

    def inc(self, name, n=1):
        self.counts[name] += n

    def reject(self, reason, detail):
        self.inc(f"rejected.{reason}")
        self.log.debug("rejected %s: %s", reason, detail)


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX Euler angles (NED / FRD)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _mode_of(main: int, sub: int) -> str | None:
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or m != 4):
            return name
    if main == 4 and sub == 0:  # PX4: AUTO without a sub mode = MISSION
        return "MISSION"
    return None


class Px4Autopilot:
    def __init__(self, conn, origin: tuple[float, float, float], home_enu, yaw_enu: float = 0.0, *,
                 system_id: int = 1, component_id: int = M.MAV_COMP_ID_AUTOPILOT1, log=None, counters=None,
                 loss_timeout_s: float = OFFBOARD_LOSS_S):
        self.conn = conn
        self.system_id, self.component_id = int(system_id), int(component_id)
        self.log = log or logging.getLogger("px4")
        self.counters = counters or _Counters(self.log)
        self.loss_timeout_s = float(loss_timeout_s)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._texts: collections.deque = collections.deque(maxlen=16)
        self.reboot(origin, home_enu, yaw_enu)

    # ------------------------------------------------------------------ physics-loop interface

    def reboot(self, origin: tuple[float, float, float], home_enu, yaw_enu: float = 0.0) -> None:
        """Fresh boot at a (new) scene: disarmed, HOLD, default rates, the state at the spawn point and
        home on the ground below it (PX4 sets home where it took off, so relative_alt is the height
        above ground, as vehicle_io's altitude floor expects)."""
        now = time.monotonic()
        spawn = np.array(home_enu, float).reshape(3)
        with self._lock:
            self.origin = tuple(float(v) for v in origin)
            self.home = np.array([spawn[0], spawn[1], 0.0])
            self._boot = now
            self.armed, self.mode = False, "HOLD"
            self._state = (spawn, np.zeros(3), float(yaw_enu), 0.0, 0.0, 0.0, (0.0, 0.0), now)
            self._sp = None  # (t_rx, frame, vx, vy, vz, yaw or None, yaw_rate or None)
            self._takeoff_z = self._landed_since = None
            self._intervals = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ.items()}
            self._due = {mid: now for mid in self._intervals}
            self._next_hb = now

    def update_state(self, position_enu, velocity_enu, yaw_enu: float, yaw_rate_frd: float, roll: float = 0.0,
                     pitch: float = 0.0, roll_rate: float = 0.0, pitch_rate: float = 0.0,
                     now: float | None = None) -> None:
        """The vehicle's state after a physics step (ENU, yaw_enu rad, FRD yaw rate, FRD roll/pitch and
        their rates: ATTITUDE's rollspeed/pitchspeed, which control derotates the flow by)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            self._state = (np.array(position_enu, float).reshape(3), np.array(velocity_enu, float).reshape(3),
                           float(yaw_enu), float(yaw_rate_frd), float(roll), float(pitch),
                           (float(roll_rate), float(pitch_rate)), now)

    def setpoint_for(self, now: float | None = None) -> tuple[float, float, float, float] | None:
        """The body FRD command (vx fwd, vy right, vz down m/s, yaw rate right rad/s) to fly now, or None
        for hold (hover): disarmed, HOLD, OFFBOARD without a fresh setpoint."""
        now = time.monotonic() if now is None else now
        with self._lock:
            self._supervise(now)
            if not self.armed:
                return None
            pos, _, yaw, *_ = self._state
            if self.mode == "OFFBOARD":
                return self._offboard_command(yaw)
            if self.mode == "TAKEOFF":
                return 0.0, 0.0, -float(np.clip(self._takeoff_z - pos[2], -CLIMB_SPEED, CLIMB_SPEED)), 0.0
            if self.mode == "RTL":
                return self._rtl_command(pos, yaw)
            if self.mode == "LAND":
                return None if self._landed_since is not None else (0.0, 0.0, LAND_SPEED, 0.0)
            return None

    def status(self) -> dict:
        with self._lock:
            return {"mode": self.mode, "armed": self.armed, "landed": self._landed(self._state[0])}

    # ------------------------------------------------------------------ link thread

    def start(self) -> Px4Autopilot:
        self._thread = threading.Thread(target=self._run, name="px4-link", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.conn.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                wait = self.serve_once()
                self.conn.select(min(max(wait, 0.0), 0.05))
            except Exception as e:  # a bad packet or a socket hiccup must not end the link
                self.counters.reject("mavlink", f"{type(e).__name__}: {e}")
                time.sleep(0.05)

    def serve_once(self) -> float:
        """Handle everything received, send what is due; returns seconds until the next send is due."""
        while (msg := self.conn.recv_msg()) is not None:
            self._handle(msg)
        now = time.monotonic()
        with self._lock:
            self._supervise(now)
            due = [mid for mid, t in self._due.items() if t <= now and self._intervals.get(mid)]
            for mid in due:
                iv = self._intervals[mid]
                self._due[mid] = max(self._due[mid] + iv, now)  # never a burst to catch up
            hb = now >= self._next_hb
            if hb:
                self._next_hb = max(self._next_hb + HEARTBEAT_PERIOD_S, now)
            texts = list(self._texts)
            self._texts.clear()
        if hb:
            self._send_heartbeat()
        for severity, text in texts:
            self.conn.mav.statustext_send(severity, text.encode()[:50])
        for mid in due:
            self._send(mid, now)
        with self._lock:
            nxt = min([self._next_hb] + [t for mid, t in self._due.items() if self._intervals.get(mid)])
        return nxt - time.monotonic()

    # ------------------------------------------------------------------ state machine (under the lock)

    def _supervise(self, now: float) -> None:
        """Offboard-loss failsafe, touchdown and auto-disarm, take-off completion."""
        if self.mode == "OFFBOARD" and (self._sp is None or now - self._sp[0] > self.loss_timeout_s):
            self._set("HOLD", "Failsafe: offboard signal lost, holding", M.MAV_SEVERITY_CRITICAL)
            self.counters.inc("offboard_loss")
        pos = self._state[0]
        if self.mode == "TAKEOFF" and self.armed and abs(self._takeoff_z - pos[2]) < 0.2:
            self._set("HOLD", "Takeoff complete, holding")
        if self.mode == "LAND" and self.armed:
            if self._landed_since is None and self._landed(pos):
                self._landed_since = now
                self._say("Landing detected")
            if self._landed_since is not None and now - self._landed_since > DISARM_AFTER_LAND_S:
                self.armed = False
                self._say("Disarmed by landing")
        if self.mode == "RTL" and np.linalg.norm((pos - self.home)[:2]) < 1.0:
            self._set("LAND", "RTL: landing at home")

    def _set(self, mode: str, why: str | None = None, severity: int = M.MAV_SEVERITY_INFO) -> None:
        if mode != self.mode:
            self.log.info("PX4 mode %s -> %s%s", self.mode, mode, f" ({why})" if why else "")
        self.mode = mode
        self._landed_since = None
        if why:
            self._say(why, severity)

    def _say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self._texts.append((severity, text))

    @staticmethod
    def _landed(pos) -> bool:
        return float(pos[2]) <= TOUCHDOWN_M

    def _offboard_signal(self, now: float) -> bool:
        """PX4's offboard check: a setpoint younger than COM_OF_LOSS_T (so a stream must run > 2 Hz to last)."""
        return self._sp is not None and now - self._sp[0] <= self.loss_timeout_s

    def _offboard_command(self, yaw_enu: float) -> tuple[float, float, float, float]:
        _, frame, vx, vy, vz, yaw_ned, yaw_rate = self._sp
        if frame in WORLD_FRAMES:  # world NED -> ENU -> body FRD at the current heading
            vx, vy, vz = (float(c) for c in enu_to_body_frd(np.array([vy, vx, -vz]), yaw_enu))
        r = yaw_rate if yaw_rate is not None else 0.0
        if yaw_ned is not None:  # NED yaw grows clockwise, as the FRD yaw rate
            r += YAW_GAIN * wrap_pi(yaw_ned - yaw_enu_to_ned(yaw_enu))
        return vx, vy, vz, r

    def _rtl_command(self, pos, yaw_enu: float) -> tuple[float, float, float, float]:
        if pos[2] < self.home[2] - 1.0:  # below home altitude: climb first
            return 0.0, 0.0, -CLIMB_SPEED, 0.0
        d = (self.home - pos)[:2]
        speed = min(RTL_SPEED, 0.5 * float(np.linalg.norm(d)))
        v = d / max(float(np.linalg.norm(d)), 1e-6) * speed
        vx, vy, _ = enu_to_body_frd(np.array([v[0], v[1], 0.0]), yaw_enu)
        return float(vx), float(vy), 0.0, 0.0

    # ------------------------------------------------------------------ receiving

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counters.reject("mavlink", "bad data on the link")
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, src, kind)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(msg)
        elif kind == "SET_MODE":
            if msg.target_system in (0, self.system_id):
                main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
                self._ack(src, M.MAV_CMD_DO_SET_MODE, self._cmd_set_mode(msg.base_mode, main, sub))
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our clock
                self.conn.mav.timesync_send(time.monotonic_ns(), msg.ts1)
        elif kind == "PING":
            if msg.target_system == 0 and msg.target_component == 0:  # a request: PX4 answers it to the sender
                self.conn.mav.ping_send(msg.time_usec, msg.seq, src[0], src[1])
        elif kind == "HEARTBEAT":
            self.counters.inc("peer_heartbeats")

    def _ack(self, src, command: int, result: int) -> None:
        self.conn.mav.command_ack_send(command, result, 0, 0, src[0], src[1])
        self.counters.inc(f"ack.{mavlink.enums['MAV_RESULT'][result].name}")

    def _on_command(self, msg, src, kind: str) -> None:
        if msg.target_system not in (0, self.system_id) or msg.target_component not in (0, self.component_id):
            return  # for another system or component: its own addressee answers
        if kind == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        c = msg.command
        handler = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: lambda: self._cmd_arm(p[0], p[1]),
            M.MAV_CMD_DO_SET_MODE: lambda: self._cmd_set_mode(p[0], p[1], p[2]),
            M.MAV_CMD_SET_MESSAGE_INTERVAL: lambda: self._cmd_interval(p[0], p[1]),
            M.MAV_CMD_GET_MESSAGE_INTERVAL: lambda: self._cmd_get_interval(p[0]),
            M.MAV_CMD_REQUEST_MESSAGE: lambda: self._cmd_request(p[0]),
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda: self._cmd_request(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
            M.MAV_CMD_GET_HOME_POSITION: lambda: self._cmd_request(M.MAVLINK_MSG_ID_HOME_POSITION),
            M.MAV_CMD_NAV_TAKEOFF: lambda: self._cmd_takeoff(p[6]),
            M.MAV_CMD_NAV_LAND: lambda: self._cmd_mode_now("LAND", "Landing at current position"),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda: self._cmd_mode_now("RTL", "Returning to launch"),
        }.get(c)
        result = handler() if handler else M.MAV_RESULT_UNSUPPORTED
        if handler is None:
            self.counters.inc("unsupported_commands")
            self.log.info("PX4: %s unsupported", command_name(c))
        self._ack(src, c, result)

    def _cmd_arm(self, action: float, force: float) -> int:
        with self._lock:
            if round(action) == 1:
                if not self.armed:
                    self.armed = True
                    self._say("Armed by external command")
                    self.log.info("PX4 armed (%s)", self.mode)
                return M.MAV_RESULT_ACCEPTED
            if round(action) != 0:
                return M.MAV_RESULT_UNSUPPORTED  # PX4: a param1 other than 0 or 1
            if self.armed and not self._landed(self._state[0]) and round(force) != FORCE_MAGIC:
                self._say("Disarming denied: not landed", M.MAV_SEVERITY_CRITICAL)
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            if self.armed:
                self.armed = False
                self._say("Disarmed by external command")
                self.log.info("PX4 disarmed")
            return M.MAV_RESULT_ACCEPTED

    def _cmd_set_mode(self, base: float, main: float, sub: float) -> int:
        if not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_ACCEPTED  # PX4: no custom mode asked for -> nothing changes, ACCEPTED
        name = _mode_of(int(main), int(sub))
        with self._lock:
            if name is None or name in NOT_AVAILABLE:
                why = NOT_AVAILABLE.get(name or "", "unsupported mode")
                self._say(f"{name or f'mode {int(main)}.{int(sub)}'} not available: {why}", M.MAV_SEVERITY_CRITICAL)
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            if name == "OFFBOARD" and not self._offboard_signal(time.monotonic()):
                self._say("Offboard not available: no offboard signal", M.MAV_SEVERITY_CRITICAL)
                self.counters.inc("offboard_refused")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            if name == "TAKEOFF":
                self._takeoff_z = self.home[2] + TAKEOFF_DEFAULT_M
            self._set(name)
            return M.MAV_RESULT_ACCEPTED

    def _cmd_takeoff(self, alt_amsl: float) -> int:
        with self._lock:
            z = self.home[2] + TAKEOFF_DEFAULT_M if not math.isfinite(alt_amsl) else alt_amsl - self.origin[2]
            self._takeoff_z = max(float(z), float(self._state[0][2]))  # PX4 never descends to take off
            self._set("TAKEOFF", f"Takeoff to {self._takeoff_z + self.origin[2]:.1f} m AMSL")
        return M.MAV_RESULT_ACCEPTED

    def _cmd_mode_now(self, mode: str, text: str) -> int:
        with self._lock:
            self._set(mode, text)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_interval(self, msg_id: float, interval_us: float) -> int:
        mid = int(round(msg_id))
        if mid not in DEFAULT_RATES_HZ:
            return M.MAV_RESULT_FAILED  # PX4: no such stream -> FAILED
        with self._lock:
            if interval_us < 0:
                self._intervals[mid] = None
            elif interval_us == 0:
                self._intervals[mid] = 1.0 / DEFAULT_RATES_HZ[mid]
            else:
                self._intervals[mid] = max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ)
            self._due[mid] = time.monotonic()
        self.log.info("PX4: message %d every %s", mid, "never" if interval_us < 0 else
                      f"{self._intervals[mid]:.3f} s")
        return M.MAV_RESULT_ACCEPTED

    def _cmd_get_interval(self, msg_id: float) -> int:
        mid = int(round(msg_id))
        with self._lock:
            iv = self._intervals.get(mid)
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            us = int(HEARTBEAT_PERIOD_S * 1e6)
        elif mid in DEFAULT_RATES_HZ:
            us = -1 if iv is None else int(iv * 1e6)
        else:
            us = 0  # MAVLink: 0 = not available
        self.conn.mav.message_interval_send(mid, us)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_request(self, msg_id: float) -> int:
        mid = int(round(msg_id))
        if mid not in DEFAULT_RATES_HZ and mid not in ON_REQUEST_ONLY and mid != M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAV_RESULT_DENIED  # PX4: no stream for it
        self._send(mid, time.monotonic())
        return M.MAV_RESULT_ACCEPTED

    def _on_setpoint(self, m) -> None:
        if m.target_system not in (0, self.system_id) or m.target_component not in (0, self.component_id):
            return
        mask = m.type_mask
        if (mask & MASK_POSITION) != MASK_POSITION or (mask & MASK_ACCEL) != MASK_ACCEL or mask & MASK_VELOCITY:
            self.counters.reject("setpoint_mask", f"type_mask {mask}: only velocity (+ yaw / yaw rate) is flown")
            return
        if m.coordinate_frame not in BODY_FRAMES + WORLD_FRAMES:
            self.counters.reject("setpoint_frame", f"frame {m.coordinate_frame}: BODY_NED or LOCAL_NED only")
            return
        yaw = None if mask & MASK_YAW else float(m.yaw)
        rate = None if mask & MASK_YAW_RATE else float(m.yaw_rate)
        vals = [float(v) if math.isfinite(v) else 0.0 for v in (m.vx, m.vy, m.vz)]
        now = time.monotonic()
        with self._lock:
            self._sp = (now, m.coordinate_frame, *vals, yaw if yaw is None or math.isfinite(yaw) else None,
                        rate if rate is None or math.isfinite(rate) else None)
        self.counters.inc("setpoints")

    # ------------------------------------------------------------------ sending (link thread only)

    def _send_heartbeat(self) -> None:
        with self._lock:
            armed, mode = self.armed, self.mode
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if mode in FLYABLE_MODES:  # PX4 adds these for auto and offboard modes
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        self.conn.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, px4_custom_mode(mode),
                                     M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY)

    def _snapshot(self, now: float):
        with self._lock:
            pos, vel, yaw, rate, roll, pitch, tilt_rates, t = self._state
            boot, home, origin, armed, mode = self._boot, self.home, self.origin, self.armed, self.mode
        dt = min(max(now - t, 0.0), MAX_EXTRAPOLATION_S)
        # the state arrives once a camera frame; a PX4 streams its attitude as it is: roll and pitch too
        # go on at their rates, or a body camera's frame is rectified by a tilt up to a frame old
        roll_rate, pitch_rate = tilt_rates
        return (pos + vel * dt, vel, wrap_pi(yaw - rate * dt), rate, roll + roll_rate * dt, pitch + pitch_rate * dt,
                tilt_rates, boot, home, origin, armed, mode)

    def _send(self, mid: int, now: float) -> None:
        pos, vel, yaw_enu, rate, roll, pitch, (roll_rate, pitch_rate), boot, home, origin, armed, mode = \
            self._snapshot(now)
        mav = self.conn.mav
        ms = int((now - boot) * 1000) & 0xFFFFFFFF
        us = int((now - boot) * 1e6)
        yaw = yaw_enu_to_ned(yaw_enu)
        ned = np.array([pos[1], pos[0], -pos[2]])
        vned = np.array([vel[1], vel[0], -vel[2]])
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._send_heartbeat()
        elif mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = enu_to_geodetic(pos, *origin)
            hdg = int(round(math.degrees(yaw) * 100)) % 36000
            mav.global_position_int_send(ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                         int(round((pos[2] - home[2]) * 1000)),
                                         *(int(np.clip(round(v * 100), -32767, 32767)) for v in vned), hdg)
        elif mid == M.MAVLINK_MSG_ID_ATTITUDE:
            mav.attitude_send(ms, roll, pitch, yaw, roll_rate, pitch_rate, rate)
        elif mid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            mav.attitude_quaternion_send(ms, *_quaternion(roll, pitch, yaw), roll_rate, pitch_rate, rate)
        elif mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            mav.local_position_ned_send(ms, *(float(v) for v in ned), *(float(v) for v in vned))
        elif mid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon, alt = enu_to_geodetic(pos, *origin)
            cog = int(round(math.degrees(math.atan2(vned[1], vned[0])) * 100)) % 36000
            mav.gps_raw_int_send(us, M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                 int(round(alt * 1000)), 80, 120, int(round(math.hypot(vned[0], vned[1]) * 100)),
                                 cog, 12)
        elif mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            mav.sys_status_send(SENSORS, SENSORS, SENSORS, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
        elif mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            if self._landed(pos):
                landed = M.MAV_LANDED_STATE_ON_GROUND
            elif armed and mode == "TAKEOFF":
                landed = M.MAV_LANDED_STATE_TAKEOFF
            elif armed and mode == "LAND":
                landed = M.MAV_LANDED_STATE_LANDING
            else:
                landed = M.MAV_LANDED_STATE_IN_AIR
            mav.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, landed)
        elif mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = enu_to_geodetic(home, *origin)
            mav.home_position_send(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                   float(home[1]), float(home[0]), float(-home[2]), [1.0, 0.0, 0.0, 0.0],
                                   0.0, 0.0, 0.0, us)
        elif mid == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            mav.gps_global_origin_send(int(round(origin[0] * 1e7)), int(round(origin[1] * 1e7)),
                                       int(round(origin[2] * 1000)), us)
        elif mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
            mav.autopilot_version_send(caps, PX4_VERSION, PX4_VERSION, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                       0x5C5E_0000_0000_0000 | self.system_id)

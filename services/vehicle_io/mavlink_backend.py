"""vehicle_io's MAVLink backend: PX4 (OFFBOARD) or ArduPilot (GUIDED) over pymavlink, MAVLink 2.

Threads: the link thread reads every message, sends our HEARTBEAT at 1 Hz and streams the
current setpoint at `setpoint_hz` whenever we command; the worker thread runs the
acknowledged commands (stream rates, engage, release) so a slow ACK never stalls the link.
The node's loop only calls send() and status().

Safety rules kept here: we only command after an explicit engage() succeeded; on link loss
(no autopilot heartbeat for `link_timeout_s`) or when the pilot leaves OFFBOARD/GUIDED or
disarms, we stop commanding at once and never re-engage by ourselves: the autopilot's own
failsafe acts, and an operator must send "engage" again.
"""
from __future__ import annotations

import math
import queue
import threading
import time

import numpy as np

from common.geometry import ned_to_enu, yaw_ned_to_enu
from common.mavlink import (
    ARDUCOPTER_MODES,
    TYPE_MASK_VELOCITY_YAW_RATE,
    command_name,
    connect,
    mavlink,
    mode_name,
    px4_custom_mode,
    read_signing_key,
    result_name,
)
from common.messages import Attitude, GpsFix, Header, VehicleState, VelocityCommand

HEARTBEAT_PERIOD_S = 1.0
STREAM_BEFORE_OFFBOARD_S = 1.0  # PX4 refuses OFFBOARD unless setpoints already flow (> 2 Hz)
MODE_CONFIRM_S = 3.0  # the autopilot's heartbeat must show the mode and arming we asked for
TELEMETRY = {"GLOBAL_POSITION_INT": mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
             "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
             "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED}
HANDLED = (*TELEMETRY, "HOME_POSITION")


class CommandError(RuntimeError):
    """An autopilot command that was refused or never acknowledged; the text names both."""


class MavlinkBackend:
    name = "mavlink"

    def __init__(self, bus, cfg: dict, counters, log):
        m = cfg["mavlink"]
        self.bus, self.counters, self.log = bus, counters, log
        self.autopilot = m["autopilot"]
        if self.autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"vehicle_io.mavlink.autopilot must be px4 or ardupilot, not {self.autopilot!r}")
        self.url = m["url"]
        self.setpoint_period = 1.0 / float(m["setpoint_hz"])
        self.telemetry_us = int(1e6 / float(m["telemetry_hz"]))
        self.attitude_us = int(1e6 / float(m["attitude_hz"]))
        self.link_timeout_s = float(m["link_timeout_s"])
        self.ack_timeout_s, self.ack_retries = float(m["ack_timeout_s"]), int(m["ack_retries"])
        self.takeoff_alt_m = float(m["takeoff_alt_m"])
        key = read_signing_key(m["signing_key_file"]) if m.get("signing_key_file") else None
        self.conn = connect(self.url, int(m["system_id"]), int(m["component_id"]), int(m["baud"]), signing_key=key)
        if key is not None:
            log.info("MAVLink 2 signing on: unsigned or wrongly signed messages are dropped (rejected.mavlink)")
        self.pubs = {t: bus.stream(t) for t in ("gps", "attitude", "vehicle_state")}
        self._send_lock = threading.Lock()  # pymavlink's sequence counter is not thread-safe
        self._lock = threading.Lock()
        self._acks: queue.Queue = queue.Queue()
        self._jobs: queue.Queue = queue.Queue()
        self.target: tuple[int, int] | None = None
        self.link = "waiting"
        self.armed, self.mode, self.engaged, self.error = False, "", False, ""
        self._last_hb_rx = 0.0
        self._streaming = False
        self._setpoint = (0.0, 0.0, 0.0, 0.0)
        self._setpoint_at = 0.0
        self.setpoint_timeout_s = float(cfg["watchdog_s"])
        self._yaw_ned = 0.0
        self._yaw_rate = 0.0
        self.position_ned: np.ndarray | None = None
        self.relative_alt_m: float | None = None
        self.home_ned: np.ndarray | None = None  # HOME_POSITION's local position, else where we engaged
        self._home_reported = False
        self._seq = 0
        self._running = True
        self._threads = [threading.Thread(target=self._link_loop, name="mavlink-link", daemon=True),
                         threading.Thread(target=self._work_loop, name="mavlink-worker", daemon=True)]
        for t in self._threads:
            t.start()
        log.info("MAVLink backend on %s for %s; waiting for the autopilot's heartbeat", self.url, self.autopilot)

    # ------------------------------------------------------------------ node interface

    def send(self, cmd: VelocityCommand) -> None:
        """The setpoint to stream from now on (body FRD = BODY_NED); flown only while engaged."""
        with self._lock:
            self._setpoint, self._setpoint_at = (cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate), time.monotonic()

    def request(self, action: str) -> None:
        self._jobs.put(action)

    def status(self) -> dict:
        with self._lock:
            return {"link": self.link, "armed": self.armed, "autopilot_mode": self.mode, "engaged": self.engaged,
                    "error": self.error}

    def position_from_home_enu(self) -> np.ndarray | None:
        """(east, north) of the local position from home, and the height above home (the autopilot's
        relative altitude: home is where it took off); None until both are known."""
        with self._lock:
            if self.position_ned is None or self.home_ned is None or self.relative_alt_m is None:
                return None
            east, north, _ = ned_to_enu(self.position_ned - self.home_ned)
            return np.array([east, north, self.relative_alt_m])

    def yaw_enu(self) -> float:
        return yaw_ned_to_enu(self._yaw_ned)

    def close(self) -> None:
        self._running = False
        self._jobs.put(None)
        for t in self._threads:
            t.join(timeout=2.0)
        self.conn.close()

    # ------------------------------------------------------------------ link thread

    def _link_loop(self) -> None:
        last_hb = last_sp = 0.0
        while self._running:
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.005)
                if msg is not None:
                    self._handle(msg)
                now = time.monotonic()
                if now - last_hb >= HEARTBEAT_PERIOD_S:
                    last_hb = now
                    with self._send_lock:
                        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                                     0, 0, mavlink.MAV_STATE_ACTIVE)
                if self._streaming and now - last_sp >= self.setpoint_period:
                    last_sp = now
                    self._send_setpoint()
                self._check_link(now)
            except Exception as e:  # a broken packet or a socket hiccup must not end the link thread
                self.counters.reject("mavlink", f"{type(e).__name__}: {e}")
                time.sleep(0.05)

    def _send_setpoint(self) -> None:
        with self._lock:
            vx, vy, vz, r = self._setpoint
            stale = time.monotonic() - self._setpoint_at > self.setpoint_timeout_s
        if stale:  # nobody fed us (a stalled node): hover, whatever the node's watchdog believes
            vx = vy = vz = r = 0.0
            self.counters.inc("stale_setpoint_hover")
        if self.target is None:
            return
        with self._send_lock:
            self.conn.mav.set_position_target_local_ned_send(
                int(time.monotonic() * 1000) & 0xFFFFFFFF, self.target[0], self.target[1],
                mavlink.MAV_FRAME_BODY_NED, TYPE_MASK_VELOCITY_YAW_RATE, 0, 0, 0, vx, vy, vz, 0, 0, 0, 0, r)
        self.counters.inc("setpoints_sent")

    def _check_link(self, now: float) -> None:
        if self.link == "ok" and now - self._last_hb_rx > self.link_timeout_s:
            self._disengage(f"no autopilot heartbeat for {self.link_timeout_s:.1f} s", link="lost")
            self.counters.inc("link_lost")

    def _disengage(self, why: str, link: str | None = None) -> None:
        """Stop commanding now: the autopilot's own failsafe (offboard loss, GUIDED timeout) takes over."""
        with self._lock:
            was = self.engaged or self._streaming
            self._streaming = self.engaged = False
            if link:
                self.link = link
        if was or link:
            self.log.warning("stopped commanding: %s; waiting for an explicit engage", why)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counters.reject("mavlink", "bad data on the link")
            return
        src = msg.get_srcSystem(), msg.get_srcComponent()
        if kind == "HEARTBEAT":
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type in (mavlink.MAV_TYPE_GCS,
                                                                               mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                return  # a ground station or another companion, not the flight controller
            self._on_heartbeat(msg, src)
        elif self.target is None or src[0] != self.target[0]:
            return
        elif kind == "COMMAND_ACK":
            self._acks.put(msg)
        elif kind in HANDLED:
            getattr(self, f"_on_{kind.lower()}")(msg)
        elif kind == "STATUSTEXT":
            self.log.info("autopilot: %s", msg.text)

    def _on_heartbeat(self, msg, src) -> None:
        first = self.target is None
        self.target = src  # the flight controller's ids, from its own heartbeat (pymavlink leaves compid 0)
        self._last_hb_rx = time.monotonic()
        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        mode = mode_name(msg.autopilot, msg.custom_mode)
        with self._lock:
            back = self.link != "ok"
            self.link, self.armed, self.mode = "ok", armed, mode
            engaged = self.engaged
        if back:
            self.log.info("autopilot %d/%d heartbeat: %s, %s", src[0], src[1], mode,
                          "armed" if armed else "disarmed")
            self._jobs.put("intervals")
        if first:
            self.counters.inc("link_up")
        if engaged and (not armed or mode != self._own_mode()):
            self._disengage(f"the autopilot is now {mode}, {'armed' if armed else 'disarmed'} (pilot or failsafe)")
            self.counters.inc("pilot_took_over")

    def _own_mode(self) -> str:
        return "OFFBOARD" if self.autopilot == "px4" else "GUIDED"

    def _header(self, frame: str) -> Header:
        self._seq += 1
        return Header(self.bus.vehicle, self._seq, time.time_ns(), frame)

    def _on_global_position_int(self, m) -> None:
        self.relative_alt_m = m.relative_alt / 1000.0
        self.pubs["gps"].send(GpsFix(header=self._header("base_link"), lat_deg=m.lat * 1e-7, lon_deg=m.lon * 1e-7,
                                     alt_amsl=m.alt / 1000.0, vel_ned=np.array([m.vx, m.vy, m.vz], float) / 100.0,
                                     relative_alt_m=self.relative_alt_m))

    def _on_attitude(self, m) -> None:
        self._yaw_ned, self._yaw_rate = float(m.yaw), float(m.yawspeed)  # NED yaw rate > 0 = turning right = FRD
        self.pubs["attitude"].send(Attitude(header=self._header("base_link"), roll_rad=float(m.roll),
                                            pitch_rad=float(m.pitch), yaw_enu_rad=self.yaw_enu(),
                                            yaw_rate_frd=self._yaw_rate,
                                            # body rates: the Euler rates near level, to carry a sample to a frame
                                            roll_rate_frd=float(m.rollspeed), pitch_rate_frd=float(m.pitchspeed)))

    def _on_local_position_ned(self, m) -> None:
        with self._lock:
            self.position_ned = np.array([m.x, m.y, m.z], float)
        self.pubs["vehicle_state"].send(VehicleState(
            header=self._header("enu"), position_enu=ned_to_enu([m.x, m.y, m.z]),
            velocity_enu=ned_to_enu([m.vx, m.vy, m.vz]), yaw_enu_rad=self.yaw_enu(),
            yaw_rate_frd=self._yaw_rate))

    def _on_home_position(self, m) -> None:
        with self._lock:
            self.home_ned, self._home_reported = np.array([m.x, m.y, m.z], float), True

    # ------------------------------------------------------------------ worker thread

    def _work_loop(self) -> None:
        jobs = {"intervals": self._request_intervals, "engage": self._engage, "release": self._release}
        while self._running:
            job = self._jobs.get()
            if job is None:
                return
            if job not in jobs:
                self.counters.reject("request", f"unknown request {job!r}")
                continue
            try:
                jobs[job]()
            except Exception as e:  # refused, unanswered, or the link itself failed: report, keep serving
                text = str(e) if isinstance(e, CommandError) else f"{job}: {type(e).__name__}: {e}"
                with self._lock:
                    self.error = text
                self.counters.reject(job, text)
                if job == "engage":
                    self._disengage(f"engage failed: {text}")
            finally:
                self.counters.inc(f"{job}_done")

    def command(self, cmd: int, *params: float) -> None:
        """COMMAND_LONG until acknowledged: resent with confirmation + 1 after each ack timeout;
        IN_PROGRESS keeps waiting; any other result than ACCEPTED raises CommandError."""
        if self.target is None:
            raise CommandError(f"{command_name(cmd)}: no autopilot on {self.url}")
        p = list(params) + [0.0] * (7 - len(params))
        while not self._acks.empty():  # answers to a command we gave up on
            self._acks.get_nowait()
        for attempt in range(self.ack_retries):
            with self._send_lock:
                self.conn.mav.command_long_send(self.target[0], self.target[1], cmd, attempt, *p)
            deadline = time.monotonic() + self.ack_timeout_s
            while (left := deadline - time.monotonic()) > 0:
                try:
                    ack = self._acks.get(timeout=left)
                except queue.Empty:
                    break
                if ack.command != cmd:
                    continue
                if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    deadline = time.monotonic() + self.ack_timeout_s
                    continue
                if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                    raise CommandError(f"{command_name(cmd)} refused: {result_name(ack.result)}")
                return
            self.counters.inc("ack_retries")
            self.log.warning("%s: no COMMAND_ACK within %.1f s (try %d of %d)", command_name(cmd),
                             self.ack_timeout_s, attempt + 1, self.ack_retries)
        raise CommandError(f"{command_name(cmd)}: no COMMAND_ACK after {self.ack_retries} tries of "
                           f"{self.ack_timeout_s:.1f} s")

    def _request_intervals(self) -> None:
        for name, msg_id in TELEMETRY.items():
            try:
                self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                             self.attitude_us if name == "ATTITUDE" else self.telemetry_us)
            except CommandError as e:  # the autopilot's default rates may do: say so, go on
                self.counters.reject("message_interval", f"{name}: {e}")
        try:
            self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        except CommandError as e:  # then home is where we engage
            self.counters.reject("home_position", str(e))

    def _set_mode(self, name: str) -> None:
        if self.autopilot == "px4":
            custom = px4_custom_mode(name)
            self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                         (custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        else:
            self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                         ARDUCOPTER_MODES[name])

    def _await(self, what: str, ok, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not ok():
            if self.link != "ok":
                raise CommandError(f"{what}: the autopilot link is {self.link}")
            if time.monotonic() > deadline:
                raise CommandError(f"{what}: not reached within {timeout_s:.0f} s (autopilot says {self.mode}, "
                                   f"{'armed' if self.armed else 'disarmed'})")
            time.sleep(0.05)

    def _engage(self) -> None:
        """PX4: stream setpoints, OFFBOARD, arm. ArduPilot: GUIDED, arm, take off, then stream."""
        if self.link != "ok":
            raise CommandError(f"engage: no autopilot link (link {self.link})")
        with self._lock:
            self.error = ""
            self._setpoint = (0.0, 0.0, 0.0, 0.0)
            if not self._home_reported:
                self.home_ned = None if self.position_ned is None else self.position_ned.copy()
        self.log.info("engage (%s)", self.autopilot)
        if self.autopilot == "px4":
            self._streaming = True
            time.sleep(STREAM_BEFORE_OFFBOARD_S)
            self._set_mode("OFFBOARD")
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        else:
            self._set_mode("GUIDED")
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if (self.relative_alt_m or 0.0) < 0.9 * self.takeoff_alt_m:
                # ArduPilot's takeoff altitude (param7) is relative to home; setpoints would cut the climb
                self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, self.takeoff_alt_m)
                self._await("take-off", lambda: (self.relative_alt_m or 0.0) >= 0.9 * self.takeoff_alt_m, 60.0)
            self._streaming = True
        self._await(f"{self._own_mode()} and armed", lambda: self.armed and self.mode == self._own_mode(),
                    MODE_CONFIRM_S)
        with self._lock:
            if self.link != "ok" or not self._streaming:  # lost (and disengaged) while we waited
                raise CommandError(f"engage: the autopilot link is {self.link}")
            self.engaged = True
            if self.home_ned is None and self.position_ned is not None and not self._home_reported:
                self.home_ned = self.position_ned.copy()
        self.counters.inc("engaged")
        self.log.info("engaged: %s, armed", self.mode)

    def _release(self) -> None:
        self._disengage("released on request")
        self._set_mode("HOLD" if self.autopilot == "px4" else "LOITER")

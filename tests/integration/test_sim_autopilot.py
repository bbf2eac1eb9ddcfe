"""The simulator's PX4 emulation (sim_bridge.autopilot) against a pymavlink peer on real UDP.

Most tests drive the emulator directly with a kinematic vehicle stepped in real time by a
thread of the test (no Zenoh); the last one goes through the real `python -m sim_bridge
--mavlink` process behind a router, where the camera still comes on Zenoh.
"""
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from common.geometry import geodetic_to_enu
from common.mavlink import connect, mavlink, px4_custom_mode, px4_mode_name, result_name
from deploy.stack.launcher import Stack, free_port
from sim_bridge.airframe import RigidVehicle
from sim_bridge.autopilot import Px4Autopilot
from sim_bridge.vehicle import Vehicle
from tests.helpers import Tap, stack_config

M = mavlink
SCENES = Path(__file__).resolve().parents[2] / "scenes"
ORIGIN = (47.3769, 8.5417, 408.0)
START = (5.0, -3.0, 10.0)
YAW_ENU = math.radians(30.0)  # heading 60 deg (NED): "forward" is along no axis


class Peer:
    """A companion computer on the link: pymavlink on udpin, single-threaded; while `setpoint` is set
    it streams it at 20 Hz from every pump()."""

    def __init__(self, port: int):
        self.conn = connect(f"udpin:127.0.0.1:{port}", 255, 190)
        self.setpoint = None  # (frame, vx, vy, vz, yaw_rate)
        self.log: list[tuple[float, object]] = []
        self._next_sp = 0.0

    def pump(self, seconds: float, until=None):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if self.setpoint is not None and time.monotonic() >= self._next_sp:
                self._next_sp = time.monotonic() + 0.05
                frame, vx, vy, vz, r = self.setpoint
                self.conn.mav.set_position_target_local_ned_send(
                    0, 1, 1, frame, 1479, 0, 0, 0, vx, vy, vz, 0, 0, 0, 0, r)
            self.conn.select(0.01)
            while (m := self.conn.recv_msg()) is not None:
                if m.get_type() == "BAD_DATA":
                    continue
                self.log.append((time.monotonic(), m))
                if until is not None and until(m):
                    return m
        return None

    def wait(self, kind: str, pred=lambda m: True, timeout_s: float = 5.0):
        return self.pump(timeout_s, lambda m: m.get_type() == kind and pred(m))

    def since(self, t0: float, kind: str) -> list:
        return [m for t, m in self.log if t >= t0 and m.get_type() == kind]

    def command(self, cmd: int, *params: float) -> int:
        self.conn.mav.command_long_send(1, 1, cmd, 0, *(list(params) + [0.0] * (7 - len(params))))
        ack = self.wait("COMMAND_ACK", lambda m: m.command == cmd, 3.0)
        assert ack is not None, f"no COMMAND_ACK for {cmd}"
        assert (ack.target_system, ack.target_component) == (255, 190), "ACK not addressed to the sender"
        return ack.result

    def set_mode(self, name: str) -> int:
        c = px4_custom_mode(name)
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (c >> 16) & 0xFF,
                            (c >> 24) & 0xFF)

    def heartbeat(self, pred=lambda m: True, timeout_s: float = 3.0):
        hb = self.wait("HEARTBEAT", lambda m: m.get_srcSystem() == 1 and pred(m), timeout_s)
        assert hb is not None, "no autopilot heartbeat"
        return hb

    def wait_mode(self, name: str, timeout_s: float = 3.0):
        return self.wait("HEARTBEAT", lambda m: px4_mode_name(m.custom_mode) == name, timeout_s)

    def position(self) -> np.ndarray:
        """The next LOCAL_POSITION_NED as ENU."""
        m = self.wait("LOCAL_POSITION_NED", timeout_s=2.0)
        assert m is not None, "no LOCAL_POSITION_NED"
        return np.array([m.y, m.x, -m.z])

    def engage(self) -> None:
        """What vehicle_io does on PX4: stream zero setpoints, OFFBOARD, arm."""
        self.setpoint = (M.MAV_FRAME_BODY_NED, 0.0, 0.0, 0.0, 0.0)
        self.pump(0.5)
        assert self.set_mode("OFFBOARD") == M.MAV_RESULT_ACCEPTED
        assert self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert self.wait_mode("OFFBOARD") is not None


class Rig:
    """The emulator on udpout, a Vehicle stepped at 20 Hz on the wall clock, and a Peer."""

    def __init__(self, start=START, yaw=YAW_ENU, rigid: bool = False):
        port = free_port()
        self.peer = Peer(port)  # bound before the autopilot sends
        self.ap = Px4Autopilot(connect(f"udpout:127.0.0.1:{port}", 1, 1), ORIGIN, start, yaw).start()
        self.vehicle = RigidVehicle(start, yaw) if rigid else Vehicle(start, yaw, tau=0.3)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._physics, daemon=True)
        self._thread.start()
        self.peer.heartbeat()

    def _physics(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(0.05):
            now = time.monotonic()
            u = self.ap.setpoint_for(now)
            self.vehicle.step(u or (0.0, 0.0, 0.0, 0.0), now - last)
            last = now
            v = self.vehicle
            self.ap.update_state(v.position, v.velocity, v.yaw_enu, v.yaw_rate, *v.attitude()[:2], *v.tilt_rates)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.ap.close()
        self.peer.conn.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def test_heartbeat_and_telemetry_say_px4_disarmed_in_hold_at_the_spawn_point(rig):
    peer = rig.peer
    hb = peer.heartbeat()
    assert hb.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == px4_custom_mode("HOLD") and hb.system_status == M.MAV_STATE_STANDBY
    assert np.allclose(peer.position(), START, atol=1e-3)
    g = peer.wait("GLOBAL_POSITION_INT")
    assert np.allclose(geodetic_to_enu(g.lat * 1e-7, g.lon * 1e-7, g.alt / 1000, *ORIGIN), START, atol=0.05)
    assert g.relative_alt == round(START[2] * 1000) and abs(g.hdg - 6000) <= 1  # home on the ground; heading 60
    att = peer.wait("ATTITUDE")
    assert att.yaw == pytest.approx(math.radians(60.0), abs=1e-4)
    home = peer.wait("HOME_POSITION", timeout_s=5.0)
    assert (home.x, home.y, home.z) == pytest.approx((START[1], START[0], 0.0), abs=1e-3)  # on the ground
    ext = peer.wait("EXTENDED_SYS_STATE")
    assert ext.landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert peer.wait("SYS_STATUS") is not None
    assert peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    hb = peer.heartbeat(lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == M.MAV_STATE_ACTIVE and px4_mode_name(hb.custom_mode) == "HOLD"


def test_offboard_is_refused_without_a_setpoint_stream_and_accepted_with_one(rig):
    peer = rig.peer
    r = peer.set_mode("OFFBOARD")
    assert r == M.MAV_RESULT_TEMPORARILY_REJECTED, result_name(r)
    assert peer.wait("STATUSTEXT", lambda m: "Offboard" in m.text) is not None
    assert px4_mode_name(peer.heartbeat().custom_mode) == "HOLD"
    peer.setpoint = (M.MAV_FRAME_BODY_NED, 0.0, 0.0, 0.0, 0.0)
    peer.pump(0.5)
    r = peer.set_mode("OFFBOARD")
    assert r == M.MAV_RESULT_ACCEPTED, result_name(r)
    assert peer.wait_mode("OFFBOARD") is not None
    assert rig.ap.status() == {"mode": "OFFBOARD", "armed": False, "landed": False}


def test_body_forward_setpoint_flies_along_the_heading_by_speed_times_time(rig):
    peer = rig.peer
    peer.engage()
    p0 = peer.position()
    peer.setpoint = (M.MAV_FRAME_BODY_NED, 2.0, 0.0, 0.0, 0.0)
    peer.pump(2.0)
    p1 = peer.position()
    g = peer.wait("GLOBAL_POSITION_INT")
    local = peer.wait("LOCAL_POSITION_NED")  # sent in the same tick as g
    d = p1 - p0
    heading = np.array([math.cos(YAW_ENU), math.sin(YAW_ENU), 0.0])
    forward = float(d @ heading)
    # 2 m/s for 2 s, less the first-order lag (tau 0.3 s, 4 m/s^2 cap): about 3.3 m
    assert 2.6 < forward < 4.3, d
    assert np.linalg.norm(d - forward * heading) < 0.3, d
    enu = geodetic_to_enu(g.lat * 1e-7, g.lon * 1e-7, g.alt / 1000, *ORIGIN)
    assert np.allclose(enu, [local.y, local.x, -local.z], atol=0.3), (enu, local)
    assert g.relative_alt == pytest.approx(-local.z * 1000, abs=300)  # home on the ground at the origin altitude
    assert math.hypot(g.vx, g.vy) == pytest.approx(200, abs=40)  # cm/s


def test_the_rigid_airframe_reports_its_pitch_and_pitch_rate_as_it_accelerates():
    """ATTITUDE carries the body's roll/pitch speeds (control derotates the flow by them): the nose goes
    down to accelerate forward, and pitchspeed is the pitch's own rate of change."""
    r = Rig(rigid=True)
    try:
        peer = r.peer
        peer.engage()
        peer.setpoint = (M.MAV_FRAME_BODY_NED, 6.0, 0.0, 0.0, 0.0)
        seen = []
        peer.pump(1.5, lambda m: m.get_type() == "ATTITUDE" and seen.append((m.time_boot_ms * 1e-3, m.pitch,
                                                                               m.pitchspeed)) and False)
    finally:
        r.close()
    t, pitch, rate = (np.array(c) for c in zip(*seen, strict=True))
    assert pitch.min() < -math.radians(10)  # nose down (FRD pitch + = nose up)
    assert np.abs(rate).max() > 0.3  # rad/s: a rate reported, not zeros
    slope = np.gradient(pitch, t)  # ATTITUDE's rate against the pitch's own change, where it is changing
    moving = np.abs(slope) > 0.3
    err, size = np.abs(rate[moving] - slope[moving]), np.abs(slope[moving])
    assert moving.sum() >= 3 and np.median(err) < 0.5 * np.median(size)


def test_local_ned_setpoint_flies_along_the_world_axis_whatever_the_heading(rig):
    peer = rig.peer
    peer.engage()
    p0 = peer.position()
    peer.setpoint = (M.MAV_FRAME_LOCAL_NED, 1.5, 0.0, 0.0, 0.0)  # north
    peer.pump(2.0)
    d = peer.position() - p0
    assert 1.9 < d[1] < 3.2, d  # north, about 1.5 m/s x 2 s minus the lag
    assert abs(d[0]) < 0.3 and abs(d[2]) < 0.2, d
    assert rig.vehicle.yaw_enu == pytest.approx(YAW_ENU, abs=1e-3)  # no yaw rate asked: the nose stays


def test_setpoint_loss_switches_to_hold_which_stops_the_vehicle_and_sticks(rig):
    peer = rig.peer
    peer.engage()
    peer.setpoint = (M.MAV_FRAME_BODY_NED, 2.0, 0.0, 0.0, 0.0)
    peer.pump(1.0)
    peer.setpoint = None
    t_stop = time.monotonic()
    while rig.ap.status()["mode"] != "HOLD" and time.monotonic() - t_stop < 3.0:
        time.sleep(0.02)
    lost_after = time.monotonic() - t_stop
    assert rig.ap.status()["mode"] == "HOLD"
    assert 0.4 < lost_after < 1.2, lost_after  # COM_OF_LOSS_T = 0.5 s
    assert peer.wait_mode("HOLD") is not None, "heartbeat does not report the failsafe"
    assert any("offboard" in m.text.lower() for m in peer.since(t_stop, "STATUSTEXT"))
    peer.pump(1.5)
    m = peer.wait("LOCAL_POSITION_NED")
    assert math.hypot(m.vx, m.vy) < 0.1, "still moving in HOLD"
    peer.setpoint = (M.MAV_FRAME_BODY_NED, 2.0, 0.0, 0.0, 0.0)  # setpoints again: PX4 does not go back
    peer.pump(1.0)
    assert rig.ap.status()["mode"] == "HOLD"
    m = peer.wait("LOCAL_POSITION_NED")
    assert math.hypot(m.vx, m.vy) < 0.1


def _rate(peer: Peer, kind: str, seconds: float) -> float:
    t0 = time.monotonic()
    peer.pump(seconds)
    return len(peer.since(t0, kind)) / seconds


def test_set_message_interval_changes_the_rate(rig):
    peer = rig.peer
    assert 12 <= _rate(peer, "LOCAL_POSITION_NED", 1.0) <= 30  # default 20 Hz
    assert peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 200_000) \
        == M.MAV_RESULT_ACCEPTED
    assert 3 <= _rate(peer, "LOCAL_POSITION_NED", 2.0) <= 8  # 5 Hz
    assert peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000) == M.MAV_RESULT_ACCEPTED
    assert _rate(peer, "ATTITUDE", 1.0) >= 30  # 50 Hz asked
    assert peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1) \
        == M.MAV_RESULT_ACCEPTED
    peer.pump(0.2)
    assert _rate(peer, "LOCAL_POSITION_NED", 1.0) == 0
    assert peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0) \
        == M.MAV_RESULT_ACCEPTED
    assert 12 <= _rate(peer, "LOCAL_POSITION_NED", 1.0) <= 30  # back to the default
    assert peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 100_000) \
        == M.MAV_RESULT_FAILED  # no such stream here


def test_commands_get_the_answers_px4_gives(rig):
    peer = rig.peer
    assert peer.command(M.MAV_CMD_DO_DIGICAM_CONTROL) == M.MAV_RESULT_UNSUPPORTED
    t0 = time.monotonic()
    assert peer.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    v = peer.since(t0, "AUTOPILOT_VERSION")  # sent before the ACK, as PX4 does
    assert v and v[0].capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert peer.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_BATTERY_STATUS) == M.MAV_RESULT_DENIED
    assert peer.set_mode("POSCTL") == M.MAV_RESULT_TEMPORARILY_REJECTED  # no RC in the sim
    assert peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED  # in the air
    assert peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == M.MAV_RESULT_ACCEPTED  # forced
    assert not rig.ap.status()["armed"]


def test_takeoff_climbs_to_the_altitude_asked_then_holds(rig):
    peer = rig.peer
    assert peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    target_amsl = ORIGIN[2] + START[2] + 2.0
    assert peer.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, target_amsl) \
        == M.MAV_RESULT_ACCEPTED
    assert peer.wait_mode("TAKEOFF") is not None
    assert peer.wait_mode("HOLD", timeout_s=10.0) is not None, "take-off never completed"
    peer.pump(1.0)
    assert peer.position()[2] == pytest.approx(START[2] + 2.0, abs=0.3)


def test_sim_bridge_process_flies_mavlink_setpoints_in_real_time_even_when_configured_lockstep(tmp_path):
    """The real service behind a router: PX4 on MAVLink, camera and truth on Zenoh, no gps/attitude
    there (vehicle_io owns those with a real autopilot). Lockstep config: it still runs in real time."""
    from common.messages import GpsFix, Image, Odometry
    cfg = stack_config("lockstep")
    port = free_port()
    peer = Peer(port)
    scene = SCENES / "empty.yaml"
    with Stack(cfg, scene, tmp_path, services=("sim_bridge",),
               extra_args={"sim_bridge": ["--mavlink", f"udpout:127.0.0.1:{port}", "--autostart"]}) as stack:
        images = Tap(stack.session, cfg["vehicle"], "image", Image)
        gps = Tap(stack.session, cfg["vehicle"], "gps", GpsFix)
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)
        hb = peer.heartbeat(timeout_s=20.0)
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert images.wait(lambda m: True, 20.0) is not None, "no camera frames on Zenoh"
        g = peer.wait("GLOBAL_POSITION_INT")
        assert np.allclose(geodetic_to_enu(g.lat * 1e-7, g.lon * 1e-7, g.alt / 1000, 47.3769, 8.5417, 408.0),
                           [0.0, 0.0, 10.0], atol=0.05)
        peer.engage()
        p0 = peer.position()
        peer.setpoint = (M.MAV_FRAME_BODY_NED, 2.0, 0.0, 0.0, 0.0)
        peer.pump(2.0)
        p1 = peer.position()
        truth = odo.wait(lambda m: True, 5.0)
        peer.setpoint = None
        assert peer.wait_mode("HOLD", 5.0) is not None
        assert not gps.poll(), "sim published gps on Zenoh in MAVLink mode"
    assert 2.3 < p1[0] - p0[0] < 4.5 and abs(p1[1] - p0[1]) < 0.3, (p0, p1)  # east = the scene's heading
    assert truth is not None and np.linalg.norm(truth[1].position_enu - p1) < 1.0
    log = (tmp_path / "logs" / "sim_bridge.log").read_text()
    assert "PX4 autopilot emulated" in log and "lockstep is ignored" in log


def test_skyservo_sim_joins_a_given_router_and_stops_on_ctrl_c(tmp_path):
    """`skyservo sim --router` runs the sim in its own process on an existing router (here a bare one)."""
    import os
    import signal
    import subprocess
    import sys

    from common.messages import Image
    cfg = stack_config("realtime")
    port = free_port()
    peer = Peer(port)
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=()) as router:
        env = {k: v for k, v in os.environ.items() if not k.startswith("SKYSERVO")}
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "sim", "--scene", str(SCENES / "empty.yaml"),
                                 "--mavlink", f"udpout:127.0.0.1:{port}", "--router", router.endpoint, "--out",
                                 str(tmp_path / "sim"), "--vehicle-id", cfg["vehicle"]],
                                cwd=Path(__file__).resolve().parents[2], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        try:
            images = Tap(router.session, cfg["vehicle"], "image", Image)
            assert peer.heartbeat(timeout_s=30.0).autopilot == M.MAV_AUTOPILOT_PX4
            assert images.wait(lambda m: True, 20.0) is not None, "no camera frames on the given router"
        finally:
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert f"sim on Zenoh router {router.endpoint}" in out


def test_without_mavlink_the_sim_still_owns_gps_and_attitude_on_zenoh(tmp_path):
    from common.messages import Attitude, GpsFix
    cfg = stack_config("realtime")
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("sim_bridge",),
               extra_args={"sim_bridge": ["--autostart"]}) as stack:
        gps = Tap(stack.session, cfg["vehicle"], "gps", GpsFix)
        att = Tap(stack.session, cfg["vehicle"], "attitude", Attitude)
        fix = gps.wait(lambda m: True, 20.0)
        assert fix is not None and fix[1].alt_amsl == pytest.approx(418.0)
        assert att.wait(lambda m: True, 5.0) is not None
    assert "PX4 autopilot" not in (tmp_path / "logs" / "sim_bridge.log").read_text()

"""vehicle_io's MAVLink backend as a real process behind a real router, against a pymavlink
autopilot on loopback UDP scripted to PX4's and ArduPilot's documented behaviour."""
import math
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.mavlink import TYPE_MASK_VELOCITY_YAW_RATE, mavlink
from common.messages import Attitude, GpsFix, Header, VehicleState, VehicleStatus, VelocityCommand, encode
from deploy.stack.launcher import Stack, free_port, request_vehicle
from services.vehicle_io.limits import Fence
from tests.helpers import Tap, stack_config
from tests.mavlink_peer import ScriptedAutopilot

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "empty.yaml"


class Rig:
    """vehicle_io (backend mavlink) + a scripted autopilot + the test's Zenoh taps."""

    def __init__(self, tmp_path, kind="px4", fc_key: bytes | None = None, **mav):
        port = free_port()
        self.cfg = cfg = stack_config("realtime")
        cfg["vehicle_io"]["backend"] = "mavlink"
        cfg["vehicle_io"]["mavlink"].update(url=f"udpin:127.0.0.1:{port}", autopilot=kind, ack_timeout_s=0.4,
                                            **mav)
        self.stack = Stack(cfg, SCENE, tmp_path, services=("vehicle_io",)).start()
        self.fc = ScriptedAutopilot(f"udpout:127.0.0.1:{port}", kind, signing_key=fc_key)
        s, v = self.stack.session, cfg["vehicle"]
        self.status = Tap(s, v, "vehicle_status", VehicleStatus)

    def put(self, topic, msg):
        self.stack.session.put(self.stack.key(topic), encode(msg), congestion_control=zenoh.CongestionControl.BLOCK)

    def command(self, vx=0.0, vy=0.0, vz=0.0, yaw_rate=0.0):
        self.put("command", VelocityCommand(header=Header(self.cfg["vehicle"], 0, time.time_ns(), "base_link"),
                                            vx=vx, vy=vy, vz=vz, yaw_rate=yaw_rate, mode="goal"))

    def engage(self, timeout_s=15.0):
        """The status that answers the request (engaged, or the error)."""
        return request_vehicle(self.stack.session, self.cfg["vehicle"], "engage", timeout_s)

    def wait_status(self, pred, timeout_s=10.0):
        hit = self.status.wait(pred, timeout_s)
        assert hit is not None, f"no status with the expected state; last: {self.status.poll()[-1:]}"
        return hit[1]

    def close(self):
        self.fc.close()
        self.stack.stop()


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def _rate(times):
    return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0


def test_heartbeat_link_up_telemetry_and_no_setpoint_before_engage(rig):
    st = rig.wait_status(lambda m: m.link == "ok")
    assert st.autopilot_mode == "HOLD" and not st.armed and not st.engaged
    gps, att, state = (Tap(rig.stack.session, rig.cfg["vehicle"], t, c)
                       for t, c in (("gps", GpsFix), ("attitude", Attitude), ("vehicle_state", VehicleState)))
    g, a, v = gps.wait(lambda m: True, 5.0), att.wait(lambda m: True, 5.0), state.wait(lambda m: True, 5.0)
    assert g and a and v
    g, a, v = g[1], a[1], v[1]
    assert (g.lat_deg, g.lon_deg, g.alt_amsl) == pytest.approx((47.397742, 8.545594, 498.0))
    assert np.allclose(g.vel_ned, [1.0, -0.5, 0.0])
    assert a.yaw_enu_rad == pytest.approx(0.0, abs=1e-6)  # NED yaw 90 deg (east) = ENU 0
    assert a.yaw_rate_frd == pytest.approx(0.25)
    assert np.allclose(v.position_enu, [0.0, 0.0, 10.0]) and np.allclose(v.velocity_enu, [-0.5, 1.0, 0.0])
    time.sleep(2.5)
    hbs = [m for m in rig.fc.of_type("HEARTBEAT")]
    assert hbs and all(m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER for m in hbs)
    assert 0.6 < _rate(rig.fc.times("HEARTBEAT")) < 1.5
    intervals = {int(m.param1): m.param2 for m in rig.fc.of_type("COMMAND_LONG")
                 if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert intervals == {33: 50000, 30: 10000, 32: 50000}  # ATTITUDE (30) at 100 Hz: it rectifies frames
    rig.command(vx=1.0)
    time.sleep(0.5)
    assert not rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED"), "commanded a vehicle nobody engaged"


def test_px4_engage_streams_first_then_offboard_then_arms_and_keeps_streaming(rig):
    rig.wait_status(lambda m: m.link == "ok")
    rig.fc.drop_acks[mavlink.MAV_CMD_DO_SET_MODE] = 1  # the first OFFBOARD request is lost on the link
    st = rig.engage()
    assert st.engaged, st.error
    assert rig.fc.mode == "OFFBOARD" and rig.fc.armed
    cmds = [(t, m) for t, m in rig.fc.received if m.get_type() == "COMMAND_LONG"
            and m.command in (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)]
    assert [m.command for _, m in cmds] == [mavlink.MAV_CMD_DO_SET_MODE] * 2 + [mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert [m.confirmation for _, m in cmds[:2]] == [0, 1]  # a retry says so
    first_sp = rig.fc.times("SET_POSITION_TARGET_LOCAL_NED")[0]
    assert first_sp < cmds[0][0] - 0.5, "OFFBOARD asked before setpoints were streaming"
    rig.command(vx=1.5, vy=-0.5, vz=0.2, yaw_rate=0.3)
    time.sleep(0.3)
    t0 = time.monotonic()
    time.sleep(2.0)  # one command, then silence from control: the stream must go on (watchdog hover)
    sps = rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t0)
    assert all(m.coordinate_frame == mavlink.MAV_FRAME_BODY_NED and m.type_mask == TYPE_MASK_VELOCITY_YAW_RATE
               for m in sps)
    assert 10.0 <= _rate(rig.fc.times("SET_POSITION_TARGET_LOCAL_NED", t0)) < 30.0
    assert all((m.vx, m.vy, m.vz, m.yaw_rate) == (0, 0, 0, 0) for m in sps[-5:]), "no hover after control went quiet"
    rig.command(vx=1.5, vy=-0.5, vz=0.2, yaw_rate=0.3)
    t1 = time.monotonic()
    time.sleep(0.15)
    sps = rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t1)  # before the watchdog's hover, it is streamed
    assert any((m.vx, m.vy, m.vz, m.yaw_rate) == pytest.approx((1.5, -0.5, 0.2, 0.3)) for m in sps)


def test_a_refused_arm_names_the_command_and_result_and_stops_the_stream(rig):
    rig.wait_status(lambda m: m.link == "ok")
    rig.fc.refuse[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] = mavlink.MAV_RESULT_DENIED
    st = rig.engage()
    assert not st.engaged
    assert "MAV_CMD_COMPONENT_ARM_DISARM" in st.error and "MAV_RESULT_DENIED" in st.error
    time.sleep(0.3)
    t0 = time.monotonic()
    time.sleep(0.5)
    assert not rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t0)


def test_unacknowledged_command_gives_up_after_the_retries(rig):
    rig.wait_status(lambda m: m.link == "ok")
    rig.fc.drop_acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] = 99
    st = rig.engage()
    assert not st.engaged and "no COMMAND_ACK after 3 tries" in st.error
    arms = [m for m in rig.fc.of_type("COMMAND_LONG") if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert [m.confirmation for m in arms] == [0, 1, 2]


def test_link_loss_stops_commanding_and_the_return_does_not_reengage(rig):
    rig.wait_status(lambda m: m.link == "ok")
    assert rig.engage().engaged
    rig.fc.heartbeat = False
    t_lost = time.monotonic()
    st = rig.wait_status(lambda m: m.link == "lost", 6.0)
    assert st.failsafe and not st.engaged
    assert 1.5 < time.monotonic() - t_lost < 4.5
    time.sleep(0.3)
    t0 = time.monotonic()
    time.sleep(0.5)
    assert not rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t0), "still commanding a vehicle it cannot hear"
    n_cmds = len(rig.fc.of_type("COMMAND_LONG"))
    rig.fc.heartbeat = True
    rig.wait_status(lambda m: m.link == "ok" and not m.engaged)
    rig.command(vx=1.0)
    time.sleep(1.5)
    new = [m.command for m in rig.fc.of_type("COMMAND_LONG")[n_cmds:]]
    assert mavlink.MAV_CMD_DO_SET_MODE not in new and mavlink.MAV_CMD_COMPONENT_ARM_DISARM not in new
    assert not rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t0)
    assert rig.engage().engaged  # an explicit engage works again


def test_pilot_leaving_offboard_ends_commanding_for_good(rig):
    rig.wait_status(lambda m: m.link == "ok")
    assert rig.engage().engaged
    rig.fc.set_mode("POSCTL")
    st = rig.wait_status(lambda m: not m.engaged and m.autopilot_mode == "POSCTL", 5.0)
    assert st.counters.get("pilot_took_over") == 1
    time.sleep(0.3)
    t0 = time.monotonic()
    rig.command(vx=2.0)
    time.sleep(1.0)
    assert not rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t0)
    assert rig.fc.mode == "POSCTL"


def test_ardupilot_guided_arm_takeoff_then_setpoints(tmp_path):
    r = Rig(tmp_path, kind="ardupilot", takeoff_alt_m=12.0)
    try:
        r.fc.alt_m = 0.0  # on the ground
        r.wait_status(lambda m: m.link == "ok")
        st = r.engage(30.0)
        assert st.engaged, st.error
        cmds = [m for m in r.fc.of_type("COMMAND_LONG")
                if m.command not in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE)]
        assert [m.command for m in cmds] == [mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                             mavlink.MAV_CMD_NAV_TAKEOFF]
        assert cmds[0].param2 == 4 and cmds[2].param7 == 12.0  # GUIDED; altitude above home
        t_takeoff = next(t for t, m in r.fc.received if m.get_type() == "COMMAND_LONG"
                         and m.command == mavlink.MAV_CMD_NAV_TAKEOFF)
        sps = r.fc.times("SET_POSITION_TARGET_LOCAL_NED")
        assert sps and sps[0] > t_takeoff + 2.0, "setpoints during the climb would cut ArduPilot's take-off short"
        assert r.fc.alt_m >= 0.9 * 12.0 and r.fc.mode == "GUIDED" and r.fc.armed
    finally:
        r.close()


def test_fence_holds_the_floor_and_the_radius():
    f = Fence(min_alt_m=2.0, radius_m=100.0, horizon_s=1.0)
    down = VelocityCommand(vz=1.5)
    out, cuts = f.apply(down, [0.0, 0.0, 2.5], 0.0)
    assert cuts == ["min_alt"] and out.vz == pytest.approx(0.5)
    out, cuts = f.apply(down, [0.0, 0.0, 1.0], 0.0)
    assert out.vz == pytest.approx(-1.0)  # below the floor: climb back
    assert f.apply(down, [0.0, 0.0, 20.0], 0.0) == (down, [])
    # at 99.5 m east, heading north, flying forward-right (right = east = outward)
    out, cuts = f.apply(VelocityCommand(vx=2.0, vy=2.0), [99.5, 0.0, 20.0], math.pi / 2)
    assert cuts == ["geofence"] and out.vx == pytest.approx(2.0) and out.vy == pytest.approx(0.5)
    inward = VelocityCommand(vx=2.0, vy=-2.0)
    assert f.apply(inward, [99.5, 0.0, 20.0], math.pi / 2) == (inward, [])


def test_engaged_setpoints_are_fenced_and_counted(rig):
    rig.wait_status(lambda m: m.link == "ok")
    assert rig.engage().engaged  # home = where it engaged: the scripted FC reports no HOME_POSITION
    rig.fc.alt_m = 2.5  # 0.5 m above the 2 m floor (relative altitude = above home)
    time.sleep(0.3)
    t0 = time.monotonic()
    rig.command(vz=1.0)  # descend at 1 m/s: 0.5 m/s is all the floor allows over the 1 s horizon
    rig.wait_status(lambda m: m.counters.get("fenced.min_alt", 0) >= 1, 5.0)
    time.sleep(0.15)
    # the command, then (0.3 s later) the watchdog's hover: the fenced one is among them, nothing faster
    vz = [m.vz for m in rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t0)]
    assert any(v == pytest.approx(0.5) for v in vz) and max(vz) <= 0.5 + 1e-5, vz
    rig.fc.alt_m = 20.0
    rig.fc.position_ned[1] = rig.cfg["vehicle_io"]["geofence_m"] - 0.5  # 0.5 m inside, east; facing east
    time.sleep(0.3)
    t1 = time.monotonic()
    rig.command(vx=2.0)
    rig.wait_status(lambda m: m.counters.get("fenced.geofence", 0) >= 1, 5.0)
    time.sleep(0.15)
    sps = rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t1)
    assert any((m.vx, m.vy) == pytest.approx((0.5, 0.0), abs=1e-5) for m in sps)
    assert max(m.vx for m in sps) <= 0.5 + 1e-5


def test_a_bad_link_or_autopilot_setting_stops_vehicle_io_with_a_message(tmp_path):
    import subprocess
    import sys
    ep = f"tcp/127.0.0.1:{free_port()}"
    root = Path(__file__).resolve().parents[2]
    router = subprocess.Popen([sys.executable, "-m", "deploy.stack.router", "--listen", ep], cwd=root,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.5)
        for timing, setting, says in (("realtime", "vehicle_io.mavlink.url=/dev/ttyNOPE0:921600", "/dev/ttyNOPE0"),
                                      ("realtime", "vehicle_io.mavlink.url=udpfoo:1.2.3.4:5", "udpfoo:1.2.3.4:5"),
                                      ("realtime", "vehicle_io.mavlink.autopilot=inav", "one of 'ardupilot', 'px4'"),
                                      ("lockstep", "vehicle_io.watchdog_s=0.3", "needs --timing realtime")):
            run = subprocess.run([sys.executable, "-m", "services.vehicle_io", "--router", ep, "--timing", timing,
                                  "--set", "vehicle_io.backend=mavlink", "--set", setting],
                                 cwd=root, capture_output=True, text=True, timeout=60)
            assert run.returncode != 0 and says in run.stderr and "Traceback" not in run.stderr, run.stderr
    finally:
        router.terminate()
        router.wait(10)


def test_operator_engage_and_release_from_the_command_line(rig, capsys):
    from deploy.cli.skyservo import main
    rig.wait_status(lambda m: m.link == "ok")
    common = ["--router", rig.stack.endpoint, "--vehicle-id", rig.cfg["vehicle"], "--timeout", "20"]
    assert main(["engage", *common]) == 0
    assert "engage: OFFBOARD, armed, link ok" in capsys.readouterr().out
    assert rig.fc.mode == "OFFBOARD" and rig.fc.armed
    assert main(["release", *common]) == 0
    assert rig.fc.mode == "HOLD"
    time.sleep(0.3)
    t0 = time.monotonic()
    time.sleep(0.5)
    assert not rig.fc.of_type("SET_POSITION_TARGET_LOCAL_NED", t0)
    rig.fc.refuse[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] = mavlink.MAV_RESULT_DENIED
    assert main(["engage", *common]) == 1
    assert "MAV_RESULT_DENIED" in capsys.readouterr().err


def test_mavlink2_signing_flies_only_with_the_autopilots_key(tmp_path):
    """vehicle_io with secrets init's mavlink.key against an autopilot holding the same key: linked,
    engaged, every message it got signed. Without the key vehicle_io hears the autopilot but is not
    obeyed; with another key it does not even believe the autopilot is there."""
    from common.mavlink import read_signing_key
    from deploy.security.secrets import init
    init(tmp_path / "s")
    key_file = str(tmp_path / "s" / "mavlink.key")
    key = read_signing_key(key_file)
    r = Rig(tmp_path / "same", fc_key=key, signing_key_file=key_file)
    try:
        r.wait_status(lambda m: m.link == "ok")
        st = r.engage()
        assert st.engaged, st.error
        assert r.fc.received and all(m._signed for _, m in r.fc.received)
    finally:
        r.close()
    r = Rig(tmp_path / "unsigned", fc_key=key, ack_retries=1)
    try:
        r.wait_status(lambda m: m.link == "ok")  # a signed heartbeat reads fine without a key
        st = r.engage()
        assert not st.engaged and "no COMMAND_ACK" in st.error
        assert not r.fc.of_type("COMMAND_LONG"), "the autopilot took an unsigned command"
    finally:
        r.close()
    r = Rig(tmp_path / "other", fc_key=bytes(32), signing_key_file=key_file)
    try:
        st = r.wait_status(lambda m: m.counters.get("rejected.mavlink", 0) >= 3, 10.0)
        assert st.link != "ok" and not r.status.wait(lambda m: m.link == "ok", 1.0)
    finally:
        r.close()

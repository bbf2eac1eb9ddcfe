"""Interoperability: MAVSDK (PyPI `mavsdk` 4.x, the C++ library libcmavsdk through ctypes) flies
`skyservo sim` as it would fly PX4: connect, read the position, arm, start offboard, send a
forward body velocity, see the vehicle go forward by about speed x time, stop offboard (HOLD)."""
import math
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python 4.x is in the test extra: pip install -e .[test]")

from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

from deploy.stack.launcher import free_port  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "scenes" / "empty.yaml"  # origin 47.3769 / 8.5417 / 408 m, start (0, 0, 10) heading east
MAVSDK_LOG: list[str] = []


def _keep_log(level, message, file, line) -> bool:
    MAVSDK_LOG.append(f"{level.name} {message}")
    return True  # not on stdout


def _wait(what: str, pred, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"{what}: not within {timeout_s:.0f} s; MAVSDK log tail: {MAVSDK_LOG[-15:]}")


@pytest.fixture
def sim_process(tmp_path):
    """`skyservo sim` with its own router, sending MAVLink to the port MAVSDK listens on."""
    port = free_port()
    log_subscribe(_keep_log)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(f"udpin://0.0.0.0:{port}")  # listening before the sim sends
    env = {k: v for k, v in os.environ.items() if not k.startswith("SKYSERVO")}
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "sim", "--scene", str(SCENE), "--mavlink",
                             f"udpout:127.0.0.1:{port}", "--out", str(tmp_path), "--vehicle-id",
                             "t" + uuid.uuid4().hex[:8]], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        _wait("skyservo sim says where it listens", lambda: any("sim up on" in ln for ln in lines), 60.0)
        assert any(f"udpout:127.0.0.1:{port}" in ln for ln in lines), lines
        yield sdk, proc
    finally:
        sdk.destroy()
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_mavsdk_flies_the_sim_forward_in_offboard(sim_process):
    sdk, proc = sim_process
    system = sdk.first_autopilot(30.0)
    assert system is not None, f"MAVSDK found no autopilot; log tail {MAVSDK_LOG[-15:]}"
    assert system.autopilot_type().name == "PX4"
    telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)

    pos = _wait("a global position", lambda: (p := telemetry.position()) and math.isfinite(p.latitude_deg) and p,
                10.0)
    assert pos.latitude_deg == pytest.approx(47.3769, abs=1e-6) and pos.longitude_deg == pytest.approx(8.5417, abs=1e-6)
    # home on the ground
    assert pos.absolute_altitude_m == pytest.approx(418.0, abs=0.1) and abs(pos.relative_altitude_m - 10.0) < 0.1
    assert _wait("flight mode HOLD", lambda: telemetry.flight_mode() == FlightMode.HOLD, 5.0)
    assert telemetry.in_air() and not telemetry.armed()

    action.arm()
    assert _wait("armed", telemetry.armed, 5.0)
    offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))  # PX4: a setpoint before the switch
    offboard.start()
    assert _wait("flight mode OFFBOARD", lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 5.0)
    time.sleep(0.5)
    p0 = telemetry.position_velocity_ned().position
    speed, seconds = 2.0, 2.0
    offboard.set_velocity_body(VelocityBodyYawspeed(speed, 0.0, 0.0, 0.0))
    time.sleep(seconds)
    p1 = telemetry.position_velocity_ned().position
    offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    east, north, down = p1.east_m - p0.east_m, p1.north_m - p0.north_m, p1.down_m - p0.down_m
    # heading east (scene yaw 0): forward = east; speed x time less the vehicle's ~0.3 s lag
    assert 0.7 * speed * seconds < east < 1.15 * speed * seconds, (east, north, down)
    assert abs(north) < 0.4 and abs(down) < 0.3, (east, north, down)
    g = telemetry.position()
    assert g.longitude_deg > 8.5417 and abs(g.relative_altitude_m - 10.0) < 0.3  # east of the origin, same height

    offboard.stop()  # MAVSDK: back to HOLD
    assert _wait("flight mode HOLD after offboard stop", lambda: telemetry.flight_mode() == FlightMode.HOLD, 5.0)
    v = _wait("the vehicle at rest in HOLD", lambda: (v := telemetry.velocity_ned()) and
              math.hypot(v.north_m_s, v.east_m_s) < 0.1 and v, 5.0)
    assert v is not None
    assert proc.poll() is None, "skyservo sim died"

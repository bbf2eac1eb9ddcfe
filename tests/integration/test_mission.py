"""`skyservo mission` flies a stack it did not start (as in the compose stack), `skyservo health`
reports as an exit code whether the service itself answers (not only its liveliness token)."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from common.bus import wait_for_tokens
from deploy.stack.launcher import Stack
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]
HEAD_ON = ROOT / "scenes" / "head_on.yaml"


def skyservo(*argv, timeout=60):
    return subprocess.run([sys.executable, "-m", "deploy.cli", *argv], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_mission_flies_a_running_stack_to_the_goal(tmp_path):
    """The Stack runs router and services but never begins the flight: the mission, a process of its
    own on the same router, publishes the goal, starts the episode and judges the files."""
    cfg = stack_config("lockstep", vehicle_model="kinematic")  # the mission process, not the airframe
    with Stack(cfg, HEAD_ON, tmp_path, restart=None) as stack:
        where = ["--router", stack.endpoint, "--vehicle-id", cfg["vehicle"]]
        t0 = time.monotonic()
        for service in ("router", "sim_bridge", "perception", "control", "vehicle_io"):
            r = skyservo("health", service, *where)
            assert r.returncode == 0, (service, r.stdout, r.stderr)
        assert time.monotonic() - t0 < 5 * 4.0
        r = skyservo("health", "camera", *where)  # not running: no answer
        assert r.returncode == 1 and "no answer" in r.stderr
        r = skyservo("health", "control", "--router", stack.endpoint, "--vehicle-id", "nobody")
        assert r.returncode == 1
        mission = skyservo("mission", "--scene", str(HEAD_ON), "--out", str(tmp_path), "--timeout", "240", *where,
                           timeout=300)
        assert mission.returncode == 0, (mission.stdout, mission.stderr)
        r = skyservo("health", "perception", *where)  # after the flight: still answering
        assert r.returncode == 0 and "answering" in r.stdout, (r.stdout, r.stderr)
        # a hung process keeps its liveliness token until the router's lease runs out (10 s): the
        # healthcheck asks the process itself, so it is unhealthy at once
        os.kill(stack.procs["perception"].pid, signal.SIGSTOP)
        try:
            r = skyservo("health", "perception", *where)
            assert r.returncode == 1 and "no answer" in r.stderr, (r.stdout, r.stderr)
            assert not wait_for_tokens(stack.session, cfg["vehicle"], ["perception"], 1.0)  # its token: still up
        finally:
            os.kill(stack.procs["perception"].pid, signal.SIGCONT)
        stack.kill("control")
        t0 = time.monotonic()
        r = skyservo("health", "control", *where)
        assert r.returncode == 1 and time.monotonic() - t0 < 4.0, (r.stdout, r.stderr)
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["success"] and not result["collided"] and result["scene"] == "head_on"
    assert result["missed_setpoints"] == 0 and result["min_dist_m"] > 1.0
    assert set(result["services"]) == {"sim_bridge", "perception", "control", "vehicle_io"}
    assert (tmp_path / "trajectory.csv").read_text().startswith("t,x,y,z,yaw,roll,pitch,airspeed\n")
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000
    assert (tmp_path / "scene.yaml").exists()
    assert "head_on" in mission.stdout and "mission: success" in mission.stdout


def test_health_and_mission_without_a_router(tmp_path):
    t0 = time.monotonic()
    r = skyservo("health", "control", "--router", "tcp/127.0.0.1:9")
    assert r.returncode == 1 and "no Zenoh router at tcp/127.0.0.1:9" in r.stderr and time.monotonic() - t0 < 4.0
    r = skyservo("mission", "--scene", str(HEAD_ON), "--out", str(tmp_path), "--router", "tcp/127.0.0.1:9")
    assert r.returncode == 1 and r.stderr.startswith("skyservo mission: no Zenoh router"), r.stderr
    r = skyservo("mission", "--scene", str(tmp_path / "missing.yaml"), "--out", str(tmp_path))
    assert r.returncode == 2, r.stderr

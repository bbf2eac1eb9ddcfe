"""All services as separate processes through a real router on a free loopback port."""
import time
from pathlib import Path

import pytest
import zenoh

from common.messages import Odometry, VehicleStatus, VelocityCommand, encode
from deploy.launcher import Stack
from sim_bridge.scene import load_scene
from tests.conftest import Tap, speed, stack_config

SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.mark.parametrize("name", ["empty", "head_on"])
def test_lockstep_flight_reaches_goal(name, tmp_path):
    scene_path = SCENES / f"{name}.yaml"
    with Stack(stack_config("lockstep"), scene_path, tmp_path) as stack:
        result = stack.fly(load_scene(scene_path), on_done_timeout_s=240)
        stats = stack.stats()
    assert result["success"] and not result["collided"], result
    assert set(stats) == {"sim_bridge", "perception", "control", "vehicle_io"}
    frames = result["steps"] // 2  # two physics steps per frame
    assert abs(stats["control"]["counters"]["received.mask"] - frames) <= 1
    assert stats["control"]["timings"]["policy"]["n"] == stats["control"]["counters"]["received.mask"]
    assert result["missed_setpoints"] == 0
    if name == "head_on":
        assert result["min_dist_m"] > 1.0
    assert (tmp_path / "trajectory.csv").read_text().startswith("t,x,y,z,yaw\n")


def test_lockstep_replay_is_identical(tmp_path):
    """Lockstep + seed: the same scene gives the same trajectory, however busy the machine is."""
    scene_path = SCENES / "head_on.yaml"
    for run in ("a", "b"):
        with Stack(stack_config("lockstep"), scene_path, tmp_path / run) as stack:
            stack.fly(load_scene(scene_path), on_done_timeout_s=240)
    a, b = ((tmp_path / r / "trajectory.csv").read_text() for r in ("a", "b"))
    assert len(a.splitlines()) > 100 and a == b


def _flying(stack, odo: Tap, min_speed=1.0, timeout_s=30.0):
    hit = odo.wait(lambda m: speed(m) > min_speed, timeout_s)
    assert hit is not None, "vehicle never got going"


def test_realtime_dead_control_makes_vehicle_io_hover(tmp_path):
    scene_path = SCENES / "head_on.yaml"
    cfg = stack_config("realtime")
    with Stack(cfg, scene_path, tmp_path) as stack:
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)
        setpoints = Tap(stack.session, cfg["vehicle"], "setpoint", VelocityCommand)
        status = Tap(stack.session, cfg["vehicle"], "vehicle_status", VehicleStatus)
        stack.begin(load_scene(scene_path))
        _flying(stack, odo)
        # bad input on the command topic is counted, logged and survived
        cmd_key = stack.key("command")
        for payload in (b"\x00garbage", b"", encode(VehicleStatus(mode="x")), b"\x91" * 100):
            stack.session.put(cmd_key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        st = status.wait(lambda m: m.counters.get("rejected.command", 0) >= 4, 3.0)
        assert st is not None, "vehicle_io did not count the malformed commands"
        assert stack.procs["vehicle_io"].poll() is None
        assert setpoints.wait(lambda m: not m.failsafe and m.mode in ("goal", "avoid"), 2.0) is not None
        t_kill = time.monotonic()
        stack.kill("control")
        hover = setpoints.wait(lambda m: m.failsafe and (m.vx, m.vy, m.vz, m.yaw_rate) == (0, 0, 0, 0), 5.0)
        assert hover is not None, "no failsafe hover after control died"
        latency = hover[0] - t_kill
        print(f"\ncontrol killed -> vehicle_io hover after {latency * 1e3:.0f} ms")
        assert latency < 1.0
        assert odo.wait(lambda m: speed(m) < 0.1, 5.0) is not None, "vehicle did not come to a hover"


def test_realtime_dead_perception_makes_control_hover(tmp_path):
    scene_path = SCENES / "head_on.yaml"
    cfg = stack_config("realtime")
    with Stack(cfg, scene_path, tmp_path) as stack:
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)
        commands = Tap(stack.session, cfg["vehicle"], "command", VelocityCommand)
        stack.begin(load_scene(scene_path))
        _flying(stack, odo)
        t_kill = time.monotonic()
        stack.kill("perception")
        hover = commands.wait(lambda m: m.failsafe and m.mode == "failsafe", 5.0)
        assert hover is not None, "control kept flying without a mask"
        latency = hover[0] - t_kill
        print(f"\nperception killed -> control failsafe hover after {latency * 1e3:.0f} ms")
        assert latency < 1.0
        assert odo.wait(lambda m: speed(m) < 0.1, 5.0) is not None


def test_lockstep_dead_control_makes_sim_hover(tmp_path):
    scene_path = SCENES / "head_on.yaml"
    cfg = stack_config("lockstep")
    cfg["sim"]["lockstep_timeout_s"] = 0.5
    with Stack(cfg, scene_path, tmp_path) as stack:
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)
        stack.begin(load_scene(scene_path))
        _flying(stack, odo)
        stack.kill("control")
        # the sim keeps stepping (frames keep coming) but the vehicle stops and stays put
        still = odo.wait(lambda m: speed(m) < 0.05, 20.0)
        assert still is not None, "vehicle flew on without control"
        seq0, pos0 = still[1].header.seq, still[1].position_enu.copy()
        later = odo.wait(lambda m: m.header.seq >= seq0 + 10, 20.0)
        assert later is not None, "sim stopped stepping"
        assert ((later[1].position_enu - pos0) ** 2).sum() ** 0.5 < 0.05

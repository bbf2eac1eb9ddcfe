"""All services as separate processes through a real router on a free loopback port."""
import json
import textwrap
import time
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from common.messages import (
    MAX_PAYLOAD_BYTES,
    CameraInfo,
    Header,
    Image,
    Mask,
    Odometry,
    VehicleStatus,
    VelocityCommand,
    encode,
)
from deploy.stack.launcher import Stack
from sim_bridge.scene import load_scene
from tests.helpers import Tap, speed, stack_config

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def test_lockstep_replay_is_identical_after_a_reset(tmp_path):
    """A lockstep flight of head_on reaches the goal, every frame answered; lockstep + seed: the same
    scene gives the same trajectory, however busy the machine is, and a stack reset to it in running
    processes (after another scene and method) flies it like a fresh one."""
    head_on, empty = SCENES / "head_on.yaml", SCENES / "empty.yaml"
    # the reset, not the airframe: a reset builds the vehicle, wind and sensors anew (sim_bridge/node.py
    # _load), and the airframe's bit-exact lockstep has the recording replay test (test_recording.py);
    # on it head_on's oracle flights take 126 s of `make test`'s 20 minutes
    cfg = stack_config("lockstep", vehicle_model="kinematic")
    # a missed setpoint hovers one frame and the replay diverges; a loaded CI machine can stall the
    # cold first frame past the 2 s default, and the dead-peer timeout has its own test
    cfg["sim"]["lockstep_timeout_s"] = 30.0
    with Stack(cfg, head_on, tmp_path) as stack:  # the first episode writes into the sim's --out itself
        first = stack.fly(load_scene(head_on), on_done_timeout_s=240)
        one = stack.stats()
        stack.reset(empty, "b", policy={"method": "radial_flow_balance"})  # runs: folders under it
        r_empty = stack.fly(load_scene(empty), on_done_timeout_s=240)
        stack.reset(head_on, "c", policy={"method": "fsvs"})
        stack.fly(load_scene(head_on), on_done_timeout_s=240)
        stats = stack.stats()
    assert first["success"] and not first["collided"] and first["min_dist_m"] > 1.0, first
    assert set(one) == {"sim_bridge", "perception", "control", "vehicle_io"}
    frames = first["steps"] // 2  # two physics steps per frame
    assert abs(one["control"]["counters"]["received.mask"] - frames) <= 1
    answered = sum(t["n"] for k, t in one["control"]["timings"].items() if k.startswith("policy."))
    assert answered == one["control"]["counters"]["received.mask"]
    assert (tmp_path / "trajectory.csv").read_text().startswith("t,x,y,z,yaw,roll,pitch,airspeed\n")
    assert r_empty["success"] and r_empty["scene"] == "empty"
    assert all(stats[s]["counters"]["resets"] == 2 for s in stats)
    assert stats["control"]["counters"].get("mode.idle", 0) == 0  # every episode began with its goal known
    runs = {"a": tmp_path, "b": tmp_path / "b", "c": tmp_path / "c"}
    misses = {r: json.loads((d / "result.json").read_text())["missed_setpoints"] for r, d in runs.items()}
    assert misses == {"a": 0, "b": 0, "c": 0}
    a, c = ((runs[r] / "trajectory.csv").read_text().splitlines() for r in ("a", "c"))
    assert len(a) > 100
    # compared line by line: a failing `a == c` on two long strings sends pytest into a minutes-long diff
    first = next((i for i, (la, lc) in enumerate(zip(a, c, strict=False)) if la != lc), None)
    assert first is None and len(a) == len(c), (
        f"replay differs from line {first} of {len(a)}/{len(c)}: {a[first] if first is not None else ''!r} vs "
        f"{c[first] if first is not None else ''!r}")


def test_lockstep_control_waits_for_a_first_frame_whose_gps_is_late(tmp_path):
    """Frame 0's clock tick can reach control before its GPS. That is not a stale GPS: calling it one
    hovered frame 0 on a loaded CI machine and broke the replay. Inputs that stay away past
    stale_s (here: none ever comes) still give the failsafe hover."""
    cfg = stack_config("lockstep")
    with Stack(cfg, SCENES / "head_on.yaml", tmp_path, services=("control",)) as stack:
        commands = Tap(stack.session, cfg["vehicle"], "command", VelocityCommand)

        def tick(seq: int, t_s: float) -> None:
            stack.session.put(stack.key("clock"), encode(Header(cfg["vehicle"], seq, int(t_s * 1e9), "sim")),
                              congestion_control=zenoh.CongestionControl.BLOCK)

        tick(0, 0.0)
        assert commands.wait(lambda m: True, 2.0) is None, "control answered frame 0 before its GPS came"
        stale_s = cfg["timing"]["stale_s"]
        tick(5, 0.5 + stale_s)
        hover = commands.wait(lambda m: True, 10.0)
        assert hover is not None, "no inputs for longer than stale_s, and no failsafe"
        assert hover[1].failsafe and hover[1].answers_seq == 5 and hover[1].vx == 0.0
        assert stack.stats()["control"]["counters"].get("rejected.stale_input", 0) == 1


def _flying(odo: Tap, min_speed=1.0, timeout_s=30.0):
    hit = odo.wait(lambda m: speed(m) > min_speed, timeout_s)
    assert hit is not None, "vehicle never got going"


def _send_bad_input(stack):
    """Malformed, oversized, NaN, wrong-size and out-of-range payloads on the pipeline's topics."""
    put = lambda topic, payload: stack.session.put(stack.key(topic), payload,  # noqa: E731
                                                   congestion_control=zenoh.CongestionControl.BLOCK)
    nan_cmd = msgpack.unpackb(encode(VelocityCommand(vx=1.0, mode="goal")), raw=False)
    nan_cmd["vx"] = float("nan")
    for payload in (b"\x00garbage", b"", encode(VehicleStatus(mode="x")), b"\x91" * 100,
                    msgpack.packb(nan_cmd, use_bin_type=True)):
        put("command", payload)
    put("command", encode(VelocityCommand(vx=3.0, mode="goal", answers_seq=2**60)))
    # Real time keeps only the newest image and camera info: on a loaded machine the sim's next
    # frame can replace a bad one before the service reads it (counted as dropped). Resend until
    # it is rejected.
    bad_image = encode(Image(header=Header(seq=10**6), data=np.zeros((4, 4, 3), np.uint8)))
    bad_info = encode(CameraInfo(width=10**6, height=10**6, fx=1.0, fy=1.0, cx=0.0, cy=0.0))
    too_big = b"\x00" * (MAX_PAYLOAD_BYTES + 1)
    for topic, payload, service, counter in (("image", bad_image, "perception", "rejected.image_size"),
                                             ("image", too_big, "perception", "rejected.image"),
                                             ("camera_info", bad_info, "control", "rejected.camera_info")):
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            put(topic, payload)
            time.sleep(0.3)
            if stack.stats().get(service, {}).get("counters", {}).get(counter, 0) >= 1:
                break


def _kill_and_expect_hover(stack, victim: str, tap: Tap, odo: Tap, who: str, is_hover) -> None:
    """Kill one service mid-flight: within 1 s (generous) `who` must command a hover, and the vehicle stop."""
    t_kill = time.monotonic()
    stack.kill(victim)
    hover = tap.wait(is_hover, 5.0)
    assert hover is not None, f"no failsafe hover from {who} after {victim} died"
    latency = hover[0] - t_kill
    print(f"\n{victim} killed -> {who} failsafe hover after {latency * 1e3:.0f} ms")
    assert latency < 1.0
    assert odo.wait(lambda m: speed(m) < 0.1, 5.0) is not None, "vehicle did not come to a hover"


def test_realtime_dead_control_makes_vehicle_io_hover(tmp_path):
    scene_path = SCENES / "head_on.yaml"
    cfg = stack_config("realtime")
    with Stack(cfg, scene_path, tmp_path, restart=None) as stack:  # the hover alone: no supervisor
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)
        setpoints = Tap(stack.session, cfg["vehicle"], "setpoint", VelocityCommand)
        status = Tap(stack.session, cfg["vehicle"], "vehicle_status", VehicleStatus)
        stack.begin(load_scene(scene_path))
        _flying(odo)
        _send_bad_input(stack)
        st = status.wait(lambda m: m.counters.get("rejected.command", 0) >= 5, 10.0)
        assert st is not None, "vehicle_io did not count the malformed commands"
        stats = stack.stats()
        assert stats["perception"]["counters"].get("rejected.image_size", 0) >= 1
        assert stats["perception"]["counters"].get("rejected.image", 0) >= 1  # the oversized one
        assert stats["control"]["counters"].get("rejected.camera_info", 0) >= 1
        assert stats["vehicle_io"]["counters"].get("rejected.future_command", 0) >= 1
        assert all(p.poll() is None for p in stack.procs.values()), "a service died on bad input"
        assert setpoints.wait(lambda m: not m.failsafe and m.mode in ("goal", "avoid"), 10.0) is not None
        _kill_and_expect_hover(stack, "control", setpoints, odo, "vehicle_io",
                               lambda m: m.failsafe and (m.vx, m.vy, m.vz, m.yaw_rate) == (0, 0, 0, 0))


def test_realtime_dead_perception_makes_control_hover(tmp_path):
    scene_path = SCENES / "head_on.yaml"
    cfg = stack_config("realtime")
    with Stack(cfg, scene_path, tmp_path, restart=None) as stack:  # the hover alone: no supervisor
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)
        commands = Tap(stack.session, cfg["vehicle"], "command", VelocityCommand)
        masks = Tap(stack.session, cfg["vehicle"], "mask", Mask)
        stack.begin(load_scene(scene_path))
        _flying(odo)
        _kill_and_expect_hover(stack, "perception", commands, odo, "control",
                               lambda m: m.failsafe and m.mode == "failsafe")
        masks.poll()
        n_masks = len(masks.items)
        time.sleep(0.5)
        assert len(masks.poll()) == n_masks, "masks still arriving: the failsafe was not for the dead perception"


def test_lockstep_dead_control_makes_sim_hover(tmp_path):
    scene_path = SCENES / "head_on.yaml"
    cfg = stack_config("lockstep")
    cfg["sim"]["lockstep_timeout_s"] = 0.5
    with Stack(cfg, scene_path, tmp_path, restart=None) as stack:  # the hover alone: no supervisor
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)
        stack.begin(load_scene(scene_path))
        _flying(odo)
        stack.kill("control")
        # the sim keeps stepping (frames keep coming) but the vehicle stops and stays put
        still = odo.wait(lambda m: speed(m) < 0.05, 20.0)
        assert still is not None, "vehicle flew on without control"
        # the airframe brakes through a small overshoot of its velocity loop: held 2 s on, it is still
        settled = odo.wait(lambda m: m.header.seq >= still[1].header.seq + 20, 20.0)
        assert settled is not None, "sim stopped stepping"
        seq0, pos0 = settled[1].header.seq, settled[1].position_enu.copy()
        later = odo.wait(lambda m: m.header.seq >= seq0 + 10, 20.0)
        assert later is not None, "sim stopped stepping"
        assert ((later[1].position_enu - pos0) ** 2).sum() ** 0.5 < 0.05
        # without vehicle_io's failsafe answers too, the sim's own timeout hovers: counted misses, no replay
        stack.kill("vehicle_io")
        misses0 = stack.stats()["sim_bridge"]["counters"].get("missed_setpoints", 0)
        last = odo.wait(lambda m: m.header.seq >= later[1].header.seq + 6, 20.0)
        assert last is not None, "sim stopped stepping without setpoints"
        assert stack.stats()["sim_bridge"]["counters"].get("missed_setpoints", 0) >= misses0 + 5
        assert ((last[1].position_enu - pos0) ** 2).sum() ** 0.5 < 0.05


def test_children_stop_when_the_launcher_is_killed(tmp_path):
    """A launcher that dies by SIGKILL cannot stop its children: they notice and stop themselves."""
    import os
    import signal
    import subprocess
    import sys

    from deploy.stack.launcher import free_port
    ep = f"tcp/127.0.0.1:{free_port()}"
    launcher = textwrap.dedent(f"""
        import os, subprocess, sys, time
        env = dict(os.environ, SKYSERVO_ROUTER="{ep}", SKYSERVO_VEHICLE="orphan")
        quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        r = subprocess.Popen([sys.executable, "-m", "deploy.stack.router", "--listen", "{ep}"], **quiet)
        time.sleep(1.5)
        v = subprocess.Popen([sys.executable, "-m", "services.vehicle_io"], env=env, **quiet)
        print(r.pid, v.pid, flush=True)
        time.sleep(120)
    """)
    parent = subprocess.Popen([sys.executable, "-c", launcher], stdout=subprocess.PIPE, text=True,
                              cwd=Path(__file__).resolve().parents[2])
    pids = [int(x) for x in parent.stdout.readline().split()]
    time.sleep(3.0)  # vehicle_io is up and spinning
    assert all(_alive(p) for p in pids)
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    left = [p for p in pids if _alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, "children outlived their launcher"


def _alive(pid: int) -> bool:
    """Running and not a zombie (an orphan's zombie is reaped by init)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except (FileNotFoundError, IndexError):
        return False

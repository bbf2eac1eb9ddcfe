"""Faults in real processes: SIGKILLed services brought back by the supervisor, a killed router,
crash loops, and garbage floods that must not push valid data out of the inboxes."""
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from common import keys
from common.messages import Header, Stats, encode
from deploy.stack.launcher import GaveUp, Stack
from deploy.stack.supervisor import RestartPolicy
from deploy.studies.faults import SetpointLog, outage
from sim_bridge.scene import load_scene
from tests.helpers import stack_config

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def _until_resumed(stack: Stack, log: SetpointLog, t_kill: float, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        log.poll()
        got = outage(log.items, t_kill)
        if got["resume_after_kill_s"] is not None:
            return got
        time.sleep(0.05)
    raise AssertionError(f"no real setpoint within {timeout_s} s of the kill; supervisor: {stack.supervision()}")


def test_realtime_flight_survives_sigkill_of_every_service_and_the_router(tmp_path):
    """head_on in real time; perception, control, vehicle_io and then the router killed with SIGKILL
    one after another. The supervisor restarts each, the restarted process recovers goal and episode
    by itself, the vehicle hovers in between and the flight still reaches the goal."""
    scene_path = SCENES / "head_on.yaml"
    # the supervision, not the airframe: the oracle on the rigid airframe needs 81 s of head_on's 120 s
    # in lockstep, and four kills' hovers took the rest (timed out in CI on 2026-12-21)
    cfg = stack_config("realtime", vehicle_model="kinematic")
    with Stack(cfg, scene_path, tmp_path) as stack:
        log = SetpointLog(stack)
        stack.begin(load_scene(scene_path))
        time.sleep(3.0)
        times = {}
        for victim in ("perception", "control", "vehicle_io", "router"):
            log.poll()
            t_kill = time.monotonic()
            stack.kill(victim)
            times[victim] = _until_resumed(stack, log, t_kill, 60.0)
            print(f"\n{victim} killed: hover after {times[victim]['hover_after_kill_s']} s, "
                  f"real setpoints again after {times[victim]['resume_after_kill_s']} s")
            assert times[victim]["hover_after_kill_s"] < 1.0
            time.sleep(1.0)
        result = stack.wait_done(300.0, observer=log.poll)
        sup = stack.supervision()
        stats = stack.stats()
    assert result["success"] and not result["collided"], result
    assert sup["restarts"] == {"router": 1, "perception": 1, "control": 1, "vehicle_io": 1}, sup
    assert sup["gave_up"] is None
    # the restarted control did not wait for a goal the launcher published once, before it existed
    assert stats["control"]["counters"].get("goal.accepted", 0) >= 1
    assert stats["control"]["counters"].get("mode.idle", 0) == 0
    assert (tmp_path / "logs" / "supervisor.log").read_text().count('"restarted"') == 4


def test_lockstep_restarted_control_resumes_answering_frames(tmp_path):
    scene_path = SCENES / "head_on.yaml"
    # the restart, not the airframe: the oracle on the rigid airframe rounds head_on's corner at the
    # edge of its 120 s (passed at 12:02 on 2026-12-21, timed out twice at 14:12-14:17)
    cfg = stack_config("lockstep", vehicle_model="kinematic")
    cfg["sim"]["lockstep_timeout_s"] = 1.0
    with Stack(cfg, scene_path, tmp_path) as stack:
        stack.begin(load_scene(scene_path))
        time.sleep(2.0)
        stack.kill("control")
        result = stack.wait_done(300.0)
        sup = stack.supervision()
        counters = stack.stats()["control"]["counters"]
    assert sup["restarts"]["control"] == 1
    assert result["success"] and not result["collided"], result
    assert counters.get("goal.accepted", 0) >= 1 and counters.get("mode.idle", 0) == 0


def test_supervisor_gives_up_on_a_crash_loop(tmp_path):
    """A service that dies at once every time is not restarted forever: the stack reports it."""
    cfg = stack_config("realtime")
    policy = RestartPolicy(max_restarts=2, window_s=60.0, backoff_s=0.1)
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("vehicle_io",), restart=policy) as stack:
        stack._argv["vehicle_io"] = stack._argv["vehicle_io"] + ["--set", "vehicle_io.backend=nosuch"]
        stack.kill("vehicle_io")
        deadline = time.monotonic() + 60.0
        while stack.supervisor.gave_up is None and time.monotonic() < deadline:
            time.sleep(0.1)
        sup = stack.supervision()
        try:
            stack.check()
            raise AssertionError("check() did not raise")
        except GaveUp as e:
            assert "vehicle_io exited 3 times" in str(e)
    assert sup["restarts"]["vehicle_io"] == 2
    assert "bad config: --set vehicle_io.backend=nosuch" in (tmp_path / "logs" / "vehicle_io.log").read_text()


# --- garbage cannot push out data ------------------------------------------------------------------------

FLOODED = ("image", "camera_info", "gps", "attitude", "stereo_depth", "clock", "odometry", "labels", "mask", "flow",
           "command", "setpoint", "vehicle_request", "goal", "launcher_event")


def _garbage(i: int) -> bytes:
    kinds = (b"\x00garbage", b"", b"\x91" * 64, msgpack.packb({"type": "Nope", "v": 1}),
             encode(Stats(service="x")), np.random.default_rng(i).bytes(300))
    return kinds[i % len(kinds)]


def _flood(session: zenoh.Session, vehicle: str, stop: threading.Event, sent: list) -> None:
    pubs = [session.declare_publisher(keys.key(vehicle, t)) for t in FLOODED]
    i = 0
    while not stop.is_set():
        for p in pubs:
            p.put(_garbage(i))
            i += 1
        time.sleep(0.01)
    sent.append(i)


def _fly_lockstep(tmp_path: Path, flood: bool) -> tuple[str, dict]:
    scene_path = SCENES / "head_on.yaml"
    # the rejections, not the airframe: head_on's oracle flight takes 44 s on the level point, 81 on it
    cfg = stack_config("lockstep", vehicle_model="kinematic")
    cfg["sim"]["lockstep_timeout_s"] = 30.0  # a miss would hover a frame: only garbage may differ
    with Stack(cfg, scene_path, tmp_path) as stack:
        stop, sent = threading.Event(), []
        flooder = threading.Thread(target=_flood, args=(stack.session, cfg["vehicle"], stop, sent), daemon=True)
        if flood:
            flooder.start()
        try:
            result = stack.fly(load_scene(scene_path), on_done_timeout_s=600)
        finally:
            stop.set()
            if flood:
                flooder.join()
        stats = stack.stats()
        alive = all(p.poll() is None for p in stack.procs.values())
    assert alive, "a process died under the flood"
    assert result["success"], result
    return (tmp_path / "trajectory.csv").read_text(), {"stats": stats, "sent": sent}


def test_garbage_flood_on_every_key_changes_nothing_in_lockstep(tmp_path):
    clean, _ = _fly_lockstep(tmp_path / "clean", flood=False)
    flooded, info = _fly_lockstep(tmp_path / "flood", flood=True)
    print(f"\n{info['sent'][0]} garbage payloads on {len(FLOODED)} keys")
    rejected = {s: sum(v for k, v in info["stats"][s]["counters"].items() if k.startswith("rejected."))
                for s in info["stats"]}
    assert all(rejected[s] > 100 for s in ("perception", "control", "vehicle_io", "sim_bridge")), rejected
    a, b = clean.splitlines(), flooded.splitlines()
    first = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), None)
    assert first is None and len(a) == len(b), f"trajectories differ from line {first}: {a[first]!r} vs {b[first]!r}"


def test_a_garbage_burst_does_not_evict_the_last_valid_sample(tmp_path):
    """The tester's case: garbage on sensors/clock used to replace the one valid tick in
    vehicle_io's one-sample inbox; now the valid tick stays and the command is flown."""
    from common.messages import VelocityCommand
    from tests.helpers import Tap
    cfg = stack_config("realtime")
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("vehicle_io",)) as stack:
        setpoints = Tap(stack.session, cfg["vehicle"], "setpoint", VelocityCommand)
        now = time.time_ns()
        stack.session.put(stack.key("clock"), encode(Header(cfg["vehicle"], 7, now, "sim")))
        for i in range(200):
            stack.session.put(stack.key("clock"), _garbage(i))
        stack.session.put(stack.key("command"), encode(VelocityCommand(
            header=Header(cfg["vehicle"], 7, now, "base_link"), vx=1.2, mode="goal", answers_seq=7)))
        got = setpoints.wait(lambda m: not m.failsafe and m.answers_seq == 7, 5.0)
        counters = stack.stats()["vehicle_io"]["counters"]
    assert got is not None, "the command was not flown"
    assert counters.get("rejected.clock", 0) == 200
    assert counters.get("received.clock", 0) == 1


def _children(pid: int) -> list[int]:
    """Children of every thread: the supervisor's restarts are children of its thread."""
    import glob
    out = []
    for path in glob.glob(f"/proc/{pid}/task/*/children"):
        with open(path) as f:
            out += [int(c) for c in f.read().split()]
    return out


def _cmdline(pid: int) -> str:
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return f.read().replace(b"\0", b" ").decode()


def test_skyservo_stack_restarts_a_killed_service_and_says_so(tmp_path):
    """`skyservo stack` used to answer a dead perception by stopping everything, silently."""
    import os
    import signal
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[2]
    p = subprocess.Popen([sys.executable, "-m", "deploy.cli", "stack", "--scene", str(SCENES / "empty.yaml"),
                          "--out", str(tmp_path), "--set", "perception.mask_backend=oracle"], cwd=root,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert "stack up" in p.stdout.readline()
        victim = next(c for c in _children(p.pid) if "services.perception" in _cmdline(c))
        os.kill(victim, signal.SIGKILL)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            log = (tmp_path / "logs" / "supervisor.log")
            if log.exists() and '"restarted"' in log.read_text():
                break
            time.sleep(0.2)
        time.sleep(1.0)
        assert p.poll() is None, "the stack stopped instead of restarting perception"
        fresh = [c for c in _children(p.pid) if "services.perception" in _cmdline(c)]
        assert fresh and fresh[0] != victim
        p.send_signal(signal.SIGINT)
        p.wait(timeout=20)
        err = p.stderr.read()
        assert "perception restarted" in err and "Traceback" not in err, err
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_restarted_mavlink_vehicle_io_waits_for_an_engage(tmp_path):
    """The safety rule survives a restart: vehicle_io comes back disengaged and commands nothing (the
    autopilot holds after its offboard loss) until the operator engages again; then the flight goes on."""
    from common.messages import VehicleStatus
    from deploy.stack.launcher import with_vehicle
    from tests.helpers import Tap
    scene_path = SCENES / "head_on.yaml"
    # the restart rule, not the airframe (as test_mavlink_loop.py)
    cfg = with_vehicle(stack_config("realtime", vehicle_model="kinematic"), "mavlink")
    with Stack(cfg, scene_path, tmp_path, reengage=False) as stack:
        status = Tap(stack.session, cfg["vehicle"], "vehicle_status", VehicleStatus)
        stack.begin(load_scene(scene_path))
        time.sleep(4.0)
        stack.kill("vehicle_io")
        back = status.wait(lambda m: m.link == "ok" and m.counters.get("link_up", 0) >= 1, 60.0)
        assert back is not None, "vehicle_io did not come back"
        time.sleep(3.0)
        st = status.wait(lambda m: True, 5.0)[1]
        assert not st.engaged and st.autopilot_mode == "HOLD", st
        assert st.counters.get("engaged", 0) == 0 and st.counters.get("setpoints_sent", 0) == 0
        stack.engage(ready=lambda m: m.link == "ok")
        result = stack.wait_done(300.0)
    assert result["success"] and not result["collided"], result

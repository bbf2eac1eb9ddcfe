"""Never in a wall on an overloaded or a small computer (issue 23): real time, the learned mask, a CPU
load started by the test and bounded in time."""
import os

import pytest

from deploy.bench.latency import start_load, stop_load
from deploy.stack.launcher import Stack
from sim_bridge.scene import load_scene
from tests.helpers import stack_config
from tests.safety.test_walls import CLEARANCE_M, HEAD_ON, LEVEL, ROOT

DEFAULT = ROOT / "scenes" / "default.yaml"


@pytest.mark.timeout(1800)  # ten flights of about a minute each, one after another
def test_ten_flights_beside_two_busy_processes_per_core_never_collide(tmp_path):
    """One busy process per core plus two more: default and head_on five times each, one stack reset
    between flights. No collision in any; at least 8 of 10 reach the goal (holding forever is safe
    but not enough); no hover chatter, no command refused as stale; the time the envelope held for
    overload is reported in every result. The chain at its ordinary priority: the load competes with
    it on equal terms."""
    cfg = stack_config("realtime", mask="learned", vehicle_model=LEVEL)
    hogs = start_load((os.cpu_count() or 2) + 2, 1500.0)
    results, refused, failsafe = [], [], []
    try:
        with Stack(cfg, HEAD_ON, tmp_path) as stack:
            for k in range(10):
                path = (HEAD_ON, DEFAULT)[k % 2]
                scene = load_scene(path)
                stack.reset(scene, f"flight_{k}")
                before = stack.stats()
                r = stack.fly(scene, on_done_timeout_s=scene.time_limit_s * 10)
                after = stack.stats()
                results.append(r)
                control = {k: v - before["control"]["counters"].get(k, 0)
                           for k, v in after["control"]["counters"].items()}
                refused.append(after["vehicle_io"]["counters"].get("rejected.stale_command", 0))
                answered = sum(v for k, v in control.items() if k.startswith("mode."))
                failsafe.append(control.get("mode.failsafe", 0) / max(answered, 1))
                print(f"\n{scene.name}: success {r['success']} collided {r['collided']} min dist "
                      f"{r['min_dist_m']:.2f} m, {r['sim_time_s']:.0f} s, failsafe {failsafe[-1]:.0%}, "
                      f"envelope {r['envelope']}")
    finally:
        stop_load(hogs)
    assert not any(r["collided"] for r in results), results
    assert all(r["min_dist_m"] >= CLEARANCE_M for r in results), [r["min_dist_m"] for r in results]
    assert sum(r["success"] for r in results) >= 8, [r["success"] for r in results]
    assert all(isinstance(r["envelope"]["overload_s"], float) for r in results)  # reported for every flight
    # a failsafe hover never invalidates the next command: before, 57 % of the answers were hovers
    # under one busy process per core and 113-153 commands were refused as stale
    assert refused[-1] == 0 and max(failsafe) < 0.2, (refused, failsafe)


@pytest.mark.skipif(os.cpu_count() == 1, reason="one core is all there is")
def test_on_one_core_head_on_flies_to_the_goal(tmp_path):
    """scheduling.cpus 1 (`--cpus 1`): the chain pinned to one core, the sim on all, beside two busy
    processes."""
    cfg = stack_config("realtime", mask="learned")
    cfg["scheduling"]["cpus"] = 1.0
    hogs = start_load(2, 600.0)
    try:
        with Stack(cfg, HEAD_ON, tmp_path) as stack:
            scene = load_scene(HEAD_ON)
            r = stack.fly(scene, on_done_timeout_s=scene.time_limit_s * 10)
            pid = stack.procs["control"].pid
            assert os.sched_getaffinity(pid) == {min(os.sched_getaffinity(0))}
    finally:
        stop_load(hogs)
    assert r["success"] and not r["collided"] and r["min_dist_m"] >= CLEARANCE_M, r

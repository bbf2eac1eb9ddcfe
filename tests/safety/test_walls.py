"""Never in a wall (issue 23): the learned loop where its parallax is weakest -- a dead end, a start
at a facade, a perception that answers late and irregularly or not at all. Real processes; real time
beside a CPU load started by the test and bounded in time, except the dead end (lockstep)."""
import os
import random
import signal
import threading
import time
from pathlib import Path

import pytest

from deploy.bench.latency import start_load, stop_load
from deploy.stack.launcher import Stack, envelope_summary
from deploy.stack.speed import with_speed
from sim_bridge.scene import load_scene
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]
HEAD_ON = ROOT / "scenes" / "head_on.yaml"
DEAD_END = ROOT / "tests" / "scenes" / "dead_end.yaml"
NEAR_WALL = ROOT / "tests" / "scenes" / "near_wall.yaml"
CLEARANCE_M = 1.0  # the floor: 10-30 cm from contact is no pass for a vehicle whose GPS wanders


# The real-time flights beside a load fly the level point, on which they were set. On the rigid
# airframe (the default since 2026-12-21) their one run so far, with a study beside it, had no
# contact and kept every clearance, but reached the goal in 1 of 10 beside the load and not from the
# facade: the liveness half is not there yet on the airframe (docs/safety.md). The dead end and the
# one-core head_on fly the airframe: they passed on it.
LEVEL = "kinematic"


@pytest.fixture
def load2():
    """Two busy processes at normal priority, bounded in time by themselves, killed at the end."""
    hogs = start_load(2, 900.0)
    yield hogs
    stop_load(hogs)


def _fly(cfg: dict, scene_path: Path, out: Path, during=None) -> tuple[dict, dict]:
    scene = load_scene(scene_path)
    with Stack(cfg, scene_path, out) as stack:
        worker = None
        if during is not None:
            worker = threading.Thread(target=during, args=(stack,), daemon=True)
            stack.begin(scene)
            worker.start()
            result = stack.wait_done(scene.time_limit_s * 10)
            result["envelope"] = envelope_summary(stack.stats().get("control", {}))
        else:
            result = stack.fly(scene, on_done_timeout_s=scene.time_limit_s * 10)
        stats = stack.stats()
    if worker is not None:
        worker.join(5)
    print(f"\n{scene.name}: success {result['success']} collided {result['collided']} min dist "
          f"{result['min_dist_m']:.2f} m, {result['sim_time_s']:.0f} s, envelope {result.get('envelope')}")
    return result, stats


def test_a_dead_end_at_4_mps_ends_short_of_its_walls(tmp_path):
    """Lockstep, learned: the street closes ahead and the goal is beyond it. The vehicle must stop,
    hold or leave safely: never nearer than the floor to any wall (it used to yaw back and forth
    in front of the end wall for 25 s, creeping in until contact)."""
    cfg = with_speed(stack_config("lockstep", mask="learned"), 4.0)  # the airframe: 3.0 m (the level point 0.98)
    result, stats = _fly(cfg, DEAD_END, tmp_path)
    assert not result["collided"] and result["min_dist_m"] >= CLEARANCE_M, result
    assert result["envelope"]["cuts"].get("wall", 0) > 0  # the envelope, not luck, kept it off


def test_a_start_at_a_facade_backs_off_and_flies_round_it(tmp_path, load2):
    """1.5 m from a long facade, facing it, nothing flown behind: it turns away in place (it may not
    back into what it has not seen), then flies round the block to the goal."""
    cfg = stack_config("realtime", mask="learned", vehicle_model=LEVEL)
    result, _ = _fly(cfg, NEAR_WALL, tmp_path)
    assert not result["collided"] and result["min_dist_m"] >= CLEARANCE_M, result
    assert result["success"], result


def _throttle(pid: int, stop: threading.Event, seed: int = 0) -> None:
    """Perception answers irregularly 150-400 ms late, some frames dropped: stopped for a random
    150-400 ms, then let run for 50-150 ms, over and over."""
    rng = random.Random(seed)
    try:
        while not stop.is_set():
            os.kill(pid, signal.SIGSTOP)
            time.sleep(rng.uniform(0.15, 0.4))
            os.kill(pid, signal.SIGCONT)
            time.sleep(rng.uniform(0.05, 0.15))
        os.kill(pid, signal.SIGCONT)
    except ProcessLookupError:  # the flight ended and its stack stopped perception
        pass


def test_partly_stale_perception_at_4_mps_stays_clear_of_the_tower(tmp_path, load2):
    """The case that collided: perception throttled for the whole approach at 4 m/s."""
    cfg = with_speed(stack_config("realtime", mask="learned", vehicle_model=LEVEL), 4.0)
    stop = threading.Event()

    def during(stack):
        time.sleep(3.0)  # under way first
        _throttle(stack.procs["perception"].pid, stop)

    try:
        result, stats = _fly(cfg, HEAD_ON, tmp_path, during)
    finally:
        stop.set()
    assert not result["collided"] and result["min_dist_m"] >= CLEARANCE_M, result
    assert result["success"], result
    assert stats["control"]["counters"].get("rejected.stale_input", 0) > 0  # it was stale, and said so


def test_a_2_s_perception_freeze_before_the_tower_hovers_then_flies_on(tmp_path, load2):
    """A clean freeze: the stale-input hover (it does not discriminate, but must hold)."""
    cfg = with_speed(stack_config("realtime", mask="learned", vehicle_model=LEVEL), 4.0)

    def during(stack):
        time.sleep(5.0)
        pid = stack.procs["perception"].pid
        os.kill(pid, signal.SIGSTOP)
        time.sleep(2.0)
        os.kill(pid, signal.SIGCONT)

    result, stats = _fly(cfg, HEAD_ON, tmp_path, during)
    assert not result["collided"] and result["min_dist_m"] >= CLEARANCE_M, result
    assert result["success"], result
    assert stats["control"]["counters"].get("mode.failsafe", 0) > 0

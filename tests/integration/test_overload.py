"""Real time on a busy CPU: the loop must keep flying safely when it is slower than planned."""
import time
from pathlib import Path

import pytest
import zenoh

from common.messages import Header, VelocityCommand, encode
from deploy.stack.launcher import Stack
from sim_bridge.scene import load_scene
from tests.helpers import Tap, stack_config

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def _command(vehicle: str, seq: int, stamp_ns: int, failsafe: bool, vx: float = 1.0) -> bytes:
    return encode(VelocityCommand(header=Header(vehicle, seq, stamp_ns, "base_link"), vx=0.0 if failsafe else vx,
                                  mode="failsafe" if failsafe else "goal", failsafe=failsafe, answers_seq=seq))


def test_a_failsafe_hover_never_invalidates_the_next_command(tmp_path):
    """Control's stale-input hover answers the newest frame; the real answer that follows answers an
    older one. vehicle_io must fly it (it used to reject it as stale and hover again), and refuse a
    command about a frame older than max_command_age_s."""
    cfg = stack_config("realtime")
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("vehicle_io",)) as stack:
        setpoints = Tap(stack.session, cfg["vehicle"], "setpoint", VelocityCommand)
        put = lambda payload: stack.session.put(stack.key("command"), payload,  # noqa: E731
                                                congestion_control=zenoh.CongestionControl.BLOCK)
        stack.session.put(stack.key("clock"), encode(Header(cfg["vehicle"], 12, time.time_ns(), "sim")))
        now = time.time_ns()
        put(_command(cfg["vehicle"], 12, now, failsafe=True))
        put(_command(cfg["vehicle"], 10, now - 50_000_000, failsafe=False, vx=1.5))
        got = setpoints.wait(lambda m: not m.failsafe and m.answers_seq == 10, 5.0)
        assert got is not None and got[1].vx == pytest.approx(1.5), "the real command after a hover was refused"
        put(_command(cfg["vehicle"], 11, time.time_ns() - 2_000_000_000, failsafe=False, vx=1.7))
        time.sleep(0.5)
        assert not any(m.answers_seq == 11 and not m.failsafe for _, m in setpoints.poll())
        counters = stack.stats()["vehicle_io"]["counters"]
        assert counters.get("rejected.old_command", 0) == 1
        assert counters.get("rejected.stale_command", 0) == 0


# The learned loop beside a CPU load, chatter and refused commands included: tests/safety/test_load.py
# (ten flights beside two busy processes per core, `make safety-test`)


@pytest.mark.parametrize("hz", [30])
def test_camera_rate_is_a_setting(hz, tmp_path):
    """At 30 Hz the policy sees flow per 0.1 s as at 10 Hz, so its tuning (μ, the CEM scale and warm
    start, derotation) holds: head_on is flown as safely, in about the same time and path; and the sim's
    physics steps divide any frame period (1/30 s is no multiple of the 0.05 s step). 30 Hz is the
    harder of the rates this ran at (20 Hz, a multiple of the step, was dropped to keep the suite short)."""
    scene_path = SCENES / "head_on.yaml"
    # the rate's own effect, against the 10 Hz flight of the level point
    cfg = stack_config("lockstep", vehicle_model="kinematic")
    cfg["timing"]["frame_period_s"] = 1.0 / hz
    with Stack(cfg, scene_path, tmp_path) as stack:
        result = stack.fly(load_scene(scene_path), on_done_timeout_s=400)
        stats = stack.stats()
    assert result["success"] and not result["collided"], result
    assert result["min_dist_m"] > 3.0
    assert 60.0 < result["traj_length_m"] < 95.0  # the 10 Hz flight: 77 m
    frames = stats["control"]["counters"]["received.mask"]
    assert frames == pytest.approx(result["sim_time_s"] * hz, rel=0.02)  # one frame per period of sim time
    assert result["missed_setpoints"] == 0

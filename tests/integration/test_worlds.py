"""The rigid airframe in a world that fights back, through the real stack (docs/world.md)."""
from pathlib import Path

import pytest

from deploy.stack.launcher import Stack
from deploy.stack.speed import with_speed
from sim_bridge.scene import load_scene
from tests.helpers import stack_config

HEAD_ON = Path(__file__).resolve().parents[2] / "scenes" / "head_on.yaml"


# Real time is not in CI yet: since the retreat goes back by distance (2026-12-21) 7 of 9 recorded
# real-time flights reached the goal, the slowest after 89 s of its 120 s with 446 retreat commands;
# two runs of this test timed out retreating near the tower. A test that fails that often is not
# for CI; issue 24 stays open on it (docs/world.md).
@pytest.mark.parametrize("timing", ["lockstep"])
def test_head_on_in_the_harsh_world_reaches_the_goal(tmp_path, timing):
    """7 m/s of wind with 3 m/s gusts, a 5 Hz position 0.2 s late with a wandering bias, a 5 degree
    heading error, GPS dropouts; the learned mask on a body camera that pitches with the airframe, 4 m/s.
    It reaches the goal by its own estimate without contact; the airframe tilted; no frame waited for
    a sample, and in lockstep none went stale on the 5 Hz position (in real time: few, on a busy machine)."""
    cfg = with_speed(stack_config(timing, mask="learned", world="harsh"), 4.0)
    cfg["sim"]["lockstep_timeout_s"] = 30.0
    with Stack(cfg, HEAD_ON, tmp_path) as stack:
        result = stack.fly(load_scene(HEAD_ON), on_done_timeout_s=400)
        control = stack.stats()["control"]["counters"]
        perception = stack.stats()["perception"]["counters"]
    assert result["success"] and not result["collided"] and result["min_dist_m"] > 1.0, result
    w = result["world"]
    assert w["preset"] == "harsh" and w["vehicle_model"] == "rigid" and w["estimate"] and w["wind_speed_mps"] == 7.0
    assert result["pitch_p95_deg"] > 5.0 and result["tilt_max_deg"] <= 35.5  # it flew tilted, within its limit
    assert result["goal_error_m"] is not None  # the truth's distance from the goal when the estimate arrived
    assert "sensors_late" not in control, control
    if timing == "lockstep":
        assert "rejected.stale_input" not in control and "rejected.attitude_missing" not in perception
    else:  # a busy machine can delay a frame past the stale limits; the 5 Hz position alone must not
        stale = control.get("rejected.stale_input", 0) + perception.get("rejected.attitude_missing", 0)
        assert stale <= 0.02 * control["received.mask"], (control, perception)
    if timing == "lockstep":  # 5 Hz positions beside the camera's frames, not one per frame
        per_frame = 5.0 * float(cfg["timing"]["frame_period_s"])
        assert control["received.gps"] <= control["received.mask"] * per_frame + 2 < control["received.mask"]

"""The whole loop over MAVLink: vehicle_io's MAVLink backend flies the sim's PX4 endpoint."""
from pathlib import Path

from deploy.stack.launcher import Stack, with_vehicle
from sim_bridge.scene import load_scene
from tests.helpers import stack_config

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def test_mavlink_vehicle_avoids_the_tower_and_reaches_the_goal(tmp_path):
    scene_path = SCENES / "head_on.yaml"
    # the link, not the airframe (the airframe behind the emulation: test_sim_autopilot.py); the oracle
    # on the rigid airframe takes 81 s of head_on's 120 in lockstep, too close to its limit in real time
    cfg = with_vehicle(stack_config("lockstep", vehicle_model="kinematic"), "mavlink")
    assert cfg["timing"]["mode"] == "realtime" and cfg["sim"]["mavlink"].startswith("udpout:")
    with Stack(cfg, scene_path, tmp_path) as stack:
        result = stack.fly(load_scene(scene_path), on_done_timeout_s=300)
        stats = stack.stats()
    assert result["success"] and not result["collided"], result
    assert result["min_dist_m"] > 1.0
    vio, ctl = (stats[s]["counters"] for s in ("vehicle_io", "control"))
    assert vio["engaged"] == 1 and vio["setpoints_sent"] > 10 * result["sim_time_s"] * 0.8  # >= 10 Hz, loosely
    assert ctl["received.gps"] > 0 and ctl.get("mode.avoid", 0) > 0  # GPS from vehicle_io's telemetry
    assert vio.get("fenced.min_alt", 0) == 0 and vio.get("fenced.geofence", 0) == 0  # home on the ground, 10 m up

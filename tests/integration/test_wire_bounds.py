"""Inputs bounded on the wire, with real processes on a real router: a reset names no path and a bad
one changes nothing."""
import os
import time
from pathlib import Path

import yaml
import zenoh

from common.messages import Header, SceneInfo, SimEvent, decode, encode
from deploy.launcher import Stack
from sim_bridge.scene import scene_from_dict
from tests.helpers import stack_config

SCENES = Path(__file__).resolve().parents[2] / "scenes"
ORIGIN = {"lat": 47.3769, "lon": 8.5417, "alt": 408.0}


def short_scene(name: str, east: float = 12.0) -> dict:
    """A flight of a few seconds: the goal `east` metres straight ahead."""
    return {"name": name, "origin": dict(ORIGIN), "start": {"position": [0.0, 0.0, 10.0], "yaw_deg": 0.0},
            "goal": {"position": [east, 0.0, 10.0], "radius": 3.0}, "time_limit_s": 40.0, "buildings": []}


def put(stack, topic: str, payload: bytes) -> None:
    stack.session.put(stack.key(topic), payload, congestion_control=zenoh.CongestionControl.BLOCK)


def counters(stack, service: str) -> dict:
    return stack.stats().get(service, {}).get("counters", {})


def wait_counter(stack, service: str, name: str, n: int, timeout_s: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        c = counters(stack, service)
        if c.get(name, 0) >= n:
            return c
        time.sleep(0.2)
    raise AssertionError(f"{service} {name} did not reach {n}: {counters(stack, service)}")


def test_a_reset_sends_no_path_and_a_bad_one_changes_nothing(tmp_path):
    """Runs that leave the out folder, a scene given as a file name or invalid, a reset still carrying
    `out`, malformed targets: each refused and counted by the sim, which keeps its scene, writes
    nothing outside its --out, flies its episode, then a valid reset into a run folder under it."""
    start_file = tmp_path / "start.yaml"
    start_file.write_text(yaml.safe_dump(short_scene("start")))
    out, outside = tmp_path / "out", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    os.symlink(outside, out / "link")
    cfg = stack_config("lockstep")
    cfg["sim"]["lockstep_timeout_s"] = 30.0
    good = short_scene("other", east=10.0)
    bad_resets = [
        {"scene": good, "run": "../../etc"},
        {"scene": good, "run": str(tmp_path / "abs")},
        {"scene": good, "run": "link/x"},  # a valid name through a symbolic link out of the folder
        {"scene": str(SCENES / "head_on.yaml")},
        {"scene": yaml.safe_dump(good)},  # the text of a scene is not the scene either
        {"scene": dict(good, goal={"position": [1e12, 0.0, 10.0]})},
        {"scene": good, "out": str(outside)},
    ]
    with Stack(cfg, start_file, out) as stack:
        for r in bad_resets:
            put(stack, "launcher_event", encode(SimEvent(header=Header(cfg["vehicle"]), event="reset",
                                                         result={**r, "targets": ["sim_bridge"], "episode": 1})))
        # not a list: every service reads it, and `in` on a number used to end the service's loop
        put(stack, "launcher_event", encode(SimEvent(header=Header(cfg["vehicle"]), event="reset",
                                                     result={"targets": 5, "episode": 1})))
        sim = wait_counter(stack, "sim_bridge", "rejected.reset", len(bad_resets) + 1)
        assert sim.get("resets", 0) == 0 and sim.get("episode", 0) == 0, sim
        assert wait_counter(stack, "control", "rejected.reset", 1)
        info = [decode(r.ok.payload.to_bytes(), SceneInfo) for r in stack.session.get(stack.key("scene"), timeout=2.0)
                if r.ok is not None]
        assert [i.name for i in info] == ["start"], "a refused reset changed the sim's scene"
        first = stack.fly(scene_from_dict(short_scene("start")), on_done_timeout_s=240)
        assert first["success"] and first["scene"] == "start", first
        assert (out / "result.json").exists()  # the first episode: into the sim's --out itself
        stack.reset(scene_from_dict(good), run="ok/1")
        second = stack.fly(scene_from_dict(good), on_done_timeout_s=240)
        assert all(p.poll() is None for p in stack.procs.values()), "a service died on a bad reset"
        sim = counters(stack, "sim_bridge")
    assert second["success"] and second["scene"] == "other", second
    assert sim["rejected.reset"] == len(bad_resets) + 1 and sim["resets"] == 1 and sim["episode"] == 1, sim
    assert (out / "ok" / "1" / "result.json").exists() and (out / "ok" / "1" / "trajectory.csv").exists()
    assert sorted(os.listdir(tmp_path)) == ["out", "outside", "start.yaml"]
    assert os.listdir(outside) == [] and not (tmp_path.parent / "etc").exists()

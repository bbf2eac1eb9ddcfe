"""Inputs bounded on the wire, with real processes on a real router: a reset names no path and a bad
one changes nothing; setpoints and commands stamped out of time never fly; a goal out of the
mission's bounds is refused; a flow whose view is not before its stamp is refused."""
import os
import time
from pathlib import Path

import numpy as np
import yaml
import zenoh

from common.geometry import enu_to_geodetic
from common.messages import Goal, GpsFix, Header, Odometry, SceneInfo, SimEvent, VelocityCommand, decode, encode
from deploy.stack.launcher import Stack
from sim_bridge.scene import load_scene, scene_from_dict
from tests.helpers import Tap, speed, stack_config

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


def seen(tap: Tap, pred, timeout_s: float):
    """The first message the tap has received, before or after this call, that satisfies pred."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        hit = next((m for _, m in tap.poll() if pred(m)), None)
        if hit is not None:
            return hit
        time.sleep(0.005)
    return None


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


def test_the_sim_flies_no_setpoint_stamped_out_of_time(tmp_path):
    """Lockstep: at frame k (sim time t), a setpoint answering k but stamped more than
    sim.max_setpoint_age_s before t, or timing.max_lead_s after it, is refused and the sim keeps
    waiting; the one stamped t flies."""
    cfg = stack_config("lockstep")
    cfg["sim"]["lockstep_timeout_s"] = 30.0  # no step may pass by timeout: every frame is ours to answer
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("sim_bridge",)) as stack:
        clock = Tap(stack.session, cfg["vehicle"], "clock", Header)
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)

        def setpoint(seq: int, stamp_ns: int, vx: float) -> bytes:
            return encode(VelocityCommand(header=Header(cfg["vehicle"], seq, stamp_ns, "base_link"), vx=vx,
                                          mode="goal", answers_seq=seq))

        stack.begin(load_scene(SCENES / "empty.yaml"))
        for k in range(16):
            tick = seen(clock, lambda m, k=k: m.seq == k, 20.0)
            assert tick is not None, f"no frame {k}"
            t_ns = tick.stamp_ns
            if k == 15:  # t = 1.5 s
                put(stack, "setpoint", setpoint(k, 0, 3.0))  # 1.5 s old
                put(stack, "setpoint", setpoint(k, t_ns + 2_000_000_000, 3.0))  # 2 s early
                c = wait_counter(stack, "sim_bridge", "rejected.early_setpoint", 1)
                assert c.get("rejected.old_setpoint", 0) == 1, c
                assert clock.wait(lambda m: m.seq > 15, 1.0) is None, "a refused setpoint answered the frame"
            put(stack, "setpoint", setpoint(k, t_ns, 0.0))
        assert seen(clock, lambda m: m.seq == 16, 20.0) is not None
        assert max(speed(m) for _, m in odo.poll()) < 1e-6, "a refused setpoint was flown"


def test_the_sim_in_real_time_flies_no_setpoint_stamped_out_of_time(tmp_path):
    """Real time: 20 setpoints stamped 2 s ahead and 20 stamped 3 s ago never move the vehicle; the same
    stamped now do."""
    cfg = stack_config("realtime")
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("sim_bridge",)) as stack:
        odo = Tap(stack.session, cfg["vehicle"], "odometry", Odometry)
        stack.begin(load_scene(SCENES / "empty.yaml"))

        def stream(offset_ns: int, n: int = 20) -> None:
            for _ in range(n):
                put(stack, "setpoint", encode(VelocityCommand(
                    header=Header(cfg["vehicle"], 0, time.time_ns() + offset_ns, "base_link"), vx=2.0, mode="goal")))
                time.sleep(0.05)

        stream(2_000_000_000)
        stream(-3_000_000_000)
        c = wait_counter(stack, "sim_bridge", "rejected.old_setpoint", 20)
        assert c.get("rejected.early_setpoint", 0) == 20, c
        assert max(speed(m) for _, m in odo.poll()) < 1e-6, "a setpoint stamped out of time was flown"
        stream(0)
        assert odo.wait(lambda m: speed(m) > 0.5, 5.0) is not None, "setpoints stamped now did not fly"


def test_vehicle_io_forwards_no_command_stamped_out_of_time(tmp_path):
    """Real time: a command stamped 2 s ahead (`early_command`), one 2 s old (`old_command`) and a
    failsafe that moves (`moving_failsafe`) are refused; one stamped now is forwarded."""
    cfg = stack_config("realtime")
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("vehicle_io",)) as stack:
        setpoints = Tap(stack.session, cfg["vehicle"], "setpoint", VelocityCommand)

        def command(seq: int, offset_ns: int, vx: float, failsafe: bool = False) -> bytes:
            return encode(VelocityCommand(header=Header(cfg["vehicle"], seq, time.time_ns() + offset_ns, "base_link"),
                                          vx=vx, mode="failsafe" if failsafe else "goal", failsafe=failsafe,
                                          answers_seq=seq))

        put(stack, "clock", encode(Header(cfg["vehicle"], 10, time.time_ns(), "sim")))
        put(stack, "command", command(10, 2_000_000_000, 1.1))
        put(stack, "command", command(10, -2_000_000_000, 1.2))
        put(stack, "command", command(10, 0, 1.3, failsafe=True))
        c = wait_counter(stack, "vehicle_io", "rejected.moving_failsafe", 1)
        assert c.get("rejected.early_command", 0) == 1 and c.get("rejected.old_command", 0) == 1, c
        put(stack, "command", command(10, 0, 1.4))
        got = setpoints.wait(lambda m: m.vx > 0, 5.0)
        assert got is not None and abs(got[1].vx - 1.4) < 1e-9, "the command stamped now was not forwarded"
        assert [m.vx for _, m in setpoints.poll() if m.vx > 0] == [1.4], "a refused command was forwarded"


def test_control_refuses_a_goal_out_of_the_mission_bounds(tmp_path):
    """A goal 5 km away taken before the first fix is dropped when the fix comes (home known); then a
    goal 1 m above home is refused; one 100 m away at 10 m is taken."""
    cfg = stack_config("lockstep")
    home = (ORIGIN["lat"], ORIGIN["lon"], ORIGIN["alt"])
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("control",)) as stack:

        def goal(east: float, up: float) -> bytes:
            lat, lon, alt = enu_to_geodetic((east, 0.0, up), *home)
            return encode(Goal(header=Header(cfg["vehicle"], 0, 0, "wgs84"), lat_deg=lat, lon_deg=lon, alt_amsl=alt))

        put(stack, "goal", goal(5000.0, 10.0))
        wait_counter(stack, "control", "goal.accepted", 1)
        lat, lon, alt = enu_to_geodetic((0.0, 0.0, 10.0), *home)  # the vehicle 10 m above home
        put(stack, "gps", encode(GpsFix(header=Header(cfg["vehicle"], 0, 0, "base_link"), lat_deg=lat, lon_deg=lon,
                                        alt_amsl=alt, vel_ned=np.zeros(3), relative_alt_m=10.0)))
        wait_counter(stack, "control", "rejected.goal", 1)
        time.sleep(2.1)  # rejections are logged at most every 2 s per reason: this one too
        put(stack, "goal", goal(100.0, 1.0))
        c = wait_counter(stack, "control", "rejected.goal", 2)
        put(stack, "goal", goal(100.0, 10.0))
        c = wait_counter(stack, "control", "goal.accepted", 2)
        assert c["rejected.goal"] == 2, c
    log = (tmp_path / "logs" / "control.log").read_text()
    assert "5000 m from home, farther than mission.max_goal_distance_m 2000 m (checked at the first fix)" in log
    assert "1.0 m above home, lower than mission.min_altitude_m 2 m" in log


def test_control_refuses_a_flow_whose_view_is_not_before_its_stamp(tmp_path):
    """A flow whose view showed after it was sent (or long before) is a bad stamp: control counts it,
    answers that frame with a failsafe hover, and takes the next frame as it comes."""
    from common.messages import Attitude, CameraInfo, FlowField, Mask
    cfg = stack_config("realtime")
    w, h = int(cfg["camera"]["width"]), int(cfg["camera"]["height"])
    with Stack(cfg, SCENES / "empty.yaml", tmp_path, services=("control",)) as stack:
        commands = Tap(stack.session, cfg["vehicle"], "command", VelocityCommand)
        lat, lon, alt = ORIGIN["lat"], ORIGIN["lon"], ORIGIN["alt"] + 10.0

        def frame(seq: int, exposure_after_ns: int) -> None:
            now = time.time_ns()
            hdr = Header(cfg["vehicle"], seq, now, "camera")
            put(stack, "camera_info", encode(CameraInfo(header=hdr, width=w, height=h, fx=w / 2, fy=w / 2,
                                                        cx=w / 2, cy=h / 2)))
            put(stack, "gps", encode(GpsFix(header=Header(cfg["vehicle"], seq, now, "base_link"), lat_deg=lat,
                                            lon_deg=lon, alt_amsl=alt, vel_ned=np.zeros(3), relative_alt_m=10.0)))
            put(stack, "attitude", encode(Attitude(header=Header(cfg["vehicle"], seq, now, "base_link"))))
            put(stack, "mask", encode(Mask(header=hdr, data=np.zeros((h, w), np.uint8), source="learned")))
            put(stack, "flow", encode(FlowField(header=hdr, data=np.zeros((h, w, 2), np.float16), prev_seq=seq - 1,
                                                dt_s=0.05, exposure_ns=now + exposure_after_ns)))

        frame(1, 1_000_000)  # shown 1 ms after it was sent
        bad = seen(commands, lambda m: m.answers_seq == 1, 10.0)
        frame(2, -40_000_000)  # shown 40 ms before: a render's time
        good = seen(commands, lambda m: m.answers_seq == 2, 10.0)
        c = counters(stack, "control")
    assert bad is not None and bad.failsafe and bad.mode == "failsafe", bad
    assert good is not None and not good.failsafe, good
    assert c.get("rejected.exposure", 0) == 1, c
    assert "flow 1: shown at" in (tmp_path / "logs" / "control.log").read_text()

"""Recording, replay and live view through real stacks (deploy/recording/)."""
import json
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

from common.messages import FlowField, Mask, VelocityCommand, decode
from deploy.recording.reading import raw_messages, summary
from deploy.recording.recorder import Recorder
from deploy.recording.replay import Replayer
from deploy.recording.view import LiveView
from deploy.stack.launcher import Stack
from sim_bridge.scene import load_scene, scene_info
from tests.helpers import stack_config

HEAD_ON = Path(__file__).resolve().parents[2] / "scenes" / "head_on.yaml"
EMPTY = HEAD_ON.with_name("empty.yaml")  # the short flight, where what is flown does not matter
# 60 frames of `skyservo demo --scene scenes/empty.yaml --timing lockstep --set camera.width=80 --set
# camera.height=60` made on the code before the rigid airframe (commit 75bca33), its sensor topics,
# goal and commands kept: the schema of before, for the replay of an old recording
OLD_RECORDING = Path(__file__).resolve().parents[1] / "data" / "recording_before_the_airframe.mcap"


def _by_seq(path, pattern: str, cls) -> dict:
    """{camera frame: message}: a command by the frame it answers, anything else by its own seq."""
    out = {}
    for r in raw_messages(path, [pattern]):
        m = decode(r.payload, cls)
        out[m.answers_seq if cls is VelocityCommand else m.header.seq] = m
    return out


def test_a_recorded_flight_replays_through_fresh_services_to_the_same_masks_and_commands(tmp_path):
    """The learned loop in lockstep, recorded; its sensor topics replayed into a new perception and
    control (no sim) give every frame the same mask, flow and command, bit for bit, through avoid mode
    (docs/recording.md, Determinism), with no frame waiting for a sensor sample."""
    cfg = stack_config("lockstep", mask="learned")
    cfg["sim"]["lockstep_timeout_s"] = 30.0  # a missed frame on a loaded machine would make the two differ
    scene = load_scene(HEAD_ON)
    first = tmp_path / "flight.mcap"
    with Stack(cfg, HEAD_ON, tmp_path / "a") as stack:
        with Recorder(cfg, first, session=stack.session) as rec:
            rec.add_scene(scene_info(scene, cfg["vehicle"]), (scene.origin.lat, scene.origin.lon, scene.origin.alt))
            result = stack.fly(scene, on_done_timeout_s=300)
            time.sleep(0.5)  # the last command and the done event are on their way
    assert result["success"], result
    s = summary(first)
    frames = s["channels"]["sensors/camera/image"]["messages"]
    assert frames > 100 and s["result"]["success"] is True and s["result"]["scene"] == "head_on"
    for topic in ("sensors/gps", "sensors/attitude", "sensors/camera/info", "perception/mask", "control/command"):
        assert s["channels"][topic]["messages"] == frames, topic
    for view in ("/camera", "/camera/mask", "/camera/flow", "/gps", "/tf", "/command", "/scene"):
        assert s["channels"][view]["messages"] > 0, view
    assert not any(k.startswith("dropped") for k in s["metadata"]["recorder"]), s["metadata"]["recorder"]

    again = tmp_path / "replayed.mcap"
    with Stack(cfg, HEAD_ON, tmp_path / "b", services=("perception", "control")) as stack:
        stack.begin(scene)  # the goal, as the first flight had it before its first frame
        with Recorder(cfg, again, topics=["perception/*", "control/command"], views=False, session=stack.session):
            counts = Replayer(stack.session, cfg["vehicle"], first, ["sensors/*"], rate=None,
                              answer_timeout_s=30.0).run()
            time.sleep(0.5)
        replayed = stack.stats()["control"]["counters"]
    # a frame whose GPS or attitude came late would be answered from other inputs than the flight's
    assert "sensors_late" not in replayed and "rejected.stale_input" not in replayed, replayed
    assert counts["sent.image"] == frames and counts.get("unanswered", 0) == 0, counts
    for topic, cls in (("perception/mask", Mask), ("perception/flow", FlowField)):
        a, b = _by_seq(first, topic, cls), _by_seq(again, topic, cls)
        assert set(a) == set(b) and len(a) == frames, topic
        for seq in sorted(a):
            assert np.array_equal(a[seq].data, b[seq].data) and a[seq].header == b[seq].header, (topic, seq)
        if cls is Mask:
            assert all(a[k].track_id == b[k].track_id for k in a)
    cmds0, cmds1 = _by_seq(first, "control/command", VelocityCommand), _by_seq(again, "control/command",
                                                                                 VelocityCommand)
    assert set(cmds0) == set(cmds1) and len(cmds0) == frames
    values = lambda c: np.array([c.vx, c.vy, c.vz, c.yaw_rate])  # noqa: E731
    differ = [k for k in sorted(cmds0) if (cmds0[k].mode, cmds0[k].failsafe) != (cmds1[k].mode, cmds1[k].failsafe)
              or not np.array_equal(values(cmds0[k]), values(cmds1[k]))]
    assert not differ, (len(differ), [(k, cmds0[k], cmds1[k]) for k in differ[:2]])  # the same bytes in, out
    first_avoid = min(k for k, c in cmds0.items() if c.mode == "avoid")
    avoid = sum(c.mode == "avoid" for c in cmds0.values())
    assert first_avoid > 20 and avoid > 50 and sum(c.mode != "hover" for c in cmds0.values()) > frames // 2


def test_a_recording_made_before_the_airframe_replays(tmp_path):
    """Its messages decode with today's classes (the fields added since take their defaults), and its
    sensor topics drive a fresh perception (which rectifies by the recorded attitudes) and control to an
    answer on every frame, with nothing refused."""
    for r in raw_messages(OLD_RECORDING, ["sensors/*", "control/command"]):
        assert r.payload  # readable by today's reader
    cfg = stack_config("lockstep", mask="learned")
    cfg["camera"]["width"], cfg["camera"]["height"] = 80, 60
    recorded = _by_seq(OLD_RECORDING, "control/command", VelocityCommand)
    again = tmp_path / "replayed.mcap"
    with Stack(cfg, EMPTY, tmp_path / "stack", services=("perception", "control")) as stack:
        stack.begin(load_scene(EMPTY))
        with Recorder(cfg, again, topics=["control/command"], views=False, session=stack.session):
            counts = Replayer(stack.session, cfg["vehicle"], OLD_RECORDING, ["sensors/*"], rate=None,
                              answer_timeout_s=30.0).run()
            time.sleep(0.5)
        stats = stack.stats()
    assert counts["sent.image"] == 60 and counts.get("unanswered", 0) == 0, counts
    for name in ("perception", "control"):
        rejected = {k: v for k, v in stats[name]["counters"].items() if k.startswith("rejected.")}
        assert not rejected, (name, rejected)
    replayed = _by_seq(again, "control/command", VelocityCommand)
    assert len(replayed) == 60 and sum(c.mode == "goal" for c in replayed.values()) > 30
    # the world of before (level camera, exact samples per frame): today's code answers it as it did then
    diff = [k for k in sorted(replayed) if replayed[k].mode != recorded[k].mode or
            max(abs(replayed[k].vx - recorded[k].vx), abs(replayed[k].yaw_rate - recorded[k].yaw_rate)) > 1e-6]
    assert not diff, [(k, recorded[k], replayed[k]) for k in diff[:2]]


def test_the_live_view_advertises_and_streams_camera_and_pose_at_the_camera_rate(tmp_path):
    cfg = stack_config("realtime")
    period = float(cfg["timing"]["frame_period_s"])
    with Stack(cfg, HEAD_ON, tmp_path) as stack:
        view = LiveView(cfg, "127.0.0.1", 0, session=stack.session)
        try:
            stack.begin(load_scene(HEAD_ON))
            with connect(f"ws://127.0.0.1:{view.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
                # the newest advertisement of each topic: a channel the server drops and makes again
                # (unadvertise, advertise) has a new id, and a subscription to the old one is refused. A
                # channel made as the client connects can be advertised to it before the server's table
                # of that client holds it ("subscribe to unknown channel"): asked again until it takes
                channels: dict = {}
                subscribed: dict = {}
                asked = 0.0
                deadline = time.monotonic() + 30
                while not {"/camera", "/tf"} <= view.listener.subscribed and time.monotonic() < deadline:
                    m = ws.recv(timeout=10)
                    if isinstance(m, str):
                        op = json.loads(m)
                        if op["op"] == "advertise":
                            channels.update({c["topic"]: c for c in op["channels"]})
                        elif op["op"] == "unadvertise":
                            channels = {t: c for t, c in channels.items() if c["id"] not in set(op["channelIds"])}
                    want = {k: channels[t]["id"] for k, t in enumerate(("/camera", "/tf")) if t in channels}
                    if len(want) == 2 and (want != subscribed or time.monotonic() - asked > 1.0):
                        assert channels["/camera"]["schemaName"] == "foxglove.CompressedImage"
                        if subscribed:
                            ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": list(subscribed)}))
                        subscribed, asked = want, time.monotonic()
                        subs = [{"id": k, "channelId": c} for k, c in subscribed.items()]
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                assert {"/camera", "/tf"} <= view.listener.subscribed, (sorted(channels), view.listener.subscribed)
                got = {0: 0, 1: 0}
                t0, window = time.monotonic(), 5.0
                while time.monotonic() - t0 < window:
                    m = ws.recv(timeout=5)
                    if isinstance(m, bytes) and m[0] == 0x01:
                        got[struct.unpack_from("<I", m, 1)[0]] += 1
        finally:
            view.stop()
    expected = window / period
    assert 0.4 * expected <= got[0] <= 1.5 * expected, (got, expected)
    assert 0.4 * expected <= got[1] <= 1.5 * expected, (got, expected)


def test_the_recorder_drops_and_counts_rather_than_holding_the_flight_back(tmp_path):
    """A queue of 1 byte: every sample is dropped and counted, the flight goes on at full speed."""
    cfg = stack_config("lockstep")
    with Stack(cfg, EMPTY, tmp_path / "a") as stack:
        with Recorder(cfg, tmp_path / "f.mcap", queue_bytes=1, session=stack.session) as rec:
            result = stack.fly(load_scene(EMPTY), on_done_timeout_s=300)
    assert result["success"], result
    assert rec.counts["dropped.image"] > 100 and rec.counts.get("written", 0) == 0
    s = summary(tmp_path / "f.mcap")
    assert int(s["metadata"]["recorder"]["dropped.image"]) == rec.counts["dropped.image"]


def test_skyservo_record_runs_until_sigterm_and_replay_summary_reads_its_file(tmp_path):
    """The CLI as a vehicle runs it: into a folder, stopped by SIGTERM (systemd, docker stop)."""
    cfg = stack_config("lockstep")
    root = Path(__file__).resolve().parents[2]
    with Stack(cfg, EMPTY, tmp_path / "a") as stack:
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "record", "--router", stack.endpoint,
                                 "--vehicle-id", cfg["vehicle"], "--out", f"{tmp_path}/flights/"], cwd=root,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        assert proc.stdout.readline().startswith("recording vehicle")
        result = stack.fly(load_scene(EMPTY), on_done_timeout_s=300)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    assert result["success"], result
    assert proc.returncode == 143, out  # stopped by the signal, the file finished on the way out
    files = list((tmp_path / "flights").glob(f"{cfg['vehicle']}-*.mcap"))
    assert len(files) == 1 and "sensors/camera/image" in out, out
    summ = subprocess.run([sys.executable, "-m", "deploy.cli", "replay", str(files[0]), "--summary"], cwd=root,
                          capture_output=True, text=True, timeout=60)
    assert summ.returncode == 0 and "result: success scene empty" in summ.stdout, summ.stdout + summ.stderr
    bad = subprocess.run([sys.executable, "-m", "deploy.cli", "replay", str(tmp_path / "none.mcap"), "--summary"],
                         cwd=root, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "no such recording" in bad.stderr

"""The recording's file side without Zenoh: lossless channels, Foxglove views, rotation, summary, restamping."""
import json

import cv2
import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader

from common import topics
from common.messages import (
    GpsFix,
    Header,
    Image,
    Mask,
    Odometry,
    SceneInfo,
    SimEvent,
    VelocityCommand,
    decode,
    encode,
)
from deploy.recording import RecordingError
from deploy.recording.mcap_file import FlightWriter, segments
from deploy.recording.reading import Recorded, raw_messages, summary
from deploy.recording.recorder import header_of
from deploy.recording.replay import in_frame_order, restamped
from deploy.recording.views import Views


def _write(w: FlightWriter, views: Views, topic: str, msg, log_ns: int) -> None:
    payload = encode(msg)
    kind, version, stamp = header_of(msgpack.unpackb(payload))
    sfx = topics.TOPICS[topic].key
    w.raw(sfx, kind, version, "skyservo/v/" + sfx, payload, log_ns, stamp)
    for ch, view in views.feed(topic, msg):
        w.view(ch, view, log_ns, stamp)


def _flight(tmp_path, frames=10, max_bytes=1 << 30, side=(48, 64)):
    rng = np.random.default_rng(1)
    w, v = FlightWriter(tmp_path / "f.mcap", {"vehicle": "v"}, max_bytes=max_bytes, chunk_bytes=16_000), Views()
    for ch, msg in v.scene(SceneInfo(header=Header("v"), name="s", buildings=np.array([[10, 0, 8, 8, 40, 0.3]])),
                           origin=(47.0, 8.0, 400.0)):
        w.view(ch, msg, 10**18, 0)
    sent = []
    for k in range(frames):
        h = Header("v", k, k * 100_000_000, "camera")
        img = Image(header=h, data=rng.integers(0, 255, (*side, 3), dtype=np.uint8))
        mask = Mask(header=h, data=(rng.random(side) > 0.7).astype(np.uint8) * 255)
        odo = Odometry(header=h, position_enu=np.array([k, 0.0, 30.0]), velocity_enu=np.zeros(3))
        cmd = VelocityCommand(header=h, vx=1.5, answers_seq=k, mode="fsvs")
        for topic, msg in (("image", img), ("mask", mask), ("odometry", odo), ("command", cmd)):
            _write(w, v, topic, msg, 10**18 + k * 100_000_000)
        sent.append(encode(img))
    done = SimEvent(header=Header("v"), event="done", result={"scene": "s", "success": True, "min_dist_m": 4.0})
    _write(w, v, "sim_event", done, 10**18 + frames * 100_000_000)
    return w.close({"recorder": {"dropped.image": 3}}), sent


def test_wire_messages_come_back_byte_for_byte_with_their_stamps(tmp_path):
    files, sent = _flight(tmp_path)
    assert files == [tmp_path / "f.mcap"]
    got = list(raw_messages(tmp_path / "f.mcap", ["sensors/*"]))
    assert [m.payload for m in got] == sent
    assert [m.stamp_ns for m in got] == [k * 100_000_000 for k in range(10)]
    assert {m.type_name for m in got} == {"Image"}
    with open(files[0], "rb") as f:
        s = make_reader(f).get_summary()
    enc = {c.topic: (c.message_encoding, s.schemas[c.schema_id].name) for c in s.channels.values()}
    assert enc["sensors/camera/image"] == ("msgpack", "skyservo.Image")
    assert enc["/camera"] == ("protobuf", "foxglove.CompressedImage")
    assert enc["/camera/mask"] == ("protobuf", "foxglove.CompressedImage")
    assert enc["/tf"] == ("protobuf", "foxglove.FrameTransform")
    assert enc["/command"] == ("json", "skyservo.Command")
    assert {ci.compression for ci in s.chunk_indexes} == {"zstd"}


def test_summary_counts_rates_metadata_and_the_flights_result(tmp_path):
    _flight(tmp_path)
    s = summary(tmp_path / "f.mcap")
    assert s["channels"]["sensors/camera/image"]["messages"] == 10
    assert s["channels"]["/scene"]["messages"] >= 2  # the buildings, then the path
    assert s["channels"]["control/command"]["rate_hz"] == pytest.approx(10 / 1.0, rel=0.01)
    assert s["metadata"]["recorder"] == {"dropped.image": "3"}
    assert s["metadata"]["skyservo"]["vehicle"] == "v"
    assert s["result"] == {"scene": "s", "success": True, "min_dist_m": 4.0}


def test_a_large_flight_rotates_into_files_that_each_read_alone(tmp_path):
    files, sent = _flight(tmp_path, frames=30, max_bytes=60_000, side=(96, 128))
    assert len(files) > 2 and segments(tmp_path / "f.mcap") == files
    assert [m.payload for m in raw_messages(tmp_path / "f.mcap", ["sensors/*"])] == sent
    for f in files:
        with open(f, "rb") as fh:
            assert make_reader(fh).get_summary() is not None
    assert summary(tmp_path / "f.mcap")["channels"]["sensors/camera/image"]["messages"] == 30


def test_the_mask_is_drawn_on_its_own_frame_and_the_command_is_plot_json(tmp_path):
    v = Views()
    h = Header("v", 7, 5, "camera")
    assert v.feed("mask", Mask(header=h, data=np.zeros((4, 4), np.uint8))) == []  # its frame was never seen
    v.feed("image", Image(header=h, data=np.full((32, 32, 3), 128, np.uint8)))
    half_mask = np.zeros((16, 16), np.uint8)
    half_mask[:, :8] = 255  # the left half, at half resolution
    (ch, m), = v.feed("mask", Mask(header=h, data=half_mask))
    assert ch == "/camera/mask" and type(m).__name__ == "CompressedImage"
    raw = m.encode()
    drawn = cv2.imdecode(np.frombuffer(raw[raw.index(b"\xff\xd8"):], np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert drawn.shape == (32, 32, 3)
    assert drawn[16, 4, 0] > 180 and drawn[16, 4, 1] < 90  # masked: red
    assert abs(int(drawn[16, 28, 0]) - 128) < 12 and abs(int(drawn[16, 28, 1]) - 128) < 12  # not: as it was
    (ch, c), = v.feed("command", VelocityCommand(header=h, vx=2.0, yaw_rate=-0.1, mode="fsvs", answers_seq=7))
    assert ch == "/command" and json.loads(c.encode()) == {"stamp_s": 5e-9, "vx": 2.0, "vy": 0.0, "vz": 0.0,
                                                          "yaw_rate": -0.1, "mode": "fsvs", "failsafe": False,
                                                          "answers_seq": 7}


def test_without_truth_the_pose_follows_gps_in_the_scenes_frame():
    v = Views()
    v.scene(SceneInfo(header=Header("v"), name="s", buildings=np.zeros((0, 6))), origin=(47.0, 8.0, 400.0))
    assert [c for c, _ in v.feed("gps", GpsFix(header=Header("v", 0, 1), lat_deg=47.0, lon_deg=8.0, alt_amsl=410.0,
                                               vel_ned=np.zeros(3)))] == ["/gps"]  # no heading yet: no pose
    v.feed("attitude", decode(encode(_attitude(0.5)), type(_attitude(0.5))))
    out = dict(v.feed("gps", GpsFix(header=Header("v", 1, 2), lat_deg=47.0, lon_deg=8.0001, alt_amsl=410.0,
                                    vel_ned=np.zeros(3))))
    assert "/tf" in out
    t, (x, y, z), yaw = v.last_pose
    assert x == pytest.approx(7.6, abs=0.1) and abs(y) < 0.01 and z == pytest.approx(10.0, abs=0.01) and yaw == 0.5


def _attitude(yaw):
    from common.messages import Attitude
    return Attitude(header=Header("v", 1, 2), yaw_enu_rad=yaw)


def test_restamping_keeps_a_wall_stamps_age_and_makes_a_sim_stamp_now():
    wall = encode(Image(header=Header("v", 3, 1_000_000_000_000_000_000, "camera"), data=np.zeros((2, 2, 3), np.uint8)))
    out = decode(restamped(wall, 1_000_000_000_050_000_000, 2_000_000_000_000_000_000), Image)
    assert out.header.stamp_ns == 2_000_000_000_000_000_000 - 50_000_000 and out.header.seq == 3
    sim = encode(Header("v", 4, 12_300_000_000, "sim"))
    assert decode(restamped(sim, 10**18, 2 * 10**18), Header).stamp_ns == 2 * 10**18


def test_a_lockstep_replay_puts_each_message_back_in_its_frame_its_samples_before_its_image():
    """As one recording had it: a stalled recorder callback logged frame 1's GPS after frame 2's image.
    The sim sends a frame's GPS and attitude ahead of its image, the rest after it."""
    wall = 10**18  # when the recorder received them: wall time, far from the sim-time stamps
    def rec(suffix, frame, k):
        return Recorded(suffix, b"", wall + k, frame * 10**8, "")
    logged = [rec("sensors/camera/image", 1, 0), rec("sensors/attitude", 2, 1), rec("sensors/camera/image", 2, 2),
              rec("sensors/gps", 1, 3), rec("sensors/camera/info", 2, 4), rec("sensors/gps", 2, 5),
              rec("mission/goal", 0, 6)]
    logged.append(Recorded("mission/goal", b"", wall + 7, wall, ""))  # stamped in wall time: as it came
    got = [(m.suffix, m.stamp_ns // 10**8) for m in in_frame_order(iter(logged), window_ns=10**9)]
    assert got == [("mission/goal", 10**10), ("mission/goal", 0), ("sensors/gps", 1), ("sensors/camera/image", 1),
                   ("sensors/attitude", 2), ("sensors/gps", 2), ("sensors/camera/image", 2),
                   ("sensors/camera/info", 2)]
    # the heap holds a window of stamps, not the file: frame 30 has left when frame 45 comes, and a
    # message later than the window goes out as soon as it is read
    late = [rec("sensors/gps", 30, 0), rec("sensors/gps", 45, 1), rec("sensors/gps", 2, 2)]
    assert [m.stamp_ns // 10**8 for m in in_frame_order(iter(late), window_ns=10**9)] == [30, 2, 45]


def test_a_file_that_is_not_a_recording_is_one_clear_error(tmp_path):
    with pytest.raises(RecordingError, match="no such recording"):
        summary(tmp_path / "missing.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(RecordingError, match="junk.mcap"):
        summary(tmp_path / "junk.mcap")


def test_prune_deletes_the_oldest_recordings_until_the_rest_fit(tmp_path):
    import os

    from deploy.recording.mcap_file import prune
    for k in range(4):
        f = tmp_path / f"v-{k}.mcap"
        f.write_bytes(b"x" * 1000)
        os.utime(f, (1000 + k, 1000 + k))
    (tmp_path / "notes.txt").write_bytes(b"y" * 5000)  # not a recording: never touched
    assert [f.name for f in prune(tmp_path, 2500)] == ["v-0.mcap", "v-1.mcap"]
    assert sorted(f.name for f in tmp_path.iterdir()) == ["notes.txt", "v-2.mcap", "v-3.mcap"]
    assert prune(tmp_path, 2500) == []


def test_a_file_the_writer_never_finished_still_reads_to_its_last_chunk(tmp_path):
    w = FlightWriter(tmp_path / "cut.mcap", {"vehicle": "v"}, chunk_bytes=4000)
    sent = [encode(Image(header=Header("v", k, k, "camera"), data=np.full((20, 20, 3), k, np.uint8)))
            for k in range(40)]
    for k, payload in enumerate(sent):
        w.raw("sensors/camera/image", "Image", 1, "k", payload, 10**18 + k, k)
    w._f.flush()  # a kill now: no summary, no footer
    got = [m.payload for m in raw_messages(tmp_path / "cut.mcap")]
    assert 30 <= len(got) < 40 and got == sent[:len(got)]
    s = summary(tmp_path / "cut.mcap")
    assert s["unfinished"] == [str(tmp_path / "cut.mcap")]
    assert s["channels"]["sensors/camera/image"]["messages"] == len(got)


def test_a_new_recording_does_not_inherit_an_older_ones_segments(tmp_path):
    _flight(tmp_path, frames=30, max_bytes=60_000, side=(96, 128))
    assert len(segments(tmp_path / "f.mcap")) > 2
    w = FlightWriter(tmp_path / "f.mcap", {"vehicle": "v"})
    w.raw("sensors/clock", "Header", 1, "k", encode(Header("v", 1, 1, "sim")), 10**18, 1)
    assert w.close() == [tmp_path / "f.mcap"] == segments(tmp_path / "f.mcap")
    assert len(list(raw_messages(tmp_path / "f.mcap"))) == 1


def test_the_writer_thread_survives_bad_messages_and_stops_cleanly_on_a_full_disk(tmp_path):
    from deploy.recording.recorder import Recorder
    cfg = {"vehicle": "v"}
    rec = Recorder(cfg, tmp_path / "r.mcap")
    rec.writer = FlightWriter(tmp_path / "r.mcap", {"vehicle": "v"})
    now = 10**18
    bad = [("gps", "sensors/gps", encode(Image(header=Header("v", 1, 1), data=np.zeros((2, 2, 3), np.uint8)))),
           ("gps", "sensors/gps", encode(GpsFix(header=Header("v", 2, -5), vel_ned=np.zeros(3)))),  # negative stamp
           ("image", "sensors/camera/image", encode(Image(header=Header("v", 3, 3),  # too wide for a JPEG
                                                          data=np.zeros((1, 70000, 3), np.uint8)))),
           ("gps", "sensors/gps", b"\xc1 not msgpack")]
    rec._q.extend((t, sfx, p, now) for t, sfx, p in bad)
    rec._stopping = True
    rec._run()  # returns when the queue is empty: nothing raised out of it
    assert rec.counts["written"] == 4 and rec.counts["invalid.gps"] == 2 and rec.counts["bad_stamp.gps"] == 1
    assert sum(v for k, v in rec.counts.items() if k.startswith("error.image.")) == 1
    assert [m.stamp_ns for m in raw_messages_of(rec)] == [1, 0, 3, 0]

    full = Recorder(cfg, "/dev/full")
    full.writer = FlightWriter("/dev/full", {"vehicle": "v"}, chunk_bytes=1000)
    frame = encode(Image(header=Header("v", 1, 1), data=np.full((200, 200, 3), 7, np.uint8)))
    full._q.extend(("image", "sensors/camera/image", frame, now) for _ in range(20))
    full._stopping = True
    full._run()
    assert full.failed.startswith("OSError") and full.counts["lost_after_failure.image"] >= 1
    assert full.stop()["failed"] == full.failed  # closing a file on a full disk raises nothing out of stop()


def raw_messages_of(rec):
    rec.writer.close()
    return list(raw_messages(rec.writer.base))

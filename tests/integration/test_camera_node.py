"""The camera node for real hardware: calibration files, a video replay through a real router into
the real perception service, sources that cannot start, and the live path's latest-frame policy."""
import functools
import http.server
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from common.camera import CalibrationError, Intrinsics, load_calibration
from common.messages import CameraInfo, FlowField, Header, Image, Mask
from deploy.stack.launcher import Stack
from services.vehicle_io.camera import Latest
from sim_bridge.camera import Camera
from sim_bridge.scene import load_scene
from sim_bridge.world import World
from tests.helpers import Tap, stack_config

ROOT = Path(__file__).resolve().parents[2]
SIM_CALIBRATION = ROOT / "services" / "vehicle_io" / "calibration" / "sim_320x240.yaml"
FRAMES = 30
LOSS = 3  # real-time streams drop under congestion (common.bus), here as with the sim's camera

ROS_YAML = """\
image_width: {w}
image_height: {h}
camera_name: test
camera_matrix: {{rows: 3, cols: 3, data: [{fx}, 0, {cx}, 0, {fy}, {cy}, 0, 0, 1]}}
distortion_model: plumb_bob
distortion_coefficients: {{rows: 1, cols: 5, data: [{d}]}}
"""

OPENCV_YAML = """\
%YAML:1.0
---
image_width: {w}
image_height: {h}
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ {fx}, 0., {cx}, 0., {fy}, {cy}, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ {d} ]
"""


def write_calibration(path: Path, template: str, w, h, fx, fy, cx, cy, d=(0, 0, 0, 0, 0)) -> Path:
    path.write_text(template.format(w=w, h=h, fx=fx, fy=fy, cx=cx, cy=cy, d=", ".join(map(str, d))))
    return path


def test_calibration_files_ros_and_opencv_agree_and_the_shipped_one_is_the_sim_camera(tmp_path):
    args = (640, 480, 410.5, 409.0, 322.25, 238.75, (-0.1, 0.02, 0.001, -0.002, 0.0))
    ros = load_calibration(write_calibration(tmp_path / "ros.yaml", ROS_YAML, *args))
    ocv = load_calibration(write_calibration(tmp_path / "ocv.yml", OPENCV_YAML, *args))
    assert ros[0] == ocv[0] == Intrinsics(640, 480, 410.5, 409.0, 322.75, 239.25)  # + half a pixel
    assert np.array_equal(ros[1], ocv[1]) and ros[1].tolist() == [-0.1, 0.02, 0.001, -0.002, 0.0]
    assert ros[2] == ocv[2] == (640, 480)

    intr, dist, size = load_calibration(SIM_CALIBRATION)
    sim = Intrinsics.from_hfov(320, 240, 90.0)
    assert size == (320, 240) and not dist.any()
    assert (intr.w, intr.h) == (sim.w, sim.h)
    assert np.allclose([intr.fx, intr.fy, intr.cx, intr.cy], [sim.fx, sim.fy, sim.cx, sim.cy], atol=1e-9)

    (tmp_path / "fisheye.yaml").write_text(
        (tmp_path / "ros.yaml").read_text().replace("plumb_bob", "equidistant"))
    for bad, why in (("missing.yaml", "No such file"), ("fisheye.yaml", "equidistant")):
        with pytest.raises(CalibrationError, match=why):
            load_calibration(tmp_path / bad)


def _render_head_on(n: int) -> list[np.ndarray]:
    """The sim's camera flying forward along the start heading of head_on, 0.5 m per frame."""
    scene = load_scene(ROOT / "scenes" / "head_on.yaml")
    cam = Camera(Intrinsics.from_hfov(320, 240, 90.0))
    start, yaw = np.array(scene.start.position, float), scene.start.yaw_rad
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    with World(scene) as world:
        return [cam.render(world, start + 0.5 * k * heading, yaw)[0] for k in range(n)]


def _write_video(path: Path, frames_rgb, size=None) -> Path:
    h, w = frames_rgb[0].shape[:2]
    size = size or (w, h)
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, size)
    assert out.isOpened(), "this OpenCV cannot write MJPG .avi"
    for rgb in frames_rgb:
        out.write(cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), size, interpolation=cv2.INTER_LINEAR))
    out.release()
    return path


@pytest.fixture(scope="module")
def frames():
    return _render_head_on(FRAMES)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """Router + the real perception service with the learned mask (no simulator anywhere)."""
    cfg = stack_config("realtime")
    cfg["perception"]["mask_backend"] = "learned"
    cfg["camera"]["mount"] = "gimbal"  # a video, no autopilot: no attitude to rectify a body camera by
    with Stack(cfg, ROOT / "scenes" / "head_on.yaml", tmp_path_factory.mktemp("stack"),
               services=("perception",)) as s:
        yield s


def _camera(stack, *args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "services.vehicle_io.camera", *map(str, args)],
                            env=stack._env("camera"), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def _taps(stack) -> dict[str, Tap]:
    topics = {"image": Image, "camera_info": CameraInfo, "clock": Header, "mask": Mask, "flow": FlowField}
    return {t: Tap(stack.session, stack.cfg["vehicle"], t, cls) for t, cls in topics.items()}


def _msgs(tap: Tap) -> list:
    return [m for _, m in tap.poll()]


def _rejected(stack) -> dict:
    counters = stack.stats()["perception"]["counters"]
    return {k: v for k, v in counters.items() if k.startswith("rejected.")}


def test_a_video_replay_drives_perception_like_the_sim_camera(stack, frames, tmp_path):
    video = _write_video(tmp_path / "head_on.avi", frames)
    taps = _taps(stack)
    proc = _camera(stack, "--source", video, "--calibration", SIM_CALIBRATION, "--rate", 10)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert f"end of {video} after {FRAMES} frames" in err and "Traceback" not in err

    assert f"'published': {FRAMES}}}" in err and f"'sent.image': {FRAMES}," in err
    images = _msgs(taps["image"])
    seqs = [m.header.seq for m in images]
    assert seqs == sorted(set(seqs)) and set(seqs) <= set(range(FRAMES)) and len(seqs) >= FRAMES - LOSS, seqs
    stamps = {m.header.seq: m.header.stamp_ns for m in images}
    assert abs(stamps[seqs[0]] - time.time_ns()) < 60e9  # wall time
    period_s = np.diff([stamps[k] for k in seqs]) / np.diff(seqs) * 1e-9
    assert 0.07 < float(np.median(period_s)) < 0.13  # a replay at --rate, not as fast as the file reads
    for m in images:
        assert m.data.shape == (240, 320, 3) and m.data.dtype == np.uint8
    # RGB as the sim renders it (a channel swap would turn the blue sky orange), up to JPEG's loss
    assert np.abs(images[-1].data.astype(int) - frames[seqs[-1]]).mean() < 4.0

    clock = _msgs(taps["clock"])
    assert len(clock) >= FRAMES - LOSS and all(c.frame_id == "camera_node" for c in clock)
    assert all(c.stamp_ns == stamps[c.seq] for c in clock if c.seq in stamps)
    infos = _msgs(taps["camera_info"])
    assert len(infos) >= FRAMES - LOSS and all(i.header.stamp_ns == stamps[i.header.seq] for i in infos
                                            if i.header.seq in stamps)
    assert {(i.width, i.height, i.fx, i.fy, i.cx, i.cy) for i in infos} == {(320, 240, 160.0, 160.0, 160.0, 120.0)}

    # perception answers in its own time: wait for the last frame it received to come out
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not any(m.header.seq == seqs[-1] for m in _msgs(taps["mask"])):
        time.sleep(0.2)
    mine = lambda m: stamps.get(m.header.seq) == m.header.stamp_ns  # noqa: E731 (not a late one of another test)
    masks, flows = [m for m in _msgs(taps["mask"]) if mine(m)], [f for f in _msgs(taps["flow"]) if mine(f)]
    assert len(masks) >= FRAMES // 2 and len(flows) >= FRAMES // 2, (len(masks), len(flows))
    assert {m.source for m in masks} == {"learned"} and all(m.data.shape == (240, 320) for m in masks)
    # flow from an earlier frame of this replay (known by its stamp): all but perception's first and
    # those whose earlier image our tap lost
    chained = [f for f in flows if f.prev_seq in stamps
               and abs(f.dt_s - (stamps[f.header.seq] - stamps[f.prev_seq]) * 1e-9) < 1e-6]
    assert all(f.prev_seq < f.header.seq for f in flows if f.prev_seq in stamps)
    assert len(chained) >= len(flows) - 1 - LOSS
    assert sum(f.prev_seq == f.header.seq - 1 for f in chained) >= len(chained) // 2
    # the tower ahead is the Building of Concern, in the middle of the frame
    last = masks[-1].probabilities()
    assert last[80:160, 130:190].mean() > 0.5 > last[:, :40].mean()
    assert _rejected(stack) == {}


def test_another_size_is_undistorted_resized_and_its_intrinsics_scaled(stack, frames, tmp_path):
    video = _write_video(tmp_path / "vga.avi", frames[:10], size=(640, 480))
    # calibrated at 1280x960 (another mode of the same sensor), with some barrel distortion
    calib = write_calibration(tmp_path / "vga.yaml", ROS_YAML, 1280, 960, 800.0, 800.0, 639.5, 479.5,
                              (-0.05, 0.01, 0.0, 0.0, 0.0))
    taps = _taps(stack)
    proc = _camera(stack, "--source", video, "--calibration", calib, "--rate", 20)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "calibration is for 1280x960, the source gives 640x480: scaled to it" in err
    assert "'published': 10}" in err and "'sent.image': 10," in err
    images = _msgs(taps["image"])
    assert len(images) >= 10 - LOSS and all(m.data.shape == (240, 320, 3) for m in images)
    infos = _msgs(taps["camera_info"])
    assert {(i.width, i.height, i.fx, i.fy, i.cx, i.cy) for i in infos} == {(320, 240, 200.0, 200.0, 160.0, 120.0)}
    # undistortion moves the edges and leaves the centre
    plain = cv2.resize(frames[images[-1].header.seq], (320, 240), interpolation=cv2.INTER_AREA).astype(int)
    diff = np.abs(images[-1].data.astype(int) - plain).mean(axis=2)
    assert diff[100:140, 140:180].mean() < 6.0 < diff[:, :20].mean()
    time.sleep(1.0)
    assert _rejected(stack) == {}


def _no_gstreamer() -> bool:
    return not re.search(r"GStreamer:\s*YES", cv2.getBuildInformation())


@pytest.mark.parametrize("source, calibration, message", [
    ("/nonexistent/video.avi", SIM_CALIBRATION, "source '/nonexistent/video.avi': no such file or device"),
    (str(ROOT / "README.md"), SIM_CALIBRATION, "cannot be opened"),
    ("videotestsrc ! appsink", SIM_CALIBRATION, "built without GStreamer"),
    ("0", ROOT / "README.md", "calibration " + str(ROOT / "README.md")),
])
def test_a_source_or_calibration_that_cannot_start_ends_with_a_clear_message(stack, source, calibration, message):
    if "GStreamer" in message and not _no_gstreamer():
        pytest.skip("this OpenCV has GStreamer")
    proc = _camera(stack, "--source", source, "--calibration", calibration)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode not in (0, None)
    assert message in err and "Traceback" not in err, err


def test_latest_keeps_the_newest_frame_and_counts_the_ones_it_overwrote():
    box = Latest()
    assert box.take() is None
    assert box.put(1) is False and box.put(2) is True and box.put(3) is True
    assert box.take() == 3 and box.take() is None
    assert box.put(4) is False and box.take() == 4
    assert box.dropped == 2


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def test_a_live_stream_publishes_the_newest_frame_and_reopens_when_it_ends(stack, frames, tmp_path):
    """An http:// source is live: the reader takes the whole file in a burst, the publisher sends its
    newest frame and drops the rest, then the stream ends and the node reopens it, again and again."""
    _write_video(tmp_path / "live.avi", frames)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_QuietHandler,
                                                                                 directory=str(tmp_path)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    taps = _taps(stack)
    proc = _camera(stack, "--source", f"http://127.0.0.1:{server.server_port}/live.avi", "--rate", 10)
    try:
        counters = {}
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and counters.get("reopens", 0) < 2:
            time.sleep(0.5)
            counters = stack.stats().get("camera", {}).get("counters", {})
        assert counters.get("reopens", 0) >= 2 and counters["read_failures"] >= 2, counters
        assert counters["dropped"] >= FRAMES and counters["published"] >= 2, counters
        assert proc.poll() is None, "the node must outlive its source"
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
        server.shutdown()
    assert proc.returncode == 0 and "Traceback" not in err, err
    seqs = [m.header.seq for m in _msgs(taps["image"])]
    # numbered without gaps; the tap may miss frame 0 (published before the new session saw the
    # tap's subscription: seen once as [1, 2] in a full `make test`)
    assert len(seqs) >= 2 and seqs == list(range(seqs[0], seqs[0] + len(seqs))) and seqs[0] <= 1, seqs

"""Camera node for real hardware: any OpenCV source -> Image, CameraInfo and a clock tick per frame.

    python -m services.vehicle_io.camera --timing realtime --source 0 --calibration cam.yaml

--source: a USB index (0), a device or video file path, an rtsp:// or http:// URL, or a GStreamer
pipeline (anything with "!"). The pip wheel (opencv-python-headless) has FFMPEG but no GStreamer:
CSI cameras on a Jetson need the system OpenCV built with GStreamer (JetPack's python3-opencv, in
a venv made with --system-site-packages and without the wheel); with the wheel a pipeline is
refused at start-up.

Frames go out as the sim's camera sends them (camera_info, clock, image; one seq, wall-time
stamps), undistorted, RGB, at config camera.width x camera.height, with the intrinsics of what is
published. A live source is read by a thread as fast as it delivers, so its buffer never goes
stale, and only the newest frame is published at --rate; one it lost to a newer frame counts as
dropped. A video file is a replay: every frame in order, one per period.
"""
from __future__ import annotations

import logging
import os
import re
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from common.camera import CalibrationError, Intrinsics, load_calibration
from common.messages import CameraInfo, Header, Image
from common.service import Service, StartupError, main

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CALIBRATION = "services/vehicle_io/calibration/sim_320x240.yaml"
RETRY_S = 1.0  # between reopen attempts of a live source that stopped
STALL_S = 2.0  # a live source silent this long is worth a warning
TO_RGB = {1: cv2.COLOR_GRAY2RGB, 3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGB}  # by channels: OpenCV gives BGR


class Latest:
    """One-frame mailbox between the reader thread and the publisher."""

    def __init__(self):
        self._lock = threading.Lock()
        self._item = None
        self.dropped = 0

    def put(self, item) -> bool:
        """Keep `item`; True when it replaced one nobody took (a dropped frame)."""
        with self._lock:
            lost = self._item is not None
            self.dropped += lost
            self._item = item
            return lost

    def take(self):
        with self._lock:
            item, self._item = self._item, None
            return item


def scaled(intr: Intrinsics, w: int, h: int) -> Intrinsics:
    # pixel centres at +0.5 (common.camera): resizing an image scales every coordinate alike
    sx, sy = w / intr.w, h / intr.h
    return Intrinsics(w=w, h=h, fx=intr.fx * sx, fy=intr.fy * sy, cx=intr.cx * sx, cy=intr.cy * sy)


def _resolve(path: str) -> str:
    p = Path(path)
    return str(p if p.is_absolute() or p.exists() else PROJECT_ROOT / p)


def _capture(source: str) -> cv2.VideoCapture:
    if "!" in source:
        return cv2.VideoCapture(source, cv2.CAP_GSTREAMER)
    return cv2.VideoCapture(int(source) if source.isdigit() else source)


def open_source(source: str) -> cv2.VideoCapture:
    if "!" in source:
        if not re.search(r"GStreamer:\s*YES", cv2.getBuildInformation()):
            raise StartupError(f"source {source!r} is a GStreamer pipeline, but this OpenCV ({cv2.__version__}) "
                               "is built without GStreamer (the pip wheel never has it): use the system OpenCV "
                               "built with GStreamer, e.g. JetPack's python3-opencv in a venv made with "
                               "--system-site-packages and without opencv-python-headless")
    elif not source.isdigit() and "://" not in source and not os.path.exists(source):
        raise StartupError(f"source {source!r}: no such file or device")
    cap = _capture(source)
    if not cap.isOpened():
        raise StartupError(f"source {source!r} cannot be opened")
    return cap


class CameraNode:
    def __init__(self, svc: Service, source: str, calibration: str, rate_hz: float | None, loop: bool):
        self.svc, self.source, self.loop = svc, source, loop
        log = svc.log
        rate_hz = 1.0 / float(svc.cfg["timing"]["frame_period_s"]) if rate_hz is None else rate_hz
        if not 0 < rate_hz <= 1000:
            raise StartupError(f"--rate {rate_hz} must be in (0, 1000] Hz")
        self.period = 1.0 / rate_hz
        cam = svc.cfg["camera"]
        self.out_size = (int(cam["width"]), int(cam["height"]))
        try:
            self.calib, self.dist, _ = load_calibration(_resolve(calibration))
        except CalibrationError as e:
            raise StartupError(str(e)) from None
        if svc.clock.lockstep:
            log.warning("timing.mode is lockstep, but a camera runs in real time: give every service --timing realtime")
        self.replay = os.path.isfile(source)  # a device node such as /dev/video0 is live
        self.cap = open_source(source)
        log.info("source %r (%s, %s): %dx%d at %.1f fps; publishing %dx%d at %.1f Hz; calibration %s",
                 source, self.cap.getBackendName(), "replay" + (", loop" if loop else "") if self.replay else "live",
                 self.cap.get(cv2.CAP_PROP_FRAME_WIDTH), self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT),
                 self.cap.get(cv2.CAP_PROP_FPS), *self.out_size, rate_hz, calibration)
        self.bus = svc.bus
        self.pubs = {t: svc.bus.stream(t) for t in ("camera_info", "clock", "image")}
        self.seq = 0
        self._geometry: dict[tuple[int, int], tuple] = {}  # source size -> (undistort maps, published intrinsics)
        self.next_t = time.monotonic()
        self.latest = Latest()
        self.last_frame_t = time.monotonic()
        self._stall_logged = False
        self._first = None
        if self.replay:
            self._first = self._read_file()
            if self._first is None:
                raise StartupError(f"source {source!r} opened but gave no frame (not a video?)")
        else:
            threading.Thread(target=self._reader, name="camera-reader", daemon=True).start()

    # reader side (live sources)

    def _reader(self) -> None:
        cap: cv2.VideoCapture | None = self.cap
        c, log = self.svc.counters, self.svc.log
        last_warning = 0.0
        while self.svc.running:
            try:
                ok, frame = cap.read() if cap is not None else (False, None)
            except cv2.error as e:  # a driver hiccup must not end the thread: treat it as a failed read
                log.warning("source %r: %s", self.source, e)
                ok = False
            if ok:
                if self.latest.put((time.time_ns(), frame)):
                    c.inc("dropped")
                continue
            if cap is not None:
                c.inc("read_failures")
                log.warning("source %r stopped delivering frames (%d times so far): reopening every %.0f s",
                            self.source, c.as_dict()["read_failures"], RETRY_S)
                cap.release()
            time.sleep(RETRY_S)
            cap = _capture(self.source)
            if cap.isOpened():
                c.inc("reopens")
                log.info("source %r reopened", self.source)
            else:
                cap.release()
                cap = None
                if time.monotonic() - last_warning > 30.0:
                    last_warning = time.monotonic()
                    log.warning("source %r still cannot be opened; retrying", self.source)

    # publisher side

    def _read_file(self):
        if self._first is not None:  # read at start-up to check the file; stamped when it is sent
            item, self._first = self._first, None
            return time.time_ns(), item[1]
        ok, frame = self.cap.read()
        if not ok and self.loop:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            self.svc.counters.inc("loops")
            ok, frame = self.cap.read()
        return (time.time_ns(), frame) if ok else None

    def _geometry_for(self, w: int, h: int) -> tuple:
        if (w, h) not in self._geometry:
            intr = self.calib
            if (intr.w, intr.h) != (w, h):
                # another mode of the same sensor; a different aspect ratio usually means a crop, not a scale
                odd = abs(intr.w * h - intr.h * w) > 0.01 * intr.w * h
                self.svc.log.log(logging.WARNING if odd else logging.INFO, "calibration is for %dx%d, the source "
                                 "gives %dx%d: scaled to it%s", intr.w, intr.h, w, h,
                                 " (another aspect ratio: recalibrate at this size)" if odd else "")
                intr = scaled(intr, w, h)
            maps = None
            if np.any(self.dist != 0):
                # cv2 puts pixel centres at integers, Intrinsics at +0.5
                k = np.array([[intr.fx, 0, intr.cx - 0.5], [0, intr.fy, intr.cy - 0.5], [0, 0, 1]])
                maps = cv2.initUndistortRectifyMap(k, self.dist, None, k, (w, h), cv2.CV_16SC2)
            self._geometry[(w, h)] = (maps, scaled(intr, *self.out_size))
        return self._geometry[(w, h)]

    def _publish(self, stamp_ns: int, frame: np.ndarray) -> None:
        h, w = frame.shape[:2]
        maps, intr = self._geometry_for(w, h)
        if maps is not None:
            map1, map2 = maps
            frame = cv2.remap(frame, map1, map2, cv2.INTER_LINEAR)
        if (w, h) != self.out_size:
            shrink = w > self.out_size[0]
            frame = cv2.resize(frame, self.out_size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
        rgb = cv2.cvtColor(frame, TO_RGB[1 if frame.ndim == 2 else frame.shape[2]])
        vid, k = self.bus.vehicle, self.seq
        hdr = Header(vid, k, stamp_ns, "camera")
        self.pubs["camera_info"].send(CameraInfo(header=hdr, width=intr.w, height=intr.h, fx=intr.fx, fy=intr.fy,
                                                 cx=intr.cx, cy=intr.cy))
        self.pubs["clock"].send(Header(vid, k, stamp_ns, "camera_node"))
        self.pubs["image"].send(Image(header=hdr, data=rgb))
        self.seq += 1
        self.svc.counters.inc("published")

    def step(self) -> bool:
        now = time.monotonic()
        if now < self.next_t:
            self.bus.wait(self.next_t - now)  # a stop sets the bus's wake event: no sleeping through it
            return True
        # a late tick is not made up for with a burst
        self.next_t = max(self.next_t + self.period, now)
        item = self._read_file() if self.replay else self.latest.take()
        if item is None and self.replay:
            self.svc.log.info("end of %s after %d frames", self.source, self.seq)
            self.svc.running = False
            return True
        if item is None:
            if now - self.last_frame_t > STALL_S and not self._stall_logged:
                self._stall_logged = True
                self.svc.log.warning("no frame from %r for %.1f s", self.source, now - self.last_frame_t)
            return True
        self.last_frame_t, self._stall_logged = now, False
        t0 = time.perf_counter()
        self._publish(*item)
        self.svc.counters.time_ms("publish", (time.perf_counter() - t0) * 1e3)
        return True


def _options(p):
    p.add_argument("--source", default="0", help="USB index, device or video file path, rtsp:// or http:// URL, "
                   "or a GStreamer pipeline (needs OpenCV with GStreamer) (default: 0)")
    p.add_argument("--calibration", default=DEFAULT_CALIBRATION, help="ROS camera_calibration YAML or OpenCV "
                   f"FileStorage YAML/XML (default: {DEFAULT_CALIBRATION}, the simulator's camera)")
    p.add_argument("--rate", type=float, help="frames per second published (default: 1 / timing.frame_period_s)")
    p.add_argument("--loop", action="store_true", help="replay a video file forever instead of stopping at its end")


def _make(svc, args):
    return CameraNode(svc, args.source, args.calibration, args.rate, args.loop)


if __name__ == "__main__":
    main("camera", "services.vehicle_io.camera", "camera: an OpenCV source (USB, CSI through GStreamer, RTSP, "
         "video file) -> sensors/camera/{image,info} and sensors/clock at a set rate, latest frame only, "
         "undistorted and resized to config camera.width x camera.height.", _make, extra=_options)

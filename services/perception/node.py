"""Perception shell: camera frame in -> optical flow and Building-of-Concern mask out.

A body-mounted camera's frame is first warped to a level view by the attitude at the instant it
shows (rectify.py): the frame's own sample when its source sends one (the sim's, waited for as the
truth is in lockstep), else the sample at or before its exposure (Image.exposure_ns; its stamp when
the source gives none) carried to it by the rates (common/samples.py). The flow's interval is the
two views' too. A frame without an attitude to rectify it
by is refused (counted `rejected.attitude_missing`): control then sees its inputs go stale and hovers.

Flow and mask are computed at the same time, the mask on a worker thread (OpenCV and the
network runtime both release the GIL), and each is published as soon as it is ready: control
needs both, so the frame's latency is the slower of the two, not their sum. Frames that arrive
while one is being worked on are not queued: the newest waits in a one-sample inbox, and the
ones it replaced are counted (`dropped.image`).
"""
from __future__ import annotations

import collections
import concurrent.futures
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from common.camera import Intrinsics
from common.clock import exposure_problem
from common.messages import (
    Attitude,
    DecodeError,
    FlowField,
    Header,
    Image,
    LabelImage,
    Mask,
    Odometry,
    SceneInfo,
    decode,
    half,
)
from common.samples import History, attitude_for_view, keeps_pace
from common.service import Service, StartupError
from services.perception.flow import FlowEstimator
from services.perception.masks import OracleMask
from services.perception.rectify import Rectifier
from services.perception.track import MaskTracker

TRUTH_KEEP = 32
ATTITUDE_WAIT_S = 0.02  # real time: how long a frame waits for its own attitude sample, when one is coming
ATTITUDE_MAX_AGE_S = 0.2  # an attitude older than this at the frame's stamp does not rectify it
MASK_BACKENDS = ("oracle", "learned")
INFERENCE = ("onnx", "torch")
PROJECT_ROOT = Path(__file__).resolve().parents[2]


def model_path(path: str) -> Path:
    """A relative model path is tried from the working directory, then from the project root
    (where the shipped checkpoint lives), so services started anywhere find it."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    return PROJECT_ROOT / p


def fetch_scene(svc: Service, timeout_s: float = 30.0) -> SceneInfo:
    """Ask the simulator for the scene's buildings (the oracle only); retry until it answers."""
    deadline = time.monotonic() + timeout_s
    while svc.running and time.monotonic() < deadline:
        for reply in svc.bus.ask("scene", 1.0):
            if reply.ok is not None:
                try:
                    return decode(reply.ok.payload.to_bytes(), SceneInfo)
                except DecodeError as e:
                    svc.counters.reject("scene", str(e))
        time.sleep(0.2)
    raise RuntimeError("no simulator answered the scene query: the oracle mask needs sim_bridge")


class Perception:
    def __init__(self, svc: Service):
        self.svc = svc
        pc = svc.cfg["perception"]
        bus = svc.bus
        self.images = bus.latest("image", Image)
        self.odometry = bus.queue("odometry", Odometry, 16)
        self.labels = bus.queue("labels", LabelImage, 16)
        self.mask_pub = bus.stream("mask")
        self.flow_pub = bus.stream("flow")
        cv2.setNumThreads(int(pc["threads"]))
        self.flow = FlowEstimator(pc["flow_preset"], float(pc["flow_scale"]))
        if pc["mask_backend"] not in MASK_BACKENDS:
            raise ValueError(f"unknown mask backend {pc['mask_backend']!r} (available: {', '.join(MASK_BACKENDS)})")
        self.learned: Any = None  # a saliency backend (torch or ONNX), imported only when used
        if pc["mask_backend"] == "learned":
            if pc["inference"] not in INFERENCE:
                raise StartupError(f"unknown perception.inference {pc['inference']!r} "
                                   f"(available: {', '.join(INFERENCE)})")
            from services.perception.saliency.backend import load_backend  # the runtime only when it is used
            self.learned = load_backend(model_path(pc["model_path"]), pc["inference"], int(pc["saliency_threads"]))
            svc.log.info("learned mask from %s on %s (input %s)", pc["model_path"], pc["inference"], self.learned.size)
        # perception.concurrent false: mask after flow on one thread (the measured alternative)
        self._worker = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="mask") if pc["concurrent"] else None
        cam = svc.cfg["camera"]
        self.shape = (int(cam["height"]), int(cam["width"]))
        intr = Intrinsics.from_hfov(int(cam["width"]), int(cam["height"]), float(cam["hfov_deg"]))
        self.rectifier = Rectifier(intr, np.radians(float(cam["tilt_deg"])))
        self._new_episode()
        # lockstep: the sim waits for us anyway, so a slow machine must not turn into missing masks
        self.truth_wait_s = svc.cfg["sim"]["lockstep_timeout_s"] if svc.clock.lockstep else 0.1
        # the attitude matters when the camera tilts with the body; a fixed tilt needs no sample
        self.needs_attitude = bool(pc["rectify"]) and cam["mount"] == "body"
        self.rectify = bool(pc["rectify"])
        self.attitude_sub = bus.queue("attitude", Attitude, 32)
        self.attitudes = History(64)
        self._frame_stamps: collections.deque = collections.deque(maxlen=2)
        self.flow_decimate = int(pc["flow_decimate"])
        if self.flow_decimate < 1 or self.shape[0] % self.flow_decimate or self.shape[1] % self.flow_decimate:
            raise StartupError(f"perception.flow_decimate must be a whole divisor of the camera size {self.shape}, "
                             f"got {pc['flow_decimate']!r}")

    def _new_episode(self) -> None:
        pc = self.svc.cfg["perception"]
        self._truth: dict[str, dict[int, object]] = {"odometry": {}, "labels": {}}
        self._prev: Image | None = None
        self._prev_valid: np.ndarray | None = None
        self.flow.reset()
        self.masker: Any
        self.tracker: MaskTracker | None
        if self.learned is not None:  # needs no truth, and so no simulator
            self.masker = self.learned
            self.tracker = MaskTracker()
            return
        self.tracker = None
        scene = fetch_scene(self.svc)
        self.svc.log.info("oracle mask on scene %r (%d buildings)", scene.name, len(scene.buildings))
        self.masker = OracleMask(scene.buildings, pc["corridor_half_width_m"], pc["corridor_half_height_m"],
                                 pc["corridor_range_m"], hold_area=pc["hold_area"], flank_m=pc["flank_m"],
                                 camera=self.rectifier.intr)

    def reset(self, payload: dict) -> None:
        for sub in (self.images, self.odometry, self.labels, self.attitude_sub):
            sub.drain()
        self.attitudes, self._frame_stamps = History(64), collections.deque(maxlen=2)
        self._new_episode()  # the sim has reloaded before the launcher asks us: its scene answers now

    def _drain_truth(self) -> None:
        for name, sub in (("odometry", self.odometry), ("labels", self.labels)):
            store = self._truth[name]
            for m in sub.drain():
                store[m.header.seq] = m
            for k in sorted(store)[:-TRUTH_KEEP]:  # bounded: frames that never come are forgotten
                del store[k]

    def _truth_for(self, seq: int):
        """Odometry and labels of frame `seq`; they are published just before its image."""
        deadline = time.monotonic() + self.truth_wait_s
        while True:
            self._drain_truth()
            odo, lab = self._truth["odometry"].get(seq), self._truth["labels"].get(seq)
            if odo is not None and lab is not None:
                for store in self._truth.values():
                    for k in [k for k in store if k <= seq]:
                        del store[k]
                return odo, lab
            if time.monotonic() > deadline or not self.svc.running:
                return None, None
            self.svc.bus.wait_until(deadline)

    def _drain_attitude(self) -> None:
        for m in self.attitude_sub.drain():
            self.attitudes.add(m)

    def _attitude_for(self, img: Image) -> Attitude | None:
        """The attitude the frame's view was taken at (common.samples.attitude_for_view). The sim
        sends a frame's own sample ahead of its image; wait for one known to be coming all the same
        (control's rule, common.samples.keeps_pace), never for a newer one: in lockstep as long as
        the sim waits, in real time ATTITUDE_WAIT_S."""
        stamp_ns = img.header.stamp_ns

        def coming() -> bool:
            m = self.attitudes.newest()
            if m is None:
                return self._prev is None
            return m.header.stamp_ns < img.shown_ns and keeps_pace(self.attitudes, self._frame_stamps)
        # real time too: the frame's own sample, sent just before its image, arrives after it one frame
        # in ten (express streams keep no order between topics), and one carried forward from the
        # frame before misses a 30 deg/s pitch by a degree and a half: pixels of false flow
        deadline = time.monotonic() + (self.truth_wait_s if self.svc.clock.lockstep else ATTITUDE_WAIT_S)
        while coming() and time.monotonic() < deadline and self.svc.running:
            self.svc.bus.wait_until(deadline)
            self._drain_attitude()
        att, carried = attitude_for_view(self.attitudes, stamp_ns, img.shown_ns, ATTITUDE_MAX_AGE_S)
        if carried:  # how often a frame was not rectified by a sample of its own instant
            self.svc.counters.inc("attitude_carried")
        return att

    def _homography(self, img: Image) -> tuple[bool, np.ndarray | None]:
        """(usable, the level view's homography or None for the identity)."""
        if not self.rectify:
            return True, None
        if not self.needs_attitude:
            return True, self.rectifier.homography(0.0, 0.0)
        att = self._attitude_for(img)
        if att is None:
            self.svc.counters.reject("attitude_missing", f"frame {img.header.seq}: no attitude at or less than "
                                     f"{ATTITUDE_MAX_AGE_S:g} s before its stamp to rectify it by")
            return False, None
        return True, self.rectifier.homography(att.roll_rad, att.pitch_rad)

    def step(self) -> bool:
        img = self.images.poll()
        self._drain_truth()  # take truth off the wire now, so its latency is not our compute time
        self._drain_attitude()
        if img is None:
            return False
        self.svc.took_input()  # health: a frame that never comes of it is a stall
        if img.data.shape[:2] != self.shape:
            self.svc.counters.reject("image_size", f"frame {img.header.seq} is {img.data.shape[:2]}, camera is "
                                     f"{self.shape} (config camera.width/height)")
            return True
        why = exposure_problem(img.header.stamp_ns, img.shown_ns)
        if why:
            self.svc.counters.reject("exposure", f"frame {img.header.seq}: {why}")
            return True
        self.svc.clock.observe(img.header.stamp_ns)
        usable, H = self._homography(img)
        if not usable:
            return True
        t0 = time.perf_counter()
        rgb, seq = self.rectifier.warp(img.data, H), img.header.seq
        valid = self.rectifier.valid(H)
        if H is not None:
            self.svc.counters.time_ms("rectify", (time.perf_counter() - t0) * 1e3)
        truth: tuple | None = (None, None, None)
        if self.masker.needs_truth:
            odo, lab = self._truth_for(seq)
            if odo is None:
                self.svc.counters.reject("truth_missing", f"no odometry/labels for frame {seq}")
                truth = None  # no mask: control sees it go stale and hovers
            else:
                truth = (odo.position_enu, odo.yaw_enu_rad, self.rectifier.warp(lab.data, H, nearest=True))
        mask_job = None
        if truth is not None and self._worker is not None:
            mask_job = self._worker.submit(self._timed_mask, rgb, truth)
        t0 = time.perf_counter()
        flow = self.flow(rgb)
        prev, prev_valid = self._prev, self._prev_valid
        self._prev, self._prev_valid = img, valid
        self._frame_stamps.append(img.shown_ns)  # a source keeping pace samples the views' instants
        if flow is None:
            flow, prev_seq, dt = np.zeros(rgb.shape[:2] + (2,), np.float32), -1, 0.0
        else:
            assert prev is not None  # a flow needs a previous frame
            prev_seq, dt = prev.header.seq, (img.shown_ns - prev.shown_ns) * 1e-9  # the views' interval
            seen = valid if prev_valid is None else prev_valid if valid is None else valid & prev_valid
            if seen is not None:  # replicated border pixels move with nothing: no flow there
                flow[~seen] = 0.0
        self.svc.counters.time_ms("flow", (time.perf_counter() - t0) * 1e3)
        hdr = Header(self.svc.bus.vehicle, seq, img.header.stamp_ns, "camera")
        self.flow_pub.send(FlowField(header=hdr, data=half(self._decimated(flow)), prev_seq=prev_seq, dt_s=dt,
                                      exposure_ns=img.exposure_ns))
        self.svc.counters.trace("flow", seq)
        if truth is None:
            return True
        mask, dist, track = mask_job.result() if mask_job is not None else self._timed_mask(rgb, truth)
        if valid is not None:  # what the camera did not see is no building of concern
            mask = np.where(valid, mask, 0).astype(mask.dtype)
        if track is None and self.tracker is not None:  # the network names no building: overlap does
            track = self.tracker.update(mask, flow if prev_seq >= 0 else None)
        self.mask_pub.send(Mask(header=hdr, data=mask, source=self.masker.source, boc_distance_m=dist,
                                track_id=track))
        self.svc.counters.trace("mask", seq)
        self.svc.counters.inc("frames")
        self.svc.made_frame()
        return True

    def _decimated(self, flow: np.ndarray) -> np.ndarray:
        """perception.flow_decimate k: the field averaged over k x k blocks (camera pixels per frame),
        k^2 times smaller on the wire; control repeats each value over its block."""
        k = self.flow_decimate
        if k == 1:
            return flow
        h, w = flow.shape[:2]
        return cv2.resize(flow, (w // k, h // k), interpolation=cv2.INTER_AREA)

    def _timed_mask(self, rgb, truth):
        t0 = time.perf_counter()
        out = self.masker(rgb, *truth)
        self.svc.counters.time_ms("mask", (time.perf_counter() - t0) * 1e3)
        return out

    def close(self) -> None:
        if self._worker is not None:
            self._worker.shutdown(wait=True)

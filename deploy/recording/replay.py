"""Put a recording's wire messages back on Zenoh, so a recorded flight drives the services again.

Two pacings:
- real time (`rate`): each message at its recorded receive time, scaled by 1/rate. Services in real
  time refuse stale stamps, so every header stamp is moved by the time since recording
  (`restamp`): the stamp keeps its recorded age at the moment it is sent again.
- lockstep: as fast as control answers. Before the first message of each camera frame after the
  first, wait for the command answering the frame before it (`answers_seq`), as the sim does; stamps stay as
  recorded, so a deterministic service gives the same answers bit for bit. The messages go out in
  the order the sim published them (`in_frame_order`), not the order the recorder received them.
What may be replayed is the world's side only (REPLAYABLE: sensors, sim truth, perception's output,
the goal): never a command, a setpoint, an engage request or a launcher event, so no recording can fly
or arm a vehicle. A channel that is not one of ours is skipped and counted, and so is a message that
is not msgpack (kept in the file as it came).
In lockstep the answer is heard on control/command, or, when the access control lets the replaying
identity (sim_bridge) hear only setpoints, on vehicle_io/setpoint (vehicle_io running, as with the sim).
"""
from __future__ import annotations

import collections
import heapq
import struct
import threading
import time
from pathlib import Path

import msgpack
import zenoh

from common import keys, topics
from common.messages import DecodeError, VelocityCommand, decode
from deploy.recording.reading import raw_messages

IMAGE = topics.TOPICS["image"].key
# the sim sends a frame's GPS and attitude ahead of its image (perception rectifies the image by it)
AHEAD = {topics.TOPICS[t].key for t in ("gps", "gps_raw", "attitude")}
REPLAYABLE = ("image", "camera_info", "gps", "attitude", "stereo_depth", "clock", "vehicle_state", "odometry",
              "depth", "labels", "mask", "flow", "goal")


WALL_CLOCK_NS = 86_400 * 10**9  # a stamp within a day of its receive time is wall time; else sim time
REORDER_NS = 2 * 10**9  # lockstep: how far (sim time) a message can be received after its frame and be put back


def _sim_stamped(m) -> bool:
    """Stamped in sim time (a lockstep frame's), not in the wall time it was received at."""
    return abs(m.log_ns - m.stamp_ns) >= WALL_CLOCK_NS


def in_frame_order(messages, window_ns: int = REORDER_NS):
    """A lockstep recording's messages as the sim published them: by stamp; within a frame its GPS
    and attitude, then its image, then the rest in receive order. The recorder logs a message when its
    Zenoh callback runs, and a callback that stalls logs a burst (one recording: frame 62's GPS after
    frame 63's image). Replayed in that order, frame 62's GPS waits behind the answer to 62, which
    control cannot give without it: a 30 s stall, then an answer from other inputs than the flight's.
    Every message of a lockstep frame carries the frame's sim-time stamp, so a heap on it restores the
    order; a message leaves it once the file is window_ns of stamps past it. A wall-time stamped
    message (not the sim's) passes at once."""
    heap: list = []
    newest = None
    for i, m in enumerate(messages):
        if not _sim_stamped(m):
            yield m
            continue
        rank = 0 if m.suffix in AHEAD else 1 if m.suffix == IMAGE else 2
        heapq.heappush(heap, (m.stamp_ns, rank, i, m))
        newest = m.stamp_ns if newest is None else max(newest, m.stamp_ns)
        while heap and newest - heap[0][0] > window_ns:
            yield heapq.heappop(heap)[-1]
    while heap:
        yield heapq.heappop(heap)[-1]


def restamped(payload: bytes, log_ns: int, now_ns: int) -> bytes:
    """The same message (a re-encode of the same map) with its header stamp as old now as it was when
    recorded; a sim-time stamp (a lockstep recording) becomes now."""
    try:
        raw = msgpack.unpackb(payload, raw=False)
    except Exception:  # not msgpack: sent as it was recorded, the services count it as garbage
        return payload
    h = raw.get("header", raw) if isinstance(raw, dict) else None
    if not (isinstance(h, dict) and isinstance(h.get("stamp_ns"), int) and h["stamp_ns"] > 0):
        return payload
    age = log_ns - h["stamp_ns"]
    h["stamp_ns"] = now_ns - (age if abs(age) < WALL_CLOCK_NS else 0)
    return msgpack.packb(raw, use_bin_type=True)


class Replayer:
    def __init__(self, session: zenoh.Session, vehicle: str, path: str | Path, patterns: list[str] | None = None,
                 rate: float | None = 1.0, answer_timeout_s: float = 10.0, stop: threading.Event | None = None):
        """rate None: lockstep."""
        self.session, self.vehicle, self.path = session, vehicle, path
        self.patterns = patterns or ["sensors/*"]
        self.rate, self.answer_timeout_s = rate, answer_timeout_s
        self.stop = stop or threading.Event()
        self.counts: collections.Counter = collections.Counter()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._answered = -1
        self._cv = threading.Condition()

    def _publisher(self, suffix: str) -> zenoh.Publisher:
        pub = self._pubs.get(suffix)
        if pub is None:
            cc = zenoh.CongestionControl.BLOCK if self.rate is None else zenoh.CongestionControl.DROP
            pub = self._pubs[suffix] = self.session.declare_publisher(f"{keys.ROOT}/{self.vehicle}/{suffix}",
                                                                      congestion_control=cc, express=True)
        return pub

    def _on_command(self, sample) -> None:
        try:
            cmd = decode(sample.payload.to_bytes(), VelocityCommand)
        except DecodeError:
            return
        with self._cv:
            self._answered = max(self._answered, cmd.answers_seq)
            self._cv.notify_all()

    def _await_answer(self, seq: int) -> bool:
        deadline = time.monotonic() + self.answer_timeout_s
        with self._cv:
            while self._answered < seq and not self.stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(min(left, 0.1))
        return True

    def run(self) -> dict:
        """Replay the file once; returns the counts (sent.<topic>, skipped, unanswered)."""
        subs = [self.session.declare_subscriber(keys.key(self.vehicle, t), self._on_command)
                for t in ("command", "setpoint")] if self.rate is None else []
        t0 = first = None
        last_frame = frame_stamp = None  # the last image sent, and its stamp
        awaited = True  # the answer to last_frame heard (or given up on)
        try:
            messages = raw_messages(self.path, self.patterns)
            for m in in_frame_order(messages) if self.rate is None else messages:
                if self.stop.is_set():
                    break
                topic = topics.BY_KEY.get(m.suffix)
                if topic not in REPLAYABLE:
                    self.counts[f"skipped.{topic or 'foreign'}"] += 1
                    continue
                payload = m.payload
                if self.rate is None:
                    # the next frame's first message (its GPS, or an estimate sample between frames)
                    # goes out once the last frame is answered, as the sim sends it
                    if not awaited and (m.suffix == IMAGE or _sim_stamped(m) and m.stamp_ns > frame_stamp):
                        awaited = True
                        if not self._await_answer(last_frame):
                            self.counts["unanswered"] += 1
                    if m.suffix == IMAGE:
                        seq = _seq_of(payload)
                        if seq is None:
                            self.counts["skipped.garbage"] += 1
                            continue
                        last_frame, frame_stamp, awaited = seq, m.stamp_ns, False
                else:
                    if first is None:
                        t0, first = time.monotonic(), m.log_ns
                    due = t0 + (m.log_ns - first) * 1e-9 / self.rate
                    while (left := due - time.monotonic()) > 0 and not self.stop.is_set():
                        time.sleep(min(left, 0.05))
                    payload = restamped(payload, m.log_ns, time.time_ns())
                self._publisher(m.suffix).put(payload, attachment=struct.pack("<q", time.time_ns()))
                self.counts[f"sent.{topic}"] += 1
            if self.rate is None and not awaited and not self._await_answer(last_frame):
                self.counts["unanswered"] += 1
        finally:
            for sub in subs:
                sub.undeclare()
            for p in self._pubs.values():
                p.undeclare()
            self._pubs.clear()
        return dict(self.counts)


def _seq_of(payload: bytes) -> int | None:
    """The camera frame's sequence number, or None for a payload that is not a frame."""
    try:
        return int(msgpack.unpackb(payload, raw=False)["header"]["seq"])
    except Exception:
        return None

"""Record one vehicle's Zenoh traffic into MCAP (mcap_file.py) without ever slowing the flight.

Zenoh's callback only appends the sample to a queue bounded in bytes and returns; a thread of ours
writes. When the writer falls behind by more than `queue_bytes`, new samples are dropped and
counted per topic (`dropped.<topic>` in the file's `recorder` metadata), like any latest-value
observer: the publishers never wait for us. It subscribes to each of our keys (common/topics.py
TOPICS) by name, not to a wildcard: the router's access control allows the `recorder` role (and the
operator) exactly those, and a peer cannot grow the file with names we do not know.
"""
from __future__ import annotations

import collections
import contextlib
import fnmatch
import functools
import threading
import time
from pathlib import Path

import msgpack

from common import keys, topics
from common.bus import open_session
from common.messages import (
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    DecodeError,
    Header,
    SceneInfo,
    decode,
    encode,
)
from deploy.recording.mcap_file import FlightWriter
from deploy.recording.views import Views

# subscribed to: what is published (the one topic only served, the scene, is asked once per recording)
PUBLISHED = {name: t.key for name, t in topics.TOPICS.items() if t.put}
MAX_STAMP_NS = 2**63  # MCAP times are unsigned 64-bit: a stamp outside is stored as 0, and counted


def header_of(raw) -> tuple[str, int, int]:
    """(type name, schema version, header stamp ns) of an undecoded message; ("", 0, 0) if it has none."""
    if not isinstance(raw, dict):
        return "", 0, 0
    h = raw.get("header", raw)  # the clock topic is a bare Header
    ns = h.get("stamp_ns", 0) if isinstance(h, dict) else 0
    kind = raw.get("_type", "")
    return (kind if isinstance(kind, str) else "", raw.get("_v", 0) if isinstance(raw.get("_v"), int) else 0,
            ns if isinstance(ns, int) else 0)


class Recorder:
    """Subscribes to the vehicle's topics on start(); stop() writes the rest and closes the file."""

    def __init__(self, cfg: dict, out: str | Path, topics: list[str] | None = None, views: bool = True,
                 max_bytes: int = 1 << 30, queue_bytes: int = 256 << 20, session=None, on_rotate=None):
        self.cfg, self.vehicle = cfg, cfg["vehicle"]
        self.prefix = f"{keys.ROOT}/{self.vehicle}/"
        self.patterns = topics or ["*"]
        self.views = Views() if views else None
        self.out, self.max_bytes, self.on_rotate = Path(out), max_bytes, on_rotate
        self.writer: FlightWriter | None = None  # opened in start(), once the session is up: a recorder
        self.failed = ""  # that cannot connect never truncates a file; a writer that failed says why here
        self.queue_bytes = queue_bytes
        self.counts: collections.Counter = collections.Counter()
        self._q: collections.deque = collections.deque()
        self._queued = 0
        self._cv = threading.Condition()
        self._stopping = False
        self._own_session = session is None
        self._session, self._subs, self._thread = session, [], None
        self._scene_seen = False
        self._result: dict | None = None
        self.scene_meta: dict = {}  # the world frame's origin, for readers that place GPS fixes (plot.py)

    def wanted(self, suffix: str) -> bool:
        return any(fnmatch.fnmatchcase(suffix, p) for p in self.patterns)

    def start(self) -> Recorder:
        chosen = [(name, sfx) for name, sfx in PUBLISHED.items() if self.wanted(sfx)]
        if not chosen:
            raise ValueError(f"no topic matches {' '.join(self.patterns)} (topics: {' '.join(PUBLISHED.values())})")
        if self._session is None:
            self._session = open_session(self.cfg)
        self.writer = FlightWriter(self.out, {"vehicle": self.vehicle, "schema_version": str(SCHEMA_VERSION),
                                              "started_ns": str(time.time_ns())}, max_bytes=self.max_bytes,
                                   on_rotate=self.on_rotate)
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        self._subs = [self._session.declare_subscriber(self.prefix + suffix,
                                                       functools.partial(self._on_sample, topic, suffix))
                      for topic, suffix in chosen]
        return self

    def _on_sample(self, topic: str, suffix: str, sample) -> None:
        """Zenoh's thread: count, queue. Never blocks, never decodes."""
        received = time.time_ns()
        payload = sample.payload.to_bytes()
        with self._cv:
            if self.failed:
                self.counts[f"lost_after_failure.{topic}"] += 1
                return
            if self._queued + len(payload) > self.queue_bytes or len(payload) > MAX_PAYLOAD_BYTES:
                self.counts[f"dropped.{topic}"] += 1
                return
            self._q.append((topic, suffix, payload, received))
            self._queued += len(payload)
            self._cv.notify()

    def add_scene(self, info: SceneInfo, origin: tuple[float, float, float]) -> None:
        """The buildings and the world origin (lat, lon, alt AMSL) from whoever knows the scene (the demo):
        recorded as a sim_bridge/truth/scene message and drawn."""
        self.scene_meta = {"name": info.name, "lat": origin[0], "lon": origin[1], "alt": origin[2]}
        with self._cv:
            self._q.append(("scene", topics.TOPICS["scene"].key, (info, origin), time.time_ns()))
            self._cv.notify()

    def _ask_scene(self) -> None:
        """The buildings, when a sim serves them (the oracle's queryable) and no one gave them: once."""
        if self._scene_seen or self.scene_meta:
            return
        try:
            for reply in self._session.get(keys.key(self.vehicle, "scene"), timeout=1.0):
                if reply.ok is not None:
                    self._write_scene(decode(reply.ok.payload.to_bytes(), SceneInfo), None, time.time_ns())
                    return
        except Exception as e:  # a broken reply: a recording without buildings
            self.counts[f"scene_error.{type(e).__name__}"] += 1
        self.counts["scene_unavailable"] += 1  # no sim serving it, or (a reader's role) no right to ask

    def _run(self) -> None:
        self._ask_scene()  # here: only this thread writes the file
        while True:
            with self._cv:
                while not self._q and not self._stopping:
                    self._cv.wait()
                if not self._q:
                    return
                topic, suffix, payload, received = self._q.popleft()
                if topic == "scene":
                    info, origin = payload
                else:
                    self._queued -= len(payload)
            try:
                if topic == "scene":
                    self._write_scene(info, origin, received)
                else:
                    self._write(topic, suffix, payload, received)
            except OSError as e:  # the disk: nothing more can be written, and the flight must not wait for us
                with self._cv:
                    self.failed = f"{type(e).__name__}: {e}"
                    self.counts[f"lost_after_failure.{topic}"] += 1 + len(self._q)
                    self._q.clear()
                    self._queued = 0
                return
            except Exception as e:  # one message the views cannot draw: counted, the recording goes on
                self.counts[f"error.{topic}.{type(e).__name__}"] += 1

    def _write_scene(self, info: SceneInfo, origin, received: int) -> None:
        if self._scene_seen:  # asked of the sim already: only the origin is new
            if origin is not None and self.views is not None:
                self.views.origin = tuple(float(v) for v in origin)
            return
        sfx = topics.TOPICS["scene"].key
        self.writer.raw(sfx, type(info).__name__, SCHEMA_VERSION, self.prefix + sfx, encode(info), received,
                        info.header.stamp_ns)
        if self.views is not None:
            for ch, msg in self.views.scene(info, origin):
                self.writer.view(ch, msg, received, info.header.stamp_ns)
        self._scene_seen = True

    def _write(self, topic: str, suffix: str, payload: bytes, received: int) -> None:
        msg = None
        if self.views is not None:  # one decode serves the header and the views
            try:
                msg = decode(payload, topics.TOPICS[topic].type)
            except DecodeError:
                self.counts[f"invalid.{topic}"] += 1
        if msg is not None:
            kind, version = type(msg).__name__, SCHEMA_VERSION
            stamp_ns = (msg if isinstance(msg, Header) else msg.header).stamp_ns
        else:
            try:
                raw = msgpack.unpackb(payload, raw=False)
            except Exception:  # kept as it came: a recording shows what was on the wire, garbage included
                raw = None
            kind, version, stamp_ns = header_of(raw)
        if not 0 <= stamp_ns < MAX_STAMP_NS:
            self.counts[f"bad_stamp.{topic}"] += 1
            stamp_ns = 0
        self.writer.raw(suffix, kind or "unknown", version, self.prefix + suffix, payload, received, stamp_ns)
        self.counts["written"] += 1
        if msg is None:
            return
        for ch, view in self.views.feed(topic, msg):
            self.writer.view(ch, view, received, stamp_ns)
        if topic == "sim_event" and not self._scene_seen:
            self._ask_scene()  # a new episode: the sim is up now

    def stop(self) -> dict:
        """Stop listening, write what is queued, close; returns {files, counts, per channel [n, bytes]}.
        Again: the same answer."""
        if self._result is not None:
            return self._result
        for sub in self._subs:
            sub.undeclare()
        self._subs = []
        with self._cv:
            self._stopping = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join()
        if self._own_session and self._session is not None:
            self._session.close()
        files: list = []
        if self.writer is not None:
            extra = {"recorder": dict(self.counts) | {"stopped_ns": time.time_ns()} |
                     ({"failed": self.failed} if self.failed else {})}
            try:
                files = self.writer.close(extra | ({"scene": self.scene_meta} if self.scene_meta else {}))
            except OSError as e:  # what reached the disk still reads (reading.py recovers unfinished files)
                self.failed = self.failed or f"{type(e).__name__}: {e}"
                files = self.writer.files
        self._result = {"files": [str(f) for f in files], "counts": dict(self.counts),
                        "channels": self.writer.stats if self.writer else {}, "failed": self.failed}
        return self._result

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


NOTES = {"scene_unavailable": "no sim served the scene: the recording has no buildings"}  # counted, not errors


def describe(result: dict) -> str:
    """What a recording wrote, a line per channel: messages and MB; then what it lost, if anything."""
    lines = [f"recorded {', '.join(result['files'])}"]
    for ch, (n, size) in sorted(result["channels"].items()):
        lines.append(f"  {ch:32s} {n:7d} msgs {size / 1e6:9.2f} MB")
    lines += [f"  note: {NOTES[k]}" for k in result["counts"] if k in NOTES]
    lost = {k: v for k, v in result["counts"].items() if k != "written" and k not in NOTES}
    if lost:
        lines.append(f"  not recorded (dropped, invalid or failed messages): {lost}")
    if result.get("failed"):
        lines.append(f"  FAILED to write: {result['failed']} (what reached the disk still reads)")
    return "\n".join(lines)


@contextlib.contextmanager
def recording(cfg: dict, path, session=None, scene=None, say=None):
    """A Recorder into `path` for the block (None: nothing), with `scene`'s buildings and origin when
    given (a sim_bridge Scene); on exit it is stopped, and `say` (e.g. print) gets what it wrote."""
    if path is None:
        yield None
        return
    rec = Recorder(cfg, Path(path), session=session)
    if scene is not None:  # before it starts: a scene given is not asked of the sim
        from sim_bridge.scene import scene_info
        o = scene.origin
        rec.add_scene(scene_info(scene, cfg["vehicle"]), (o.lat, o.lon, o.alt))
    rec.start()
    try:
        yield rec
    finally:
        result = rec.stop()
        if say is not None:
            say(describe(result))

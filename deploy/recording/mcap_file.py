"""One flight's MCAP file: our wire messages losslessly, Foxglove's views beside them.

Lossless channels are named by the key below the vehicle (`sensors/camera/image`), message encoding
`msgpack`, schema `skyservo.<Type>` (no schema language describes msgpack; the channel's metadata
holds the schema version and the Zenoh key). Each message's log time is when the recorder received
it, its publish time the header stamp (sim time in lockstep). View channels start with `/`
(views.py). Chunked and compressed (zstd); past `max_bytes` the file is finished and the next one
is `<stem>_001.mcap`, `<stem>_002.mcap`, ...; a file never finished (a crash, a kill) still reads up
to its last written chunk (reading.py).
"""
from __future__ import annotations

from pathlib import Path

from mcap.writer import CompressionType, Writer

from deploy.recording.views import schema_of

LIBRARY = "skyservo recorder"
PROFILE = "skyservo"


def segment_path(base: Path, k: int) -> Path:
    return base if k == 0 else base.with_name(f"{base.stem}_{k:03d}{base.suffix}")


def segments(base: str | Path) -> list[Path]:
    """The files of one recording, in order."""
    base = Path(base)
    out = []
    while segment_path(base, len(out)).exists():
        out.append(segment_path(base, len(out)))
    return out


class FlightWriter:
    """`on_rotate(path)` is called after each finished file (the recorder's disk budget)."""

    def __init__(self, path: str | Path, metadata: dict[str, str], max_bytes: int = 1 << 30,
                 chunk_bytes: int = 1 << 20, compression: str = "zstd", on_rotate=None):
        self.base, self.metadata, self.max_bytes, self.chunk_bytes = Path(path), dict(metadata), max_bytes, chunk_bytes
        self.on_rotate = on_rotate
        for old in segments(self.base)[1:]:  # an earlier, longer recording's tail must not join this one
            old.unlink()
        self.compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                            "none": CompressionType.NONE}[compression]
        self.files: list[Path] = []
        self.stats: dict[str, list[int]] = {}  # channel -> [messages, payload bytes]
        self._seq: dict[str, int] = {}
        self._open()

    def _open(self) -> None:
        path = segment_path(self.base, len(self.files))
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(path, "wb")  # noqa: SIM115 (closed in _finish)
        self._w = Writer(self._f, chunk_size=self.chunk_bytes, compression=self.compression)
        self._w.start(profile=PROFILE, library=LIBRARY)
        self._w.add_metadata("skyservo", self.metadata | {"segment": str(len(self.files))})
        self._channels: dict[str, int] = {}  # ids are per file: a new segment registers again
        self.files.append(path)

    def _channel(self, topic: str, schema: tuple[str, str, bytes], encoding: str, meta: dict[str, str]) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._w.register_schema(*schema)
            cid = self._channels[topic] = self._w.register_channel(topic, encoding, sid, meta)
        return cid

    def raw(self, topic: str, type_name: str, version: int, key: str, payload: bytes, log_ns: int,
            stamp_ns: int) -> None:
        """One wire message, as it came."""
        cid = self._channel(topic, (f"skyservo.{type_name}", "", b""), "msgpack",
                            {"schema_version": str(version), "key": key})
        self._write(cid, topic, payload, log_ns, stamp_ns)

    def view(self, channel: str, msg, log_ns: int, stamp_ns: int) -> None:
        """One Foxglove message (views.py)."""
        name, enc, data, msg_enc = schema_of(msg)
        self._write(self._channel(channel, (name, enc, data), msg_enc, {}), channel, msg.encode(), log_ns, stamp_ns)

    def _write(self, cid: int, topic: str, data: bytes, log_ns: int, stamp_ns: int) -> None:
        seq = self._seq[topic] = self._seq.get(topic, -1) + 1
        self._w.add_message(cid, log_time=int(log_ns), publish_time=int(stamp_ns), data=data, sequence=seq & 0xFFFFFFFF)
        st = self.stats.setdefault(topic, [0, 0])
        st[0] += 1
        st[1] += len(data)
        if self._f.tell() >= self.max_bytes:  # grows a chunk at a time: a file overshoots by at most one chunk
            self._finish()
            if self.on_rotate is not None:
                self.on_rotate(self.files[-1])
            self._open()

    def _finish(self, extra: dict[str, dict[str, str]] | None = None) -> None:
        for name, values in (extra or {}).items():
            self._w.add_metadata(name, {k: str(v) for k, v in values.items()})
        self._w.finish()
        self._f.close()

    def close(self, extra: dict[str, dict[str, str]] | None = None) -> list[Path]:
        """Finish the last file with `extra` metadata records (name -> {key: value}); returns the files."""
        self._finish(extra)
        return self.files


def prune(folder: Path, keep_bytes: float, keep: frozenset = frozenset()) -> list[Path]:
    """Delete the oldest .mcap files of `folder`, never those in `keep` (the recording under way), until
    the rest fit in keep_bytes; returns the deleted."""
    files = sorted(folder.glob("*.mcap"), key=lambda f: f.stat().st_mtime)
    total, gone = sum(f.stat().st_size for f in files), []
    for f in [f for f in files if f not in keep]:
        if total <= keep_bytes:
            break
        total -= f.stat().st_size
        f.unlink()
        gone.append(f)
    return gone

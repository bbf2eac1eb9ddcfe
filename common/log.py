"""Logging with counted, rate-limited rejections: bad input is visible without flooding."""
from __future__ import annotations

import collections
import logging
import sys
import threading
import time


def setup(service: str) -> logging.Logger:
    logging.basicConfig(stream=sys.stderr, level=logging.INFO,
                        format=f"%(asctime)s {service} %(levelname)s %(message)s")
    return logging.getLogger(service)


TRACE_KEEP = 20000  # 16 min of frames at 20 Hz


class Counters:
    """Named event counters plus a log line per reason at most every `period_s`."""

    def __init__(self, log: logging.Logger, period_s: float = 2.0):
        self.log = log
        self.period_s = period_s
        self.counts: collections.Counter = collections.Counter()
        self._last_log: dict[str, float] = {}
        self.timings: dict[str, list[float]] = collections.defaultdict(list)
        self._lock = threading.Lock()  # the stats queryable reads from a Zenoh thread
        self._trace: dict[str, collections.deque] = {}

    def trace(self, stage: str, seq: int, t_ns: int | None = None) -> None:
        """When frame `seq` passed `stage` (wall-clock ns): `skyservo latency` joins these per frame
        across processes. Bounded: the last TRACE_KEEP events per stage."""
        t = time.time_ns() if t_ns is None else int(t_ns)
        with self._lock:
            q = self._trace.get(stage)
            if q is None:
                q = self._trace[stage] = collections.deque(maxlen=TRACE_KEEP)
            q.append((int(seq), t))

    def trace_dump(self) -> dict:
        """{stage: [[seq, t_ns], ...]} for the stats query's `trace` parameter."""
        with self._lock:
            return {k: [list(e) for e in v] for k, v in self._trace.items()}

    def time_ms(self, stage: str, ms: float) -> None:
        """Keep per-stage durations (bounded) so a run can report its medians."""
        with self._lock:
            t = self.timings[stage]
            t.append(ms)
            if len(t) > 5000:
                del t[:1000]

    def timing_summary(self) -> dict:
        import numpy as np
        with self._lock:
            timings = {k: list(v) for k, v in self.timings.items()}
        return {k: {"median_ms": round(float(np.median(v)), 3), "p95_ms": round(float(np.percentile(v, 95)), 3),
                    "n": len(v)} for k, v in timings.items() if v}

    def inc(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.counts[name] += n

    def set(self, name: str, value: int) -> None:
        with self._lock:
            self.counts[name] = int(value)

    def reject(self, reason: str, detail: str) -> None:
        self.inc(f"rejected.{reason}")
        now = time.monotonic()
        if now - self._last_log.get(reason, -1e9) >= self.period_s:
            self._last_log[reason] = now
            self.log.warning("rejected %s (%d so far): %s", reason, self.counts[f"rejected.{reason}"], detail)

    def as_dict(self) -> dict:
        with self._lock:
            return {k: int(v) for k, v in self.counts.items()}

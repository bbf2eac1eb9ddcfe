"""The time base staleness is measured on: sim time in lockstep, wall time in real time.

In lockstep the simulator's clock only moves when it steps, so a pipeline that is merely slow
never looks stale, while a dead peer does as soon as the sim moves on without it.
"""
from __future__ import annotations

import time

MAX_JUMP_NS = 10_000_000_000  # 10 s of sim time in one message: a bogus stamp, not a step


class Clock:
    def __init__(self, mode: str):
        self.lockstep = mode == "lockstep"
        self._sim_ns = 0

    def observe(self, stamp_ns: int) -> bool:
        """Advance sim time to stamp_ns; False (ignored) for a jump no stepping sim can make."""
        if not self.lockstep or stamp_ns <= self._sim_ns:
            return True
        if self._sim_ns and stamp_ns - self._sim_ns > MAX_JUMP_NS:
            return False
        self._sim_ns = stamp_ns
        return True

    def reset(self) -> None:
        """A new episode: lockstep time starts again at 0."""
        self._sim_ns = 0

    def now_ns(self) -> int:
        return self._sim_ns if self.lockstep else time.time_ns()

    def age_s(self, stamp_ns: int | None) -> float:
        return float("inf") if stamp_ns is None else (self.now_ns() - stamp_ns) * 1e-9


def stamp_problem(stamp_ns: int, now_ns: int, max_age_s: float, max_lead_s: float) -> tuple[str, str] | None:
    """("old" | "early", why) for a stamp further than max_age_s behind now_ns or max_lead_s ahead of
    it, else None. Both directions: a faulty publisher's clock can be wrong either way, and a
    stamp from the future would otherwise pass every age check for as long as it stays ahead."""
    age_s = (now_ns - stamp_ns) * 1e-9
    if age_s > max_age_s:
        return "old", f"stamped {age_s:.3f} s ago (at most {max_age_s:g} s)"
    if -age_s > max_lead_s:
        return "early", f"stamped {-age_s:.3f} s ahead of the clock (at most {max_lead_s:g} s)"
    return None


EXPOSURE_MAX_LAG_NS = 500_000_000  # a view shown longer than this before it was sent, or after: a bad stamp


def exposure_problem(stamp_ns: int, shown_ns: int) -> str | None:
    """Why a view's instant (Image / FlowField shown_ns) cannot be when it showed, or None: after its
    stamp (it was sent before it was seen), or more than EXPOSURE_MAX_LAG_NS before it."""
    if 0 <= stamp_ns - shown_ns <= EXPOSURE_MAX_LAG_NS:
        return None
    return f"shown at {shown_ns} ns, sent at {stamp_ns} ns: not within {EXPOSURE_MAX_LAG_NS * 1e-9:g} s before"

"""The sensor samples that belong to a camera frame: the last at or before its stamp, never a newer one.

A frame shows the world at its stamp. A GPS fix or attitude stamped after it describes a vehicle the
camera never saw, and which one control happens to hold when it answers depends on the machine's
timing (a replay then differs from the flight). So control keeps a short history per sensor and asks
it for the frame's stamp, as perception does for the attitude it rectifies a frame with; GPS and
attitude are carried forward from their sample to the stamp with their own velocity and yaw rate
(a 5 Hz fix is up to 0.2 s behind the frame). Pure: no transport.
"""
from __future__ import annotations

import collections
import dataclasses

import numpy as np

from common.geometry import enu_to_geodetic, ned_to_enu, wrap_pi
from common.messages import Attitude, GpsFix


class History:
    """The newest `keep` messages of one topic, in stamp order (header.stamp_ns)."""

    def __init__(self, keep: int = 64):
        self._items: collections.deque = collections.deque(maxlen=keep)

    def add(self, msg) -> None:
        """One source's samples arrive in stamp order: a repeated stamp is dropped (the first one
        stands, as earlier frames were answered with it), and a stamp that goes back means the source
        started again (a sim restarted without a reset), so what it said before is forgotten."""
        newest = self.newest()
        if newest is not None and msg.header.stamp_ns <= newest.header.stamp_ns:
            if msg.header.stamp_ns == newest.header.stamp_ns:
                return
            self._items.clear()
        self._items.append(msg)

    def at(self, stamp_ns: int):
        """The last message stamped at or before stamp_ns, or None."""
        for msg in reversed(self._items):
            if msg.header.stamp_ns <= stamp_ns:
                return msg
        return None

    def newest(self):
        return self._items[-1] if self._items else None

    def items(self) -> list:
        return list(self._items)


def keeps_pace(history: History, frame_stamps) -> bool:
    """The source sampled at each of these frames' stamps (the last two frames): one whose next sample
    belongs to the next frame too. False with fewer than two frames: one matching stamp can be a slower
    source's sample falling on a frame by chance (a 5 Hz fix on every fourth 20 Hz frame)."""
    if len(frame_stamps) < 2:
        return False
    stamps = {m.header.stamp_ns for m in history.items()}
    return all(s in stamps for s in frame_stamps)


def gps_at(fix: GpsFix, stamp_ns: int, max_s: float) -> GpsFix:
    """The fix moved to stamp_ns along its velocity, at most max_s of it. The same object when the
    stamps are equal, so a fix taken at the frame's instant (the sim's) is used to the last bit."""
    dt = min((stamp_ns - fix.header.stamp_ns) * 1e-9, max_s)
    if dt <= 0:
        return fix
    step = ned_to_enu(fix.vel_ned) * dt
    lat, lon, alt = enu_to_geodetic(step, fix.lat_deg, fix.lon_deg, fix.alt_amsl)
    rel = None if fix.relative_alt_m is None else fix.relative_alt_m + float(step[2])
    return dataclasses.replace(fix, header=dataclasses.replace(fix.header, stamp_ns=stamp_ns), lat_deg=lat,
                               lon_deg=lon, alt_amsl=alt, vel_ned=np.array(fix.vel_ned), relative_alt_m=rel)


def attitude_at(att: Attitude, stamp_ns: int, max_s: float) -> Attitude:
    """The attitude turned to stamp_ns at its rates, at most max_s of it; the same object at equal
    stamps. yaw_rate_frd is positive turning right, which is clockwise in ENU: yaw goes down; roll
    and pitch go on at their own rates (a 50 Hz attitude is up to 20 ms older than a frame)."""
    dt = min((stamp_ns - att.header.stamp_ns) * 1e-9, max_s)
    if dt <= 0:
        return att
    return dataclasses.replace(att, header=dataclasses.replace(att.header, stamp_ns=stamp_ns),
                               yaw_enu_rad=wrap_pi(att.yaw_enu_rad - att.yaw_rate_frd * dt),
                               roll_rad=att.roll_rad + att.roll_rate_frd * dt,
                               pitch_rad=att.pitch_rad + att.pitch_rate_frd * dt)


def attitude_for_view(history: History, stamp_ns: int, shown_ns: int, max_s: float) -> tuple[Attitude | None, bool]:
    """(the attitude a frame's view was taken at, whether it was carried to it), None when the newest
    sample at or before is older than max_s: the one at or before the instant the view shows
    (Image.shown_ns), not the later instant the frame was sent, carried to it at its rates. The sim
    stamps a frame's own sample at that instant, so it is used as it is. A sample stamped with the
    frame's send time is its own too (recordings made before the sim stamped them at the exposure)."""
    own = history.at(stamp_ns)
    if own is not None and own.header.stamp_ns == stamp_ns:
        return own, False
    att = history.at(shown_ns)
    if att is None or (shown_ns - att.header.stamp_ns) * 1e-9 > max_s:
        return None, False
    return attitude_at(att, shown_ns, max_s), att.header.stamp_ns != shown_ns

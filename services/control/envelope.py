"""The safety envelope: the last layer between the policy and the vehicle.

The policy sees obstacles through parallax, so it is blind when it does not translate: near a wall,
slow and turning, the flow gives no depth and the mask fills the frame; on a late loop the command
it gives answers a frame the vehicle has long flown past. The envelope therefore bounds every
command by what was seen recently enough, whatever the policy asks:
- **walls** (WallMemory): every frame's mask, over its part ahead (MASK_CORRIDOR_M either side:
  the BoC's distance is that of the part the vehicle would hit, a slanted facade's far end is
  farther), is laid out in the world at the BoC's distance (the mask's own, or the flow estimate
  taken `range_sigmas` of its sigma nearer, at most a quarter), one point per column band; a band
  20 deg or more off the axis whose own flow says the wall is nearer is laid out there (a street's
  side wall beside a far end wall), once nearer by twice the flow's own error there (at 0.24 m/s
  that error alone drew a wall 0.6 m off in free air). A later frame that shows the wall farther
  undoes the points nearer in its bands: those laid at a BoC distance wherever it is masked, a
  band's own near flank only where laid again. Points are kept `memory_s`, and while near
  the vehicle longer:
  what the vehicle turned away from stays, so its flanks are the walls it has seen.
  Toward each point the closing speed c is at most what still stops `clearance_m` short of it:
  c (hold + response) + c^2 / (2 decel) <= the gap left once the vehicle has flown on at its
  current speed for the frame's latency. `hold` is how long a command may be flown before the next
  one (a frame period in lockstep; in real time the watchdog, after which vehicle_io hovers).
  Motion along a wall or away from it is free. (A scan of the flow's per-pixel depth for the
  unmasked flanks was tried and dropped: near the focus of expansion a tenth of a pixel of noise,
  and over the sky the neighbours' flow smeared across it, made walls 10-20 m off any building.)
- **unseen directions**: horizontal motion points within the camera's field of view of a frame seen
  in the last `seen_s` (the current one or one the vehicle has turned away from); a command toward
  anything else keeps only its part along the nearest seen direction.
- **near a wall and too slow for parallax** (a wall point nearer than `near_wall_m` while the
  horizontal speed is below `parallax_speed_mps`): retreat back along the path flown (the
  breadcrumb) by `retreat_m`, facing the wall, then hand back to the policy. The camera cannot see
  behind, and this is the one motion toward the unseen it may make: the breadcrumb is where the
  vehicle's own body was seconds ago, in a world that does not move, so it is known to be free;
  backing along it, the camera keeps the wall in view and the parallax of the retreat measures it.
  With no path behind (a start at a wall) it turns in place, the way the policy turns, until no
  wall point near is in view, then hands back: a turn moves nothing toward anything.
- **a wall of unknown distance filling the view** (FULL_COVER of the image masked, no distance
  yet, no wall point known): it only turns. Any motion in view closes in on such a wall; the turn
  shrinks the mask, and the motion it then allows at a slant measures the wall by parallax.
- **overload**: while the frame's age at command is above `latency_bound_s`, the vehicle holds (a
  zero command); it moves again once the latency stayed below the bound for `latency_recover_s`.
Pure: numpy in, a command out, no transport (services/control/node.py calls it).
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from common.camera import Intrinsics
from common.geometry import body_frd_to_enu, enu_to_body_frd, wrap_pi
from common.settings.policy import Envelope

CELL_M = 0.5  # wall points are kept one per cell of this size
MASK_CORRIDOR_M = 4.0  # the mask is laid out this far either side of the axis (the oracle's corridor)
COLUMN_BANDS = 32  # the mask is laid out in the world as this many column bands
MIN_COLUMN_FILL = 0.05  # of a band's pixels masked for it to count as a wall (as services/control/side.py)
CRUMB_STEP_M = 0.25  # a breadcrumb every this much of path
WAYPOINT_REACHED_M = 0.3
RESUME_S = 3.0  # after a retreat or turn the policy flies this long before another may start
TURN_RATE = 0.4  # rad/s, the least yaw rate of a turn away from a wall
FULL_COVER = 0.9  # of the image masked: a wall fills the view
MIN_BAND_PIXELS = 40  # a band's own depth from flow needs this many masked pixels with one
BAND_EDGE_TAN = 0.35  # a band's own depth only this far off the axis (20 deg), where parallax is strong


@dataclass
class Bounded:
    command: np.ndarray  # (4,) body FRD [vx, vy, vz, yaw_rate]
    mode: str | None = None  # the envelope's own mode ("hold", "retreat", "turn"), else None: the policy's stands
    cuts: list[str] = field(default_factory=list)  # which rules changed the command


class WallMemory:
    """Horizontal ENU points of the walls seen, one per CELL_M cell: (x, y, when last seen, laid at
    the BoC's distance rather than a band's own)."""

    def __init__(self, memory_s: float):
        self.memory_s = float(memory_s)
        self.cells: dict[tuple[int, int], tuple[float, float, float, bool]] = {}
        self._cache: np.ndarray | None = None

    def add(self, t: float, points: np.ndarray, at_range=None) -> None:
        """at_range (N,) bool: laid at the BoC's distance (default all)."""
        ranged = np.ones(len(points), bool) if at_range is None else np.asarray(at_range, bool)
        for (x, y), r in zip(points, ranged, strict=True):
            self.cells[(math.floor(x / CELL_M), math.floor(y / CELL_M))] = (float(x), float(y), t, bool(r))
        self._cache = None

    def forget(self, keep) -> None:
        """Drop the points for which keep(xy (N, 2), at_range (N,)) is False."""
        if not self.cells:
            return
        keys = list(self.cells)
        ok = keep(np.array([self.cells[k][:2] for k in keys], dtype=np.float64),
                  np.array([self.cells[k][3] for k in keys], bool))
        for k, good in zip(keys, ok, strict=True):
            if not good:
                del self.cells[k]
        self._cache = None

    def expire(self, t: float, position=None, keep_within_m: float = 0.0) -> None:
        """Forget the points not seen for memory_s, except those within keep_within_m of position: a
        vehicle stalled beside a wall measures no distance (no parallax) and must not forget it."""
        old = [k for k, (_, _, ts, _) in self.cells.items() if t - ts > self.memory_s]
        if old and position is not None and keep_within_m > 0:
            xy = np.array([self.cells[k][:2] for k in old], dtype=np.float64)
            far = np.hypot(*(xy - np.asarray(position, dtype=np.float64)[:2]).T) > keep_within_m
            old = [k for k, f in zip(old, far, strict=True) if f]
        for k in old:
            del self.cells[k]
        if old:
            self._cache = None

    def points(self) -> np.ndarray:
        """(N, 2)"""
        if self._cache is None:
            self._cache = np.array([c[:2] for c in self.cells.values()], dtype=np.float64).reshape(-1, 2)
        return self._cache


def horizontal(cmd, yaw: float) -> np.ndarray:
    """The horizontal ENU velocity (2,) of a body FRD command at heading yaw."""
    return body_frd_to_enu(cmd[0], cmd[1], 0.0, yaw)[:2]


def set_horizontal(cmd: np.ndarray, v_enu, yaw: float) -> None:
    """Give cmd (body FRD, in place) the horizontal ENU velocity v_enu at heading yaw."""
    cmd[0], cmd[1] = enu_to_body_frd(np.array([v_enu[0], v_enu[1], 0.0]), yaw)[:2]


def stop_speed(gap_m: np.ndarray, delay_s: float, decel: float) -> np.ndarray:
    """Largest closing speed (m/s) that still stops within gap_m after delay_s of flying it on:
    c delay + c^2 / (2 decel) = gap; 0 where the gap is gone."""
    gap = np.maximum(gap_m, 0.0)
    return decel * (np.sqrt(delay_s * delay_s + 2.0 * gap / decel) - delay_s)


class SafetyEnvelope:
    def __init__(self, s: Envelope, intr: Intrinsics, *, decel: float, response_s: float, hold_s: float):
        self.s, self.intr = s, intr
        self.decel, self.response_s, self.hold_s = float(decel), float(response_s), float(hold_s)
        self.half_fov = math.atan(intr.w / (2.0 * intr.fx))
        bands = np.array_split(np.arange(intr.w), COLUMN_BANDS)
        self.bands = [(int(b[0]), int(b[-1]) + 1) for b in bands if len(b)]
        self.band_tan = np.array([((lo + hi) / 2.0 - intr.cx) / intr.fx for lo, hi in self.bands])  # + right
        self.band_edges = (self.band_tan[:-1] + self.band_tan[1:]) / 2.0
        self.reset()

    def reset(self) -> None:
        self.walls = WallMemory(self.s.memory_s)
        self.views: collections.deque = collections.deque()  # (t, camera yaw ENU) of the frames seen
        self.crumbs: collections.deque = collections.deque()  # (x, y) of the path flown, oldest first
        self.route: list[np.ndarray] = []  # a retreat's waypoints (crumbs themselves), next first
        self.retreat_until = self.resume_at = -math.inf
        self.turn_until, self.turn_sign = -math.inf, 1.0  # a turn away from a wall (no path behind)
        self.blind_wall = False  # this frame's mask fills the view and says not how far
        self.overloaded = False
        self.calm_since: float | None = None  # since when the latency has been below the bound
        self.overload_s = 0.0
        self.t_last: float | None = None

    # ------------------------------------------------------------------ seeing
    def see(self, t: float, position, yaw: float, mask: np.ndarray | None, boc: tuple[float, float] | None,
            from_flow: bool, inv_depth: np.ndarray | None = None, inv_sigma: np.ndarray | None = None) -> None:
        """One frame: the camera's view, and the mask laid out at the BoC's distance (m) and sigma (m),
        an estimate from flow if from_flow; a band off the axis whose own inverse depth from flow
        (inv_depth, 1/Z m^-1 per pixel, NaN where unknown) puts it surely nearer (inv_sigma: the flow
        error's share in m^-1 per pixel; None: none) is laid out there."""
        p = np.asarray(position, dtype=np.float64)[:2]
        self.walls.expire(t, p, self.s.near_wall_m + self.s.clearance_m)
        self.views.append((t, float(yaw)))
        while self.views and t - self.views[0][0] > self.s.seen_s:
            self.views.popleft()
        if not self.route:
            self._drop_crumb(p)
        fwd, right = np.array([math.cos(yaw), math.sin(yaw)]), np.array([math.sin(yaw), -math.cos(yaw)])
        no_distance = boc is None or not math.isfinite(boc[0]) or boc[0] <= 0
        self.blind_wall = mask is not None and no_distance and float((mask >= 0.5).mean()) >= FULL_COVER
        if mask is None or boc is None or no_distance:
            return
        depth = boc[0] - (self.s.range_sigmas * boc[1] if from_flow else 0.0)
        depth = max(depth, 0.75 * boc[0])
        fill = np.array([float((mask[:, lo:hi] >= 0.5).mean()) for lo, hi in self.bands])
        depths = self._band_depths(mask, inv_depth, inv_sigma, depth, fill)
        masked = fill >= MIN_COLUMN_FILL
        occupied = masked & (np.abs(self.band_tan) * depths <= MASK_CORRIDOR_M)
        # a point seen nearer before in a band that now shows the wall farther was a bad estimate.
        # One laid at an earlier BoC distance is undone by this one wherever the mask is, also where
        # that farther distance puts the band outside the corridor (not laid again): a first, short
        # range laid the mask's edges 13 m out, 15 m short of the tower, and they stayed
        # (docs/world.md). A band's own near flank is undone only where laid again.
        self.walls.forget(lambda pts, ranged: ~self._seen_through(pts, ranged, p, fwd, right, masked, occupied,
                                                                  depths))
        if not occupied.any():
            return
        tans, d = self.band_tan[occupied], depths[occupied]
        self.walls.add(t, p + d[:, None] * fwd + (d * tans)[:, None] * right, (depths == depth)[occupied])

    def _band_depths(self, mask: np.ndarray, inv_depth: np.ndarray | None, inv_sigma: np.ndarray | None,
                     depth: float, fill: np.ndarray) -> np.ndarray:
        """Per column band, the depth Z (m) its point is laid out at: the BoC's, or nearer where a band
        off the axis has its own flow to say so. A street's side wall masked as the BoC's flank is
        metres away at the image edge while the BoC is the end wall far ahead: at the BoC's one
        distance that flank lies outside the corridor and is not laid out at all (the dead end at
        4 m/s crept into its side wall at 0.5 m/s). Never farther than the BoC's distance: a band
        laid out farther by a turn's flow let gen_1_5 fly into a block (docs/safety.md)."""
        depths = np.full(len(self.bands), depth)
        if inv_depth is None or inv_depth.shape != mask.shape:
            return depths
        if inv_sigma is not None and inv_sigma.shape != mask.shape:
            inv_sigma = None
        for i, (lo, hi) in enumerate(self.bands):
            if fill[i] < MIN_COLUMN_FILL or abs(self.band_tan[i]) < BAND_EDGE_TAN:
                continue
            used = mask[:, lo:hi] >= 0.5
            used &= np.isfinite(inv_depth[:, lo:hi])
            if used.sum() < MIN_BAND_PIXELS:
                continue
            rho = float(np.median(inv_depth[:, lo:hi][used]))
            # the error is shared by the band's pixels: their count does not shrink it
            err = 0.0 if inv_sigma is None else float(np.median(inv_sigma[:, lo:hi][used]))
            if rho - 2.0 * err > 1.0 / depth:
                depths[i] = 1.0 / rho
        return depths

    def _seen_through(self, pts, ranged, p, fwd, right, masked, occupied, depths) -> np.ndarray:
        rel = pts - p
        z = rel @ fwd
        # the band whose edges hold the point's bearing (the centres' search gave the next band for a
        # point laid on a centre, by rounding, half the time: that band, unmasked, never undid it)
        band = np.searchsorted(self.band_edges, (rel @ right) / np.maximum(z, 1e-6))
        inside = (z > 0) & (np.abs(np.arctan2(rel @ right, z)) < self.half_fov)
        seen = np.where(ranged, masked[band], occupied[band])
        return inside & seen & (z < depths[band] - self.s.clearance_m)

    def _drop_crumb(self, p: np.ndarray) -> None:
        if self.crumbs and np.hypot(*(p - self.crumbs[-1])) < CRUMB_STEP_M:
            return
        self.crumbs.append(p.copy())
        while len(self.crumbs) * CRUMB_STEP_M > self.s.breadcrumb_m:
            self.crumbs.popleft()

    # ------------------------------------------------------------------ bounding
    def nearest_wall(self, position, yaw: float | None = None) -> float:
        """Distance (m) to the nearest wall point, of those in the view at `yaw` if given."""
        pts = self.walls.points()
        if len(pts) == 0:
            return math.inf
        rel = pts - np.asarray(position, dtype=np.float64)[:2]
        if yaw is not None:  # bearing off the nose, wrapped to [-pi, pi), one array op (every frame of a turn)
            off = (np.arctan2(rel[:, 1], rel[:, 0]) - yaw + math.pi) % (2.0 * math.pi) - math.pi
            rel = rel[np.abs(off) <= self.half_fov]
        return float(np.min(np.hypot(rel[:, 0], rel[:, 1]))) if len(rel) else math.inf

    def bound(self, t: float, position, yaw: float, velocity_enu, cmd, latency_s: float) -> Bounded:
        """The command (4,) body FRD the vehicle may fly now, at ENU position/yaw, moving at
        velocity_enu, the command answering a frame latency_s old."""
        cmd = np.asarray(cmd, dtype=np.float64)
        dt = 0.0 if self.t_last is None else max(0.0, t - self.t_last)
        self.t_last = t
        if self._overload(t, latency_s, dt):
            return Bounded(np.zeros(4), "hold", ["overload"])
        p = np.asarray(position, dtype=np.float64)[:2]
        vel = np.zeros(2) if velocity_enu is None else np.asarray(velocity_enu, dtype=np.float64)[:2]
        speed = float(np.hypot(*vel))
        out = Bounded(cmd.copy())
        if not self.route and t >= max(self.resume_at, self.turn_until) and speed < self.s.parallax_speed_mps \
                and self.nearest_wall(p) < self.s.near_wall_m:
            self._plan_retreat(t, p, out)
            if not self.route:
                self.turn_until, self.turn_sign = t + math.pi / TURN_RATE, 1.0 if cmd[3] >= 0 else -1.0
        if t < self.turn_until:
            if self.nearest_wall(p, yaw) >= self.s.near_wall_m:
                self.turn_until, self.resume_at = -math.inf, t + RESUME_S
            else:
                out.command = np.array([0.0, 0.0, cmd[2], self.turn_sign * max(abs(cmd[3]), TURN_RATE)])
                out.mode = "turn"
                return out
        if self.blind_wall and len(self.walls.points()) == 0 and not self.route:
            out.command[:2] = 0.0  # anything in view closes in on it: only a turn, which shrinks the mask
            out.cuts.append("blind_wall")
            return out
        if self.route:
            self._retreat(t, p, yaw, out)
        if self.route:  # the path flown is known free: no view needed
            self._stop_short(p, yaw, latency_s, out, vel)
            return out
        for _ in range(3):  # a cut along a wall can turn the motion out of view, and back
            self._within_view(yaw, out)
            self._stop_short(p, yaw, latency_s, out, vel)
            if self._seen(yaw, out.command):
                break
        else:  # cornered between the wall and the unseen: it only turns
            out.command[:2] = 0.0
        out.cuts = list(dict.fromkeys(out.cuts))
        return out

    def _overload(self, t: float, latency_s: float, dt: float) -> bool:
        if self.overloaded:  # the time since the last command was spent holding
            self.overload_s += dt
        if latency_s > self.s.latency_bound_s:
            self.overloaded, self.calm_since = True, None
        elif self.overloaded:
            self.calm_since = t if self.calm_since is None else self.calm_since
            if t - self.calm_since >= self.s.latency_recover_s:
                self.overloaded = False
        return self.overloaded

    def nearest_point(self, position) -> np.ndarray | None:
        pts = self.walls.points()
        if len(pts) == 0:
            return None
        return pts[int(np.argmin(np.hypot(*(pts - np.asarray(position, dtype=np.float64)[:2]).T)))]

    def _plan_retreat(self, t: float, p: np.ndarray, out: Bounded) -> None:
        # Waypoints are the crumbs that take it farther from here than any before them: a vehicle
        # the wind jostled near the wall drew loops there, and a retreat by path length would only
        # retrace them (a real-time harsh head_on retreated from 19 s to its 120 s limit, its nearest
        # wall points 0.9-1.4 m away).
        route, best = [], 0.0
        for c in reversed(self.crumbs):
            d = float(np.hypot(*(c - p)))
            if d > best + 0.5 * CRUMB_STEP_M:
                route.append(c)
                best = d
                if d >= self.s.retreat_m:
                    break
        if best < WAYPOINT_REACHED_M:
            out.cuts.append("no_path_back")
            return
        self.route = route
        self.retreat_until = t + 2.0 * best / self.s.retreat_speed_mps + 2.0

    def _retreat(self, t: float, p: np.ndarray, yaw: float, out: Bounded) -> None:
        while self.route and np.hypot(*(self.route[0] - p)) < WAYPOINT_REACHED_M:
            reached = self.route.pop(0)
            while self.crumbs and self.crumbs.pop() is not reached:  # flown back over, loops and all:
                pass                                                 # the path behind starts before it
        if not self.route or t > self.retreat_until:
            self.route, self.resume_at = [], t + RESUME_S
            return
        to = self.route[0] - p
        d = float(np.hypot(*to))
        out.command[3] = 0.0  # face the wall: no turn
        set_horizontal(out.command, to / d * min(self.s.retreat_speed_mps, d / self.s.retreat_m * 2.0 + 0.2), yaw)
        out.mode = "retreat"

    def _view_yaws(self, yaw: float) -> list[float]:
        return [yaw] + [y for _, y in self.views]

    def _seen(self, yaw: float, cmd: np.ndarray) -> bool:
        """Whether the command's horizontal motion points into a view seen within seen_s (or is none)."""
        v = horizontal(cmd, yaw)
        if float(np.hypot(*v)) < 1e-6:
            return True
        az = math.atan2(v[1], v[0])
        return any(abs(wrap_pi(az - y)) <= self.half_fov + 1e-9 for y in self._view_yaws(yaw))

    def _within_view(self, yaw: float, out: Bounded) -> None:
        if self._seen(yaw, out.command):
            return
        v = horizontal(out.command, yaw)
        az = math.atan2(v[1], v[0])
        edges = [y + s * self.half_fov for y in self._view_yaws(yaw) for s in (-1.0, 1.0)]
        edge = min(edges, key=lambda e: abs(wrap_pi(az - e)))
        u = np.array([math.cos(edge), math.sin(edge)])
        set_horizontal(out.command, max(0.0, float(v @ u)) * u, yaw)
        out.cuts.append("unseen")

    def _stop_short(self, p: np.ndarray, yaw: float, latency_s: float, out: Bounded, vel: np.ndarray) -> None:
        """Closing speed on each wall point within what stops clearance_m short of it. For the frame's
        latency the vehicle goes on at its current velocity `vel` (the commands already sent), so that
        much of the gap is gone before this command takes over."""
        pts = self.walls.points()
        if len(pts) == 0:
            return
        v = horizontal(out.command, yaw)
        rel = pts - p
        dist = np.hypot(rel[:, 0], rel[:, 1])
        near = dist < self.s.clearance_m + 10.0 + float(np.hypot(*v)) * 3.0
        if not near.any():
            return
        u = rel[near] / np.maximum(dist[near], 1e-6)[:, None]
        gone = np.maximum(u @ vel, 0.0) * max(0.0, latency_s)
        c_max = stop_speed(dist[near] - self.s.clearance_m - gone, self.hold_s + self.response_s, self.decel)
        v0 = v.copy()
        for _ in range(8):  # take out the worst excess closing speed, one wall point at a time
            excess = u @ v - c_max
            k = int(np.argmax(excess))
            if excess[k] <= 1e-9:
                break
            v = v - excess[k] * u[k]
        closing = u @ v
        if np.any(closing > c_max + 1e-9):  # corners the projections could not settle: slow down as a whole
            pos = closing > 1e-9
            v = v * float(np.clip(np.min(c_max[pos] / closing[pos]), 0.0, 1.0))
        if np.hypot(*(v - v0)) > 1e-9:
            set_horizontal(out.command, v, yaw)
            out.cuts.append("wall")

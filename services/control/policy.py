"""Mode logic of the controller: goal reaching vs. flow-synthesis avoidance.

Pure and synchronous: one Observation in, one Decision out, no transport. Per the prior
closed-loop study, *when* to avoid decides success more than *how*, hence three rules:
  1. a Building of Concern farther away than the goal is ignored (a wall behind the goal
     is not an obstacle);
  2. hysteresis with memory: engage above `engage_area`, release only below
     `release_area`, per track -- the engaged track id is remembered and a different
     track must pass the engage test on its own to take over (a new building is not
     given the low release threshold it has not earned);
  3. a BoC closer than `near_engage_s` of flight at cruise speed engages (and holds) even as a
     small sliver, else the vehicle clips corners when it turns back toward the goal.
Distances that are really times (near engage, far release, the mu damping) are set in seconds
or at a reference speed and scaled by the cruise speed, so 2, 4 and 6 m/s share one
configuration. A learned mask carries no distance: services/control/boc_range.py estimates one
from the flow inside it, filtered along the track, and every rule reads that estimate as it reads
the oracle's. A wide facade is passed round the end nearer the goal's bearing
(services/control/side.py).

`control.policy.method` selects the avoidance law only, one module each in services/control/laws/
(their registry, LAWS, is the list of methods): 'fsvs' (ours: CEM on the flow-synthesis loss),
'flow_balance' (the paper's naive flow balancing on the observed, derotated flow),
'radial_flow_balance' (the same law on the masked radial flow F* = R * M) or 'depth_reactive'
(its own short-range sensor decides when). Every method shares the goal mode, the mode switching
above (the same engage/release logic on the same mask) and the altitude hold, so a benchmark
compares avoidance laws and nothing else. The mu damping is part of fsvs; the baselines fly at
their own constant forward speed (fb_speed / rfb_speed), as the authors ran them. A law reads the
frame through services/control/observation.py (Setup, Frame), never through the Policy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.camera import Intrinsics
from common.geometry import wrap_pi
from common.settings import PolicySettings
from services.control.boc_range import BocRange, RangeSettings, measure
from services.control.flow_depth import FlowDepth
from services.control.laws import LAWS
from services.control.observation import Frame, Observation, Setup, velocity_body
from services.control.radial import radial_flow
from services.control.side import SideChoice

MODES = ("idle", "goal", "avoid", "arrived")  # the envelope adds "hold" and "retreat"
PAPER_AREA = 0.35  # the authors' trigger: mask sum above ~35 % of the image (shared/notes/method-facts.md)


@dataclass
class Decision:
    command: np.ndarray  # (4,) [vx, vy, vz, yaw_rate], body FRD
    mode: str
    diagnostics: dict = field(default_factory=dict)


class Policy:
    def __init__(self, intr: Intrinsics, dt: float = 0.1, cfg: PolicySettings | None = None):
        self.intr, self.dt = intr, float(dt)
        self.cfg = cfg = cfg or PolicySettings()
        # Per-flight invariants, shared by the mode rules and the laws.
        self.R = radial_flow(intr.h, intr.w, cfg.lam)
        self.grid = intr.normalized_grid()
        self.depth = FlowDepth(intr, self.dt, grid=self.grid)
        ph = max(1, round(cfg.centre_patch * intr.h))
        pw = max(1, round(cfg.centre_patch * intr.w))
        r0, c0 = (intr.h - ph) // 2, (intr.w - pw) // 2
        self.patch = (slice(r0, r0 + ph), slice(c0, c0 + pw))
        self.max_speed = np.asarray(cfg.max_speed, dtype=np.float64)
        self.range = BocRange(RangeSettings(quantile=cfg.range_quantile))
        self.side = SideChoice(intr, wide_frac=cfg.side_wide_frac, hysteresis_rad=cfg.side_hysteresis_rad,
                               hold_frames=cfg.side_hold_frames,
                               min_yaw_rate=min(cfg.side_min_yaw_rate, float(cfg.max_speed[3])))
        setup = Setup(intr, self.dt, self.R, self.grid, self.max_speed, cfg.cruise_speed, cfg.avoid_alt_hold,
                      cfg.distance_from_flow, self.depth)
        self.law = LAWS[cfg.method](setup, cfg)  # a law reads its own fields of the section
        self.reset()

    def reset(self) -> None:
        self.engaged = False
        self.engaged_track: int | None = None
        self.prev_yaw: float | None = None
        self.steps = 0
        self.now_s, self.last_engaged_s = 0.0, -math.inf
        self.prev_speed: float | None = None  # the speed at the last frame: where the flow's interval began
        self.inv_depth: np.ndarray | None = None  # this frame's per-pixel inverse depth from flow, if measured
        self.inv_sigma: np.ndarray | None = None  # and the flow error's share of it, m^-1 per pixel
        self.range.reset()
        self.side.reset()
        self.law.reset()

    # ------------------------------------------------------------------ helpers
    def _mask_stats(self, mask) -> tuple[float, float]:
        if mask is None:
            return 0.0, 0.0
        if mask.shape != (self.intr.h, self.intr.w):
            raise ValueError(f"mask {mask.shape} != camera {(self.intr.h, self.intr.w)}")
        return float(mask.mean(dtype=np.float64)), float(mask[self.patch].mean(dtype=np.float64))

    def _update_engagement(self, area: float, near: bool, track) -> None:
        c = self.cfg
        visible = area >= c.near_min_area
        engage = area >= c.engage_area or (near and visible)
        same = self.engaged_track is None or track is None or track == self.engaged_track
        if not self.engaged:
            now = engage
        elif same:
            now = area >= c.release_area or (near and visible)
        else:
            now = engage  # another building: it has to earn engagement by itself
        if now and not self.engaged:
            self.law.reset()  # a new encounter
            if self.now_s - self.last_engaged_s > c.side_forget_s:  # not the same facade released a moment
                self.side.reset()
        if now:
            self.last_engaged_s = self.now_s
        self.engaged = now
        self.engaged_track = track if now else None

    def yaw_rate_seen(self, obs: Observation) -> float:
        """Yaw rate during the flow interval, for derotation (FRD sign).

        'command' (default) uses the command in force over the interval: robust when the
        caller skips frames. 'attitude' differences yaw between consecutive steps: closer to
        what a lagging real vehicle did, but only valid if step() sees every frame.
        """
        if obs.flow_yaw_rate is not None:
            return float(obs.flow_yaw_rate)
        if self.cfg.derotate_from == "attitude" and self.prev_yaw is not None:
            return -wrap_pi(obs.yaw_enu - self.prev_yaw) / self.dt
        if obs.last_command is not None:
            return float(obs.last_command[3])
        return 0.0  # no command in force: the vehicle was told to hover

    def _distance_from_flow(self, frame: Frame, area: float) -> tuple[float, float] | None:
        """The masked building's (distance, sigma) from flow when the mask brings none (learned
        masks), filtered along its track (boc_range.py)."""
        obs, v = frame.obs, frame.velocity
        meas = None
        usable = obs.mask is not None and obs.flow is not None and area >= self.cfg.near_min_area
        # hovering, or starting from it: the flow's interval began at the last frame, and a vehicle still
        # then has barely moved since, so the flow is mostly noise, which reads as a wall near by
        speed = float(np.linalg.norm(v))
        began, self.prev_speed = (speed if self.prev_speed is None else self.prev_speed), speed
        if usable and min(speed, began) >= 0.3:
            assert obs.mask is not None and obs.flow is not None
            self.inv_depth = self.depth.along(obs.flow, v, frame.yaw_rate)
            parallax = None if obs.flow_dt_s is None else self.depth.parallax(v, obs.flow_dt_s)
            meas = measure(self.inv_depth, obs.mask, self.range.s, parallax)
            if parallax is not None:  # the envelope's bands weigh their own depth by it
                self.inv_sigma = self.range.s.flow_noise_px / np.maximum(parallax, np.float32(1e-6))
        return self.range.update(self.now_s, obs.track_id, float(v[0]), meas)

    def at_speed(self, seconds: float) -> float:
        """A time threshold as a distance at the cruise speed (m)."""
        return seconds * self.cfg.cruise_speed

    def _vz_hold(self, obs: Observation) -> float:
        assert obs.goal_enu is not None  # a goal is flown to
        err_up = float(obs.goal_enu[2] - obs.position_enu[2])
        return float(np.clip(-self.cfg.k_alt * err_up, -self.max_speed[2], self.max_speed[2]))

    # ------------------------------------------------------------------ modes
    def _goal_command(self, obs: Observation, d_h: float, vz_hold: float) -> tuple[np.ndarray, float]:
        c, m = self.cfg, self.max_speed
        g, p = np.asarray(obs.goal_enu, dtype=np.float64), np.asarray(obs.position_enu, dtype=np.float64)
        err = 0.0
        if d_h > 1e-3:
            err = wrap_pi(math.atan2(g[1] - p[1], g[0] - p[0]) - obs.yaw_enu)  # + = goal to the left
        yaw_rate = float(np.clip(-c.k_yaw * err, -m[3], m[3]))  # FRD: left turn is negative
        vx = min(c.cruise_speed * max(0.0, math.cos(err)), c.k_approach * d_h, m[0])
        return np.array([vx, 0.0, vz_hold, yaw_rate]), err

    def _own_trigger_step(self, frame: Frame, goal_cmd: np.ndarray, diag: dict) -> Decision:
        """A law that decides itself when to avoid (depth_reactive): its command, else goal mode."""
        diag["heading_error"] = frame.heading_error
        cmd = self.law.command(frame, diag)
        self.engaged = cmd is not None
        return Decision(goal_cmd, "goal", diag) if cmd is None else Decision(cmd, "avoid", diag)

    def _avoid(self, frame: Frame, diag: dict) -> np.ndarray:
        cmd = self.law.command(frame, diag)
        assert cmd is not None  # only a law with its own trigger declines, and it is not asked here
        return cmd

    def _paper_step(self, frame: Frame, goal_cmd: np.ndarray, area: float, diag: dict) -> Decision:
        now = frame.obs.mask is not None and area >= PAPER_AREA
        if now and not self.engaged:
            self.law.reset()
        self.engaged = now
        if now:
            return Decision(self._avoid(frame, diag), "avoid", diag)
        diag["heading_error"] = frame.heading_error
        return Decision(goal_cmd, "goal", diag)

    def _rules_step(self, frame: Frame, goal_cmd: np.ndarray, d_h: float, area: float, diag: dict) -> Decision:
        """The mode rules of the module docstring, on the mask."""
        c, obs = self.cfg, frame.obs
        if frame.boc is None and c.distance_from_flow:
            frame.boc = self._distance_from_flow(frame, area)
            diag["boc_distance_flow"], diag["boc_sigma"] = frame.boc or (None, None)
        diag["boc"] = frame.boc  # (distance, sigma) m or None: the envelope lays the mask out at it
        diag["inv_depth"], diag["inv_sigma"] = self.inv_depth, self.inv_sigma  # and brings a near flank's band in
        boc, sigma = frame.boc or (None, 0.0)
        ignored = boc is not None and boc > d_h + c.goal_margin_m + sigma
        diag["boc_ignored"] = ignored
        if ignored or obs.mask is None:
            area_eff, near = 0.0, False
        else:
            area_eff, near = area, boc is not None and boc < self.at_speed(c.near_engage_s)
        # far only when sure: a facade seen at a slant gave estimates jumping from 24 to 55 m
        far = obs.boc_distance_m is None and boc is not None and boc - 2 * sigma > self.at_speed(c.far_release_s)
        diag["boc_far"] = far
        self._update_engagement(0.0 if far and area_eff < c.engage_area else area_eff, near, obs.track_id)
        diag["engaged_track"] = self.engaged_track
        diag["heading_error"] = frame.heading_error
        if not self.engaged:
            return Decision(goal_cmd, "goal", diag)
        cmd = self._avoid(frame, diag)
        side = self.side.update(obs.mask, obs.yaw_enu, obs.yaw_enu + frame.heading_error)
        diag["side"] = side
        if side:
            cmd = self.side.apply(cmd, side)
        return Decision(cmd, "avoid", diag)

    # ------------------------------------------------------------------ step
    def step(self, obs: Observation) -> Decision:
        self.now_s = obs.time_s if obs.time_s is not None else self.steps * self.dt
        self.inv_depth = self.inv_sigma = None
        area, centre_cov = self._mask_stats(obs.mask)
        diag: dict[str, Any] = {"method": self.cfg.method, "mask_area": area, "centre_cov": centre_cov, "loss": None,
                                "cem_ms": 0.0}
        try:
            if obs.goal_enu is None:
                self.engaged, self.engaged_track = False, None
                return Decision(np.zeros(4), "idle", diag)
            delta = np.asarray(obs.goal_enu, dtype=np.float64) - np.asarray(obs.position_enu, dtype=np.float64)
            d_h = float(np.hypot(delta[0], delta[1]))
            goal_distance = float(np.linalg.norm(delta))
            diag["goal_distance"] = goal_distance
            if goal_distance < obs.goal_radius:
                self.engaged, self.engaged_track = False, None
                return Decision(np.zeros(4), "arrived", diag)

            vz_hold = self._vz_hold(obs)
            goal_cmd, err = self._goal_command(obs, d_h, vz_hold)
            # the BoC's (distance m, sigma m): the mask's own, else (the rules) the flow estimate; None while unknown
            boc = None if obs.boc_distance_m is None else (obs.boc_distance_m, 0.0)
            frame = Frame(obs, velocity_body(obs), self.yaw_rate_seen(obs), vz_hold, err, centre_cov, boc)
            if self.law.own_trigger:
                decision = self._own_trigger_step(frame, goal_cmd, diag)
            elif self.cfg.switching == "paper":
                decision = self._paper_step(frame, goal_cmd, area, diag)
            else:
                return self._rules_step(frame, goal_cmd, d_h, area, diag)
            if frame.boc is None and self.cfg.distance_from_flow:  # for the envelope only: these modes do not read it
                frame.boc = self._distance_from_flow(frame, area)
            diag["boc"], diag["inv_depth"], diag["inv_sigma"] = frame.boc, self.inv_depth, self.inv_sigma
            return decision
        finally:
            self.prev_yaw = float(obs.yaw_enu)
            self.steps += 1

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

`PolicyConfig.method` selects the avoidance law only, one module each in services/control/laws/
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

import difflib
import math
from dataclasses import dataclass, field, fields

import numpy as np

from common.camera import Intrinsics
from common.geometry import wrap_pi
from services.control.boc_range import BocRange, RangeSettings, measure
from services.control.flow_depth import FlowDepth
from services.control.laws import LAWS
from services.control.observation import Frame, Observation, Setup, velocity_body
from services.control.radial import radial_flow
from services.control.side import SideChoice

MODES = ("idle", "goal", "avoid", "arrived")
SWITCHING = ("ours", "paper")
PAPER_AREA = 0.35  # the authors' trigger: mask sum above ~35 % of the image (shared/notes/method-facts.md)


@dataclass
class PolicyConfig:
    """control.policy: what every method shares. Each law's own settings (fsvs's mu, loss_over,
    cem_*, ...; flow_balance's fb_*; ...) are its dataclass in services/control/laws/, held in
    `laws`; from_keys splits a control.policy section, whose keys are flat, between them."""
    method: str = "fsvs"  # avoidance law, one of services.control.laws.METHODS; everything else is shared
    cruise_speed: float = 2.0  # m/s
    max_speed: tuple = (2.0, 2.0, 1.0, 0.5)  # |vx|, |vy|, |vz| m/s, |yaw_rate| rad/s
    # --- avoidance (paper) ---
    # horizontal exaggeration of the radial flow. At the paper's 10 the background's zero-flow
    # term outweighs a small mask and the push comes late (the sweep: docs/method.md)
    lam: float = 20.0
    centre_patch: float = 0.1  # patch side as a fraction of image width / height
    avoid_alt_hold: float = 1.0  # weight of the altitude P-term added in avoid mode
    derotate_from: str = "command"  # or 'attitude' (yaw difference between steps)
    # --- mode switching ---
    # 'ours': the rules above; 'paper': the authors' area trigger alone (avoid while the mask covers
    # PAPER_AREA), no hysteresis, no near or beyond-the-goal rule, no side choice -- the like-for-like
    # baseline (with perception.flank_m=0 and perception.hold_area=0 for the oracle's mask)
    switching: str = "ours"
    engage_area: float = 0.30  # fraction of the image covered by the mask
    release_area: float = 0.08
    near_engage_s: float = 7.5  # of flight at cruise speed: 15 m at 2 m/s, 45 m at 6 m/s
    near_min_area: float = 0.002  # a "near" BoC must still be visible to be avoided
    # a mask without a distance (the learned one): estimate it from flow depth over the mask,
    # so rules 1 and 3 still work
    distance_from_flow: bool = True
    # a flow-estimated BoC (no distance from perception) farther than this (s at cruise speed) is let
    # go even above release_area: a distant tower in the middle of the view held the mu damping on forever
    far_release_s: float = 15.0
    range_quantile: float = 0.5  # of the masked pixels' inverse depth, for the flow-estimated distance
    # a BoC is ignored when the goal is nearer by this much plus the estimate's sigma
    goal_margin_m: float = 2.0
    # side choice on a wide facade (services/control/side.py); 0 = off
    side_wide_frac: float = 0.6  # of the image width the mask must span
    side_hysteresis_rad: float = 0.2
    side_hold_frames: int = 5
    side_min_yaw_rate: float = 0.25  # rad/s toward the side while the mask is wide
    side_forget_s: float = 5.0  # free for longer than this, the next engagement is a new encounter
    # --- goal mode ---
    k_yaw: float = 1.0  # rad/s per rad of heading error (saturated at max yaw rate)
    k_alt: float = 0.5  # m/s per m of altitude error
    k_approach: float = 0.5  # m/s per m of horizontal distance: slow down at the goal
    # method -> that law's settings; a law left out gets its defaults
    laws: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.cruise_speed > self.max_speed[0]:  # it would be clamped in silence
            raise ValueError(f"control.policy.cruise_speed {self.cruise_speed:g} m/s is above max_speed[0] "
                             f"{self.max_speed[0]:g}: raise it too (skyservo demo|bench --speed does)")
        if self.method not in LAWS:
            raise ValueError(f"method must be one of {tuple(LAWS)}, got {self.method!r}")
        if self.derotate_from not in ("command", "attitude"):
            raise ValueError(f"derotate_from must be 'command' or 'attitude', got {self.derotate_from!r}")
        if self.switching not in SWITCHING:
            raise ValueError(f"switching must be one of {SWITCHING}, got {self.switching!r}")
        if not 0.0 <= self.release_area <= self.engage_area:
            raise ValueError("need 0 <= release_area <= engage_area (hysteresis)")
        for name, settings in self.laws.items():
            if name not in LAWS:
                raise ValueError(f"laws: no law {name!r}; the laws are {tuple(LAWS)}")
            if not isinstance(settings, LAWS[name].Settings):
                raise ValueError(f"laws[{name!r}] must be a {LAWS[name].Settings.__name__}, got {settings!r}")
        self.laws = {name: self.laws[name] if name in self.laws else law.Settings() for name, law in LAWS.items()}

    @classmethod
    def from_keys(cls, **keys) -> PolicyConfig:
        """From a control.policy section: each law's keys (its settings' fields) to it, the rest to
        the Policy's own fields; a key that neither owns raises a TypeError naming it."""
        own = {name: _names(law.Settings) for name, law in LAWS.items()}
        shared = _names(cls) - {"laws"}
        unknown = sorted(set(keys) - shared - set().union(*own.values()))
        if unknown:
            near = difflib.get_close_matches(unknown[0], setting_defaults(), n=1)
            raise TypeError(f"no control.policy key {', '.join(unknown)}" + (f" (did you mean {near[0]}?)" if near
                            else "") + "; python -m services.control --help lists them")
        laws = {name: LAWS[name].Settings(**{k: v for k, v in keys.items() if k in names})
                for name, names in own.items()}
        return cls(**{k: v for k, v in keys.items() if k in shared}, laws=laws)


def _names(dataclass_type) -> set[str]:
    return {f.name for f in fields(dataclass_type)}


def setting_defaults() -> dict:
    """Every control.policy key and its default: the Policy's own, then each law's."""
    out = {f.name: f.default for f in fields(PolicyConfig) if f.name != "laws"}
    for law in LAWS.values():
        out.update({f.name: f.default for f in fields(law.Settings)})
    return out


@dataclass
class Decision:
    command: np.ndarray  # (4,) [vx, vy, vz, yaw_rate], body FRD
    mode: str
    diagnostics: dict = field(default_factory=dict)


class Policy:
    def __init__(self, intr: Intrinsics, dt: float = 0.1, cfg: PolicyConfig | None = None):
        self.intr, self.dt = intr, float(dt)
        self.cfg = cfg = cfg or PolicyConfig()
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
        self.law = LAWS[cfg.method](setup, cfg.laws[cfg.method])
        self.reset()

    def reset(self) -> None:
        self.engaged = False
        self.engaged_track: int | None = None
        self.prev_yaw: float | None = None
        self.steps = 0
        self.now_s, self.last_engaged_s = 0.0, -math.inf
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
        if usable and float(np.linalg.norm(v)) >= 0.3:  # hovering: flow carries no depth
            assert obs.mask is not None and obs.flow is not None
            meas = measure(self.depth.along(obs.flow, v, frame.yaw_rate), obs.mask, self.range.s)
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
        area, centre_cov = self._mask_stats(obs.mask)
        diag = {"method": self.cfg.method, "mask_area": area, "centre_cov": centre_cov, "loss": None, "cem_ms": 0.0}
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
                return self._own_trigger_step(frame, goal_cmd, diag)
            if self.cfg.switching == "paper":
                return self._paper_step(frame, goal_cmd, area, diag)
            return self._rules_step(frame, goal_cmd, d_h, area, diag)
        finally:
            self.prev_yaw = float(obs.yaw_enu)
            self.steps += 1

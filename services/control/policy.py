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

`PolicyConfig.method` selects the avoidance law only, one file each in services/control/laws/:
'fsvs' (ours: CEM on the flow-synthesis loss), 'flow_balance' (the paper's naive flow balancing
on the observed, derotated flow), 'radial_flow_balance' (the same law on the masked radial flow
F* = R * M) or 'depth_reactive' (its own short-range sensor decides when). Every method shares
the goal mode, the mode switching above (the same engage/release logic on the same mask) and
the altitude hold, so a benchmark
compares avoidance laws and nothing else. The mu damping is part of fsvs; the baselines fly
at their own constant forward speed (fb_speed / rfb_speed), as the authors ran them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.camera import Intrinsics
from common.geometry import enu_to_body_frd, wrap_pi
from common.messages import DEFAULT_GOAL_RADIUS_M
from services.control.boc_range import BocRange, RangeSettings, measure
from services.control.flow_depth import INV_DEPTH_PRIOR, FlowDepth
from services.control.radial import radial_flow
from services.control.side import SideChoice

MODES = ("idle", "goal", "avoid", "arrived")
SWITCHING = ("ours", "paper")
PAPER_AREA = 0.35  # the authors' trigger: mask sum above ~35 % of the image (shared/notes/method-facts.md)
METHODS = ("fsvs", "flow_balance", "radial_flow_balance", "depth_reactive")


@dataclass
class PolicyConfig:
    method: str = "fsvs"  # avoidance law, one of METHODS; everything else is shared
    cruise_speed: float = 2.0  # m/s
    max_speed: tuple = (2.0, 2.0, 1.0, 0.5)  # |vx|, |vy|, |vz| m/s, |yaw_rate| rad/s
    # --- avoidance (paper) ---
    # horizontal exaggeration of the radial flow. At the paper's 10 the background's zero-flow
    # term outweighs a small mask and the push comes late (the sweep: docs/method.md)
    lam: float = 20.0
    mu: float = 0.1  # forward-speed damping when the centre patch is covered
    # mu was tuned at this cruise speed; above it the damped speed stays mu x mu_ref_speed
    mu_ref_speed: float = 2.0
    # but never slower than reaching the BoC (its distance, or the estimate's near end) in this long
    cover_ttc_s: float = 15.0
    centre_patch: float = 0.1  # patch side as a fraction of image width / height
    centre_cov_threshold: float = 0.5  # mean mask over the patch that counts as covered
    # 'all': every pixel alike (background penalises rotation flow); 'mask': the paper's masked
    # pixels only; 'balanced': mean error over the mask + background_weight x mean error over
    # the rest, so a thin sliver of a near building still outweighs the background.
    loss_over: str = "all"
    background_weight: float = 1.0
    avoid_min_vx: float = 0.0  # never back up: the camera cannot see behind
    # nor sideways: horizontal motion stays within this angle of the optical axis (|vy| <=
    # tan(cone) * vx + view_slack), so a sidestep never heads for a building out of view; 0 = off
    view_cone_deg: float = 40.0  # the camera's half field of view is 45 deg
    view_slack: float = 0.1  # m/s of sidestep always allowed, so a stopped vehicle can still edge away
    avoid_max_vz: float = 0.5  # vertical mask asymmetry is a weak cue, keep it gentle
    avoid_alt_hold: float = 1.0  # weight of the altitude P-term added in avoid mode
    inv_depth_prior: float = INV_DEPTH_PRIOR  # m^-1 where flow cannot tell depth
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
    # and while its distance is unknown (hovering: no flow depth) the vehicle keeps this much
    # forward speed, so the flow can measure it at all
    probe_speed: float = 0.5
    # --- goal mode ---
    k_yaw: float = 1.0  # rad/s per rad of heading error (saturated at max yaw rate)
    k_alt: float = 0.5  # m/s per m of altitude error
    k_approach: float = 0.5  # m/s per m of horizontal distance: slow down at the goal
    # --- CEM ---
    cem_samples: int = 256
    cem_top_k: int = 32
    cem_iterations: int = 10  # ~1 ms; 5 leaves soft DoFs (vz, vx) unconverged on a cold start
    cem_horizon: int = 1
    cem_seed: int | None = 0  # deterministic by default: replays give the same commands
    # --- baselines (authors' values, shared/notes/method-facts.md); yaw clipped to max_speed[3] ---
    fb_gain: float = 5.0  # flow_balance k, rad/s per unit of (wL - wR)/(wL + wR)
    fb_speed: float = 0.75  # flow_balance forward speed, m/s
    fb_derotate: bool = True  # subtract the known yaw flow before balancing (else it feeds back)
    rfb_gain: float = 7.5  # radial_flow_balance k
    rfb_speed: float = 1.5  # radial_flow_balance forward speed, m/s
    # depth_reactive: the short-range stereo stand-in; it triggers on its own sensor, not the mask
    dr_range: float = 10.0  # m, the sensor's range (what it reports for "nothing")
    dr_stop: float = 2.0  # m, no forward motion with anything nearer
    dr_speed: float = 1.0  # m/s forward when the way is clear of near returns
    dr_gain: float = 1.0  # rad/s per unit of closeness asymmetry

    def __post_init__(self):
        if self.cruise_speed > self.max_speed[0]:  # it would be clamped in silence
            raise ValueError(f"control.policy.cruise_speed {self.cruise_speed:g} m/s is above max_speed[0] "
                             f"{self.max_speed[0]:g}: raise it too (skyservo demo|bench --speed does)")


@dataclass
class Observation:
    mask: np.ndarray | None  # (h, w) float32 in [0, 1], soft BoC mask
    flow: np.ndarray | None  # (h, w, 2) px/frame, previous -> this frame
    boc_distance_m: float | None
    track_id: int | None
    position_enu: np.ndarray  # (3,)
    yaw_enu: float
    velocity_enu: np.ndarray | None = None
    goal_enu: np.ndarray | None = None
    goal_radius: float = DEFAULT_GOAL_RADIUS_M
    last_command: np.ndarray | None = None  # (4,) FRD [vx, vy, vz, yaw_rate]
    flow_yaw_rate: float | None = None  # measured mean yaw rate (FRD) over the flow interval, if known
    depth_m: np.ndarray | None = None  # short-range stereo depth (m), for depth_reactive only
    time_s: float | None = None  # the frame's stamp; None: one Policy dt per step


@dataclass
class Decision:
    command: np.ndarray  # (4,) [vx, vy, vz, yaw_rate], body FRD
    mode: str
    diagnostics: dict = field(default_factory=dict)


class Policy:
    def __init__(self, intr: Intrinsics, dt: float = 0.1, cfg: PolicyConfig | None = None):
        from services.control.laws import LAWS  # the laws read Observation and PolicyConfig from here
        self.intr, self.dt = intr, float(dt)
        self.cfg = cfg = cfg or PolicyConfig()
        if cfg.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {cfg.method!r}")
        for name in ("fb_gain", "fb_speed", "rfb_gain", "rfb_speed"):
            if not (math.isfinite(getattr(cfg, name)) and getattr(cfg, name) >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(cfg, name)!r}")
        if cfg.loss_over not in ("all", "mask", "balanced"):
            raise ValueError(f"loss_over must be 'all', 'mask' or 'balanced', got {cfg.loss_over!r}")
        if cfg.derotate_from not in ("command", "attitude"):
            raise ValueError(f"derotate_from must be 'command' or 'attitude', got {cfg.derotate_from!r}")
        if cfg.switching not in SWITCHING:
            raise ValueError(f"switching must be one of {SWITCHING}, got {cfg.switching!r}")
        if not 0.0 <= cfg.release_area <= cfg.engage_area:
            raise ValueError("need 0 <= release_area <= engage_area (hysteresis)")
        # Per-frame invariants, shared by the mode rules and the laws.
        self.R = radial_flow(intr.h, intr.w, cfg.lam)
        self.grid = intr.normalized_grid()
        self.depth = FlowDepth(intr, self.dt, grid=self.grid)
        self._inv_buf = np.empty((intr.h, intr.w), np.float32)
        self._frame_inv: np.ndarray | None = None
        ph = max(1, round(cfg.centre_patch * intr.h))
        pw = max(1, round(cfg.centre_patch * intr.w))
        r0, c0 = (intr.h - ph) // 2, (intr.w - pw) // 2
        self.patch = (slice(r0, r0 + ph), slice(c0, c0 + pw))
        self.max_speed = np.asarray(cfg.max_speed, dtype=np.float64)
        self.range = BocRange(RangeSettings(quantile=cfg.range_quantile))
        self.side = SideChoice(intr, wide_frac=cfg.side_wide_frac, hysteresis_rad=cfg.side_hysteresis_rad,
                               hold_frames=cfg.side_hold_frames,
                               min_yaw_rate=min(cfg.side_min_yaw_rate, float(cfg.max_speed[3])))
        self.law = LAWS[cfg.method](self)
        self.reset()

    def reset(self) -> None:
        self.engaged = False
        self.engaged_track: int | None = None
        self.prev_yaw: float | None = None
        self.steps = 0
        self.now_s, self.last_engaged_s = 0.0, -math.inf
        self.boc: tuple[float, float] | None = None
        self.range.reset()
        self.side.reset()
        self.law.reset()

    # ------------------------------------------------------------------ helpers
    def _mask_stats(self, mask) -> tuple[float, float]:
        if mask is None:
            return 0.0, 0.0
        if mask.shape != (self.intr.h, self.intr.w):
            raise ValueError(f"mask {mask.shape} != camera {(self.intr.h, self.intr.w)}")
        return float(mask.mean()), float(mask[self.patch].mean())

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

    def velocity_body(self, obs: Observation) -> np.ndarray:
        if obs.velocity_enu is not None:
            return enu_to_body_frd(np.asarray(obs.velocity_enu, dtype=np.float64), obs.yaw_enu)
        if obs.last_command is not None:
            return np.asarray(obs.last_command[:3], dtype=np.float64)
        return np.zeros(3)

    def _distance_from_flow(self, obs: Observation, area: float) -> tuple[float, float] | None:
        """The masked building's (distance, sigma) from flow when the mask brings none (learned
        masks), filtered along its track (boc_range.py)."""
        v = self.velocity_body(obs)
        meas = None
        usable = obs.mask is not None and obs.flow is not None and area >= self.cfg.near_min_area
        if usable and float(np.linalg.norm(v)) >= 0.3:  # hovering: flow carries no depth
            meas = measure(self.depth.along(obs.flow, v, self.yaw_rate_seen(obs)), obs.mask, self.range.s)
        return self.range.update(self.now_s, obs.track_id, float(v[0]), meas)

    def at_speed(self, seconds: float) -> float:
        """A time threshold as a distance at the cruise speed (m)."""
        return seconds * self.cfg.cruise_speed

    def flow_inverse_depth(self, obs: Observation) -> np.ndarray:
        """This frame's metric inverse depth (NaN where flow cannot tell): computed once, read twice."""
        if self._frame_inv is None:
            self._frame_inv = self.depth.metric(obs.flow, self.velocity_body(obs), self.yaw_rate_seen(obs),
                                                out=self._inv_buf)
        return self._frame_inv

    def vz_hold(self, obs: Observation) -> float:
        err_up = float(obs.goal_enu[2] - obs.position_enu[2])
        return float(np.clip(-self.cfg.k_alt * err_up, -self.max_speed[2], self.max_speed[2]))

    # ------------------------------------------------------------------ modes
    def _goal_command(self, obs: Observation, d_h: float) -> tuple[np.ndarray, float]:
        c, m = self.cfg, self.max_speed
        g, p = np.asarray(obs.goal_enu, dtype=np.float64), np.asarray(obs.position_enu, dtype=np.float64)
        err = 0.0
        if d_h > 1e-3:
            err = wrap_pi(math.atan2(g[1] - p[1], g[0] - p[0]) - obs.yaw_enu)  # + = goal to the left
        yaw_rate = float(np.clip(-c.k_yaw * err, -m[3], m[3]))  # FRD: left turn is negative
        vx = min(c.cruise_speed * max(0.0, math.cos(err)), c.k_approach * d_h, m[0])
        return np.array([vx, 0.0, self.vz_hold(obs), yaw_rate]), err

    def _own_trigger_step(self, obs: Observation, d_h: float, diag: dict) -> Decision:
        """A law that decides itself when to avoid (depth_reactive): its command, else goal mode."""
        goal_cmd, err = self._goal_command(obs, d_h)
        diag["heading_error"] = err
        cmd = self.law.command(obs, 0.0, diag)
        self.engaged = cmd is not None
        return Decision(goal_cmd, "goal", diag) if cmd is None else Decision(cmd, "avoid", diag)

    def _paper_step(self, obs: Observation, d_h: float, area: float, centre_cov: float, diag: dict) -> Decision:
        now = obs.mask is not None and area >= PAPER_AREA
        if now and not self.engaged:
            self.law.reset()
        self.engaged = now
        if now:
            return Decision(self.law.command(obs, centre_cov, diag), "avoid", diag)
        cmd, diag["heading_error"] = self._goal_command(obs, d_h)
        return Decision(cmd, "goal", diag)

    # ------------------------------------------------------------------ step
    def step(self, obs: Observation) -> Decision:
        self._frame_inv = None
        self.now_s = obs.time_s if obs.time_s is not None else self.steps * self.dt
        # this frame's (distance m, sigma m) of the BoC, for the rules and the law: the mask's own, else
        # (below) the flow estimate; None while unknown
        self.boc = None if obs.boc_distance_m is None else (obs.boc_distance_m, 0.0)
        area, centre_cov = self._mask_stats(obs.mask)
        diag = {"method": self.cfg.method, "mask_area": area, "centre_cov": centre_cov, "loss": None, "cem_ms": 0.0}
        try:
            if obs.goal_enu is None:
                self.engaged, self.engaged_track = False, None
                return Decision(np.zeros(4), "idle", diag)
            delta = np.asarray(obs.goal_enu, dtype=np.float64) - np.asarray(obs.position_enu, dtype=np.float64)
            d_h = float(np.hypot(delta[0], delta[1]))
            diag["goal_distance"] = float(np.linalg.norm(delta))
            if diag["goal_distance"] < obs.goal_radius:
                self.engaged, self.engaged_track = False, None
                return Decision(np.zeros(4), "arrived", diag)

            if self.law.own_trigger:
                return self._own_trigger_step(obs, d_h, diag)
            if self.cfg.switching == "paper":
                return self._paper_step(obs, d_h, area, centre_cov, diag)
            c = self.cfg
            if self.boc is None and c.distance_from_flow:
                self.boc = self._distance_from_flow(obs, area)
                diag["boc_distance_flow"], diag["boc_sigma"] = self.boc or (None, None)
            boc, sigma = self.boc or (None, 0.0)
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

            cmd, err = self._goal_command(obs, d_h)
            diag["heading_error"] = err
            if not self.engaged:
                return Decision(cmd, "goal", diag)
            cmd = self.law.command(obs, centre_cov, diag)
            side = self.side.update(obs.mask, obs.yaw_enu, obs.yaw_enu + err)
            diag["side"] = side
            if side:
                cmd = self.side.apply(cmd, side)
            return Decision(cmd, "avoid", diag)
        finally:
            self.prev_yaw = float(obs.yaw_enu)
            self.steps += 1

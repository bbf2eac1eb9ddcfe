"""control's settings: the mode rules every avoidance law shares, and each law's own.

control.policy is one flat section (`--set control.policy.fb_gain=4`), whose keys have one owner
each: the shared mode rules (PolicyShared) or one law (FsvsSettings, ...; a law's keys are named
for it, as flow_balance's fb_*). PolicySettings is their union, so a law reads its own fields from
it. The laws themselves live in services/control/laws/, whose registry must name exactly the
methods listed here (a test checks it): the schema is read by every process, the launcher
included, without importing control.
"""
from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from common.settings.base import Section, SpeedLimits, setting

METHODS = ("fsvs", "flow_balance", "radial_flow_balance", "depth_reactive")
Method = Literal["fsvs", "flow_balance", "radial_flow_balance", "depth_reactive"]


def mismatch(key: str, message: str) -> PydanticCustomError:
    """A rule between settings broken; `key` is the setting the message names first."""
    return PydanticCustomError("mismatch", "{message}", {"key": key, "message": message})


class FsvsSettings(Section):
    """fsvs (ours): CEM on the flow-synthesis loss."""

    mu: float = setting(0.1, "forward-speed damping when the centre patch is covered, fraction of cruise",
                        ge=0, le=1)
    mu_ref_speed: float = setting(2.0, "mu was tuned at this cruise speed; above it the damped speed stays "
                                  "mu x mu_ref_speed, m/s", gt=0)
    cover_ttc_s: float = setting(15.0, "but never slower than reaching the BoC in this long, s", gt=0)
    centre_cov_threshold: float = setting(0.5, "mean mask over the centre patch that counts as covered, "
                                          "fraction", ge=0, le=1)
    loss_over: Literal["all", "mask", "balanced"] = setting(
        "all", "all: every pixel alike (the background penalises rotation flow); mask: the paper's masked "
        "pixels only; balanced: mean error over the mask + background_weight x mean error over the rest")
    background_weight: float = setting(1.0, "loss_over balanced: weight of the background, ratio", ge=0)
    avoid_min_vx: float = setting(0.0, "least forward speed while avoiding, m/s (never back up: the camera "
                                  "cannot see behind)", ge=0)
    view_cone_deg: float = setting(40.0, "horizontal motion stays within this angle of the optical axis, degrees "
                                   "(the camera's half field of view is 45; 0 = off)", ge=0, lt=90)
    view_slack: float = setting(0.1, "sidestep always allowed, m/s, so a stopped vehicle can still edge away",
                                ge=0)
    avoid_max_vz: float = setting(0.5, "vertical speed limit while avoiding, m/s (vertical mask asymmetry is a "
                                  "weak cue)", ge=0)
    inv_depth_prior: float = setting(1.0 / 30.0, "inverse depth where flow cannot tell it, 1/m", gt=0)
    probe_speed: float = setting(0.5, "forward speed kept while the BoC's distance is unknown, m/s, so the flow "
                                 "can measure it", ge=0)
    cem_samples: int = setting(256, "CEM samples per iteration", ge=2, le=65536)
    cem_top_k: int = setting(32, "CEM elite samples kept per iteration", ge=1)
    cem_iterations: int = setting(10, "CEM iterations per frame (5 leaves soft DoFs unconverged on a cold start)",
                                  ge=1, le=1000)
    cem_horizon: int = setting(1, "CEM horizon, frames", ge=1, le=100)
    cem_seed: int | None = setting(0, "CEM random seed (null: a fresh one each flight); a fixed one makes "
                                   "replays give the same commands", ge=0)

    @model_validator(mode="after")
    def _elite_within_samples(self):
        if self.cem_top_k > self.cem_samples:
            raise mismatch("cem_top_k", f"cem_top_k {self.cem_top_k} is more than cem_samples {self.cem_samples}")
        return self


class FlowBalanceSettings(Section):
    """flow_balance (the paper's naive baseline); the authors' values (shared/notes/method-facts.md)."""

    fb_gain: float = setting(5.0, "k, yaw rate per unit of (wL - wR)/(wL + wR), rad/s", ge=0)
    fb_speed: float = setting(0.75, "constant forward speed, m/s", ge=0)
    fb_derotate: bool = setting(True, "subtract the known yaw flow before balancing (else it feeds back)")


class RadialFlowBalanceSettings(Section):
    """radial_flow_balance: the balancing law on the desired flow F* = R * M."""

    rfb_gain: float = setting(7.5, "k, as flow_balance's (the authors' value), rad/s", ge=0)
    rfb_speed: float = setting(1.5, "constant forward speed, m/s", ge=0)


class DepthReactiveSettings(Section):
    """depth_reactive: the short-range stereo stand-in."""

    dr_range: float = setting(10.0, "the sensor's range (what it reports for nothing), m", gt=0)
    dr_stop: float = setting(2.0, "no forward motion with anything nearer, m", ge=0)
    dr_speed: float = setting(1.0, "forward speed when the way is clear of near returns, m/s", ge=0)
    dr_gain: float = setting(1.0, "yaw rate per unit of closeness asymmetry, rad/s", ge=0)


LAW_SETTINGS: dict[str, type[Section]] = {"fsvs": FsvsSettings, "flow_balance": FlowBalanceSettings,
                                          "radial_flow_balance": RadialFlowBalanceSettings,
                                          "depth_reactive": DepthReactiveSettings}


class PolicyShared(Section):
    """What every method shares: the goal mode, the mode switching, the altitude hold."""

    method: Method = setting("fsvs", "the avoidance law, one of services/control/laws/")
    cruise_speed: float = setting(2.0, "forward speed in goal mode, m/s", gt=0)
    max_speed: SpeedLimits = setting((2.0, 2.0, 1.0, 0.5), "the command's limits |vx|, |vy|, |vz| in m/s and "
                                     "|yaw_rate| in rad/s")
    lam: float = setting(20.0, "horizontal exaggeration of the radial flow, ratio (at the paper's 10 the "
                         "background outweighs a small mask and the push comes late)", gt=0)
    centre_patch: float = setting(0.1, "centre patch side, fraction of the image's width and height", gt=0, le=1)
    avoid_alt_hold: float = setting(1.0, "weight of the altitude P-term in avoid mode, ratio", ge=0)
    derotate_from: Literal["command", "attitude"] = setting(
        "command", "the yaw rate taken out of the flow: the last command's or the attitude's change")
    switching: Literal["ours", "paper"] = setting(
        "ours", "ours: hysteresis, near and beyond-the-goal rules, side choice; paper: the authors' area trigger "
        "alone (the like-for-like baseline)")
    engage_area: float = setting(0.30, "avoid once the mask covers this fraction of the image", ge=0, le=1)
    release_area: float = setting(0.08, "stop avoiding below this fraction of the image", ge=0, le=1)
    near_engage_s: float = setting(7.5, "a BoC nearer than this much flight at cruise speed engages even as a "
                                   "sliver, s", ge=0)
    near_min_area: float = setting(0.002, "a near BoC must still cover this fraction of the image", ge=0, le=1)
    distance_from_flow: bool = setting(True, "estimate a mask's distance from flow depth when perception gives "
                                       "none (the learned mask)")
    far_release_s: float = setting(15.0, "a flow-estimated BoC farther than this much flight at cruise speed is "
                                   "let go, s", gt=0)
    range_quantile: float = setting(0.5, "quantile of the masked pixels' inverse depth for the estimated "
                                    "distance, fraction", ge=0, le=1)
    goal_margin_m: float = setting(2.0, "a BoC is ignored when the goal is nearer by this much plus the "
                                   "estimate's sigma, m", ge=0)
    side_wide_frac: float = setting(0.6, "side choice when the mask spans this fraction of the image width "
                                    "(0 = off)", ge=0, le=1)
    side_hysteresis_rad: float = setting(0.2, "side choice hysteresis, rad", ge=0)
    side_hold_frames: int = setting(5, "side choice holds this many frames", ge=0)
    side_min_yaw_rate: float = setting(0.25, "yaw rate toward the chosen side while the mask is wide, rad/s", ge=0)
    side_forget_s: float = setting(5.0, "free for longer than this, the next engagement is a new encounter, s",
                                   ge=0)
    k_yaw: float = setting(1.0, "goal mode: yaw rate per heading error, 1/s (saturated at the yaw limit)", ge=0)
    k_alt: float = setting(0.5, "goal mode: vertical speed per altitude error, 1/s", ge=0)
    k_approach: float = setting(0.5, "goal mode: speed per horizontal distance, 1/s (slow down at the goal)",
                                ge=0)


class PolicySettings(PolicyShared, FsvsSettings, FlowBalanceSettings, RadialFlowBalanceSettings,
                     DepthReactiveSettings):
    """control.policy: the shared mode rules and every law's settings, one flat section."""

    @model_validator(mode="after")
    def _consistent(self):
        if self.cruise_speed > self.max_speed[0]:  # it would be clamped in silence
            raise mismatch("cruise_speed", f"cruise_speed {self.cruise_speed:g} m/s is above max_speed[0] "
                           f"{self.max_speed[0]:g}: raise it too (skyservo demo|bench --speed does)")
        if self.release_area > self.engage_area:
            raise mismatch("release_area", f"release_area {self.release_area:g} is above engage_area "
                           f"{self.engage_area:g}: the hysteresis needs release <= engage")
        return self


class Control(Section):
    policy: PolicySettings = Field(default_factory=PolicySettings, description="the controller's mode rules and "
                                   "avoidance laws (one flat section)")
    blind_distance_m: float = setting(0.3, "the forward speed is capped so that speed x measured latency (camera "
                                      "frame -> command) stays below this, m", gt=0)

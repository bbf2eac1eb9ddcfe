"""control's settings: the mode rules every avoidance law shares, and each law's own.

control.policy is one flat section (`--set control.policy.fb_gain=4`), whose keys have one owner
each: the shared mode rules (PolicyShared) or one law (FsvsSettings, ...; a law's keys are named
for it, as flow_balance's fb_*). PolicySettings is their union, so a law reads its own fields from
it. The laws themselves live in services/control/laws/, whose registry must name exactly the
methods listed here (a test checks it): the schema is read by every process, the launcher
included, without importing control.

A Struct cannot inherit fields from two bases, so PolicySettings is made from the parts' fields
(msgspec.defstruct); the type checker is shown it as the subclass of every part it is.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

import msgspec
from msgspec import Meta

from common.settings.base import Mismatch, Section, SpeedLimits

METHODS = ("fsvs", "flow_balance", "radial_flow_balance", "depth_reactive")
Method = Literal["fsvs", "flow_balance", "radial_flow_balance", "depth_reactive"]


class FsvsSettings(Section):
    """fsvs (ours): CEM on the flow-synthesis loss."""

    mu: Annotated[float, Meta(ge=0, le=1, description="forward-speed damping when the centre patch is covered, "
                                                      "fraction of cruise")] = 0.1
    mu_ref_speed: Annotated[float, Meta(gt=0, description="mu was tuned at this cruise speed; above it the damped "
                                                          "speed stays mu x mu_ref_speed, m/s")] = 2.0
    cover_ttc_s: Annotated[float, Meta(gt=0, description="but never slower than reaching the BoC in this long, s")] = \
        15.0
    centre_cov_threshold: Annotated[float, Meta(ge=0, le=1, description="mean mask over the centre patch that "
                                                                        "counts as covered, fraction")] = 0.5
    loss_over: Annotated[Literal["all", "mask", "balanced"], Meta(description="all: every pixel alike (the "
                                                                              "background penalises rotation "
                                                                              "flow); mask: the paper's masked "
                                                                              "pixels only; balanced: mean error "
                                                                              "over the mask + background_weight "
                                                                              "x mean error over the rest")] = "all"
    background_weight: Annotated[float, Meta(ge=0, description="loss_over balanced: weight of the background, "
                                                               "ratio")] = 1.0
    avoid_min_vx: Annotated[float, Meta(ge=0, description="least forward speed while avoiding, m/s (never back up: "
                                                          "the camera cannot see behind)")] = 0.0
    view_cone_deg: Annotated[float, Meta(ge=0, lt=90, description="horizontal motion stays within this angle of "
                                                                  "the optical axis, degrees (the camera's half "
                                                                  "field of view is 45; 0 = off)")] = 40.0
    view_slack: Annotated[float, Meta(ge=0, description="sidestep always allowed, m/s, so a stopped vehicle can "
                                                        "still edge away")] = 0.1
    avoid_max_vz: Annotated[float, Meta(ge=0, description="vertical speed limit while avoiding, m/s (vertical mask "
                                                          "asymmetry is a weak cue)")] = 0.5
    inv_depth_prior: Annotated[float, Meta(gt=0, description="inverse depth where flow cannot tell it, 1/m")] = \
        1.0 / 30.0
    probe_speed: Annotated[float, Meta(ge=0, description="forward speed kept while the BoC's distance is unknown, "
                                                         "m/s, so the flow can measure it")] = 0.5
    cem_samples: Annotated[int, Meta(ge=2, le=65536, description="CEM samples per iteration")] = 256
    cem_top_k: Annotated[int, Meta(ge=1, description="CEM elite samples kept per iteration")] = 32
    cem_iterations: Annotated[int, Meta(ge=1, le=1000, description="CEM iterations per frame (5 leaves soft DoFs "
                                                                   "unconverged on a cold start)")] = 10
    cem_horizon: Annotated[int, Meta(ge=1, le=100, description="CEM horizon, frames")] = 1
    cem_seed: Annotated[Annotated[int, Meta(ge=0)] | None,
                        Meta(description="CEM random seed (null: a fresh one each flight); a fixed one makes replays "
                             "give the same commands")] = 0

    def __post_init__(self):
        _fsvs_rules(self)


def _fsvs_rules(s) -> None:
    if s.cem_top_k > s.cem_samples:
        raise Mismatch("cem_top_k", f"cem_top_k {s.cem_top_k} is more than cem_samples {s.cem_samples}")


class FlowBalanceSettings(Section):
    """flow_balance (the paper's naive baseline); the authors' values (shared/notes/method-facts.md)."""

    fb_gain: Annotated[float, Meta(ge=0, description="k, yaw rate per unit of (wL - wR)/(wL + wR), rad/s")] = 5.0
    fb_speed: Annotated[float, Meta(ge=0, description="constant forward speed, m/s")] = 0.75
    fb_derotate: Annotated[bool, Meta(description="subtract the known yaw flow before balancing (else it feeds "
                                                  "back)")] = True


class RadialFlowBalanceSettings(Section):
    """radial_flow_balance: the balancing law on the desired flow F* = R * M."""

    rfb_gain: Annotated[float, Meta(ge=0, description="k, as flow_balance's (the authors' value), rad/s")] = 7.5
    rfb_speed: Annotated[float, Meta(ge=0, description="constant forward speed, m/s")] = 1.5


class DepthReactiveSettings(Section):
    """depth_reactive: the short-range stereo stand-in."""

    dr_range: Annotated[float, Meta(gt=0, description="the sensor's range (what it reports for nothing), m")] = 10.0
    dr_stop: Annotated[float, Meta(ge=0, description="no forward motion with anything nearer, m")] = 2.0
    dr_speed: Annotated[float, Meta(ge=0, description="forward speed when the way is clear of near returns, m/s")] = 1.0
    dr_gain: Annotated[float, Meta(ge=0, description="yaw rate per unit of closeness asymmetry, rad/s")] = 1.0


LAW_SETTINGS: dict[str, type[Section]] = {"fsvs": FsvsSettings, "flow_balance": FlowBalanceSettings,
                                          "radial_flow_balance": RadialFlowBalanceSettings,
                                          "depth_reactive": DepthReactiveSettings}


def _shared_rules(s) -> None:
    if s.cruise_speed > s.max_speed[0]:  # it would be clamped in silence
        raise Mismatch("cruise_speed", f"cruise_speed {s.cruise_speed:g} m/s is above max_speed[0] "
                       f"{s.max_speed[0]:g}: raise it too (skyservo demo|bench --speed does)")
    if s.release_area > s.engage_area:
        raise Mismatch("release_area", f"release_area {s.release_area:g} is above engage_area "
                       f"{s.engage_area:g}: the hysteresis needs release <= engage")


class PolicyShared(Section):
    """What every method shares: the goal mode, the mode switching, the altitude hold."""

    method: Annotated[Method, Meta(description="the avoidance law, one of services/control/laws/")] = "fsvs"
    cruise_speed: Annotated[float, Meta(gt=0, description="forward speed in goal mode, m/s")] = 2.0
    max_speed: Annotated[SpeedLimits, Meta(description="the command's limits |vx|, |vy|, |vz| in m/s and "
                                                       "|yaw_rate| in rad/s")] = (2.0, 2.0, 1.0, 0.5)
    lam: Annotated[float, Meta(gt=0, description="horizontal exaggeration of the radial flow, ratio (at the "
                                                 "paper's 10 the background outweighs a small mask and the push "
                                                 "comes late)")] = 20.0
    centre_patch: Annotated[float, Meta(gt=0, le=1, description="centre patch side, fraction of the image's width "
                                                                "and height")] = 0.1
    avoid_alt_hold: Annotated[float, Meta(ge=0, description="weight of the altitude P-term in avoid mode, ratio")] = 1.0
    derotate_from: Annotated[Literal["command", "attitude"], Meta(description="the yaw rate taken out of the flow: "
                                                                              "the last command's or the "
                                                                              "attitude's change")] = "command"
    switching: Annotated[Literal["ours", "paper"], Meta(description="ours: hysteresis, near and beyond-the-goal "
                                                                    "rules, side choice; paper: the authors' "
                                                                    "area trigger alone (the like-for-like "
                                                                    "baseline)")] = "ours"
    engage_area: Annotated[float, Meta(ge=0, le=1, description="avoid once the mask covers this fraction of the "
                                                               "image")] = 0.3
    release_area: Annotated[float, Meta(ge=0, le=1, description="stop avoiding below this fraction of the image")] = \
        0.08
    near_engage_s: Annotated[float, Meta(ge=0, description="a BoC nearer than this much flight at cruise speed "
                                                           "engages even as a sliver, s")] = 7.5
    near_min_area: Annotated[float, Meta(ge=0, le=1, description="a near BoC must still cover this fraction of the "
                                                                 "image")] = 0.002
    distance_from_flow: Annotated[bool, Meta(description="estimate a mask's distance from flow depth when "
                                                         "perception gives none (the learned mask)")] = True
    far_release_s: Annotated[float, Meta(gt=0, description="a flow-estimated BoC farther than this much flight at "
                                                           "cruise speed is let go, s")] = 15.0
    range_quantile: Annotated[float, Meta(ge=0, le=1, description="quantile of the masked pixels' inverse depth "
                                                                  "for the estimated distance, fraction")] = 0.5
    goal_margin_m: Annotated[float, Meta(ge=0, description="a BoC is ignored when the goal is nearer by this much "
                                                           "plus the estimate's sigma, m")] = 2.0
    side_wide_frac: Annotated[float, Meta(ge=0, le=1, description="side choice when the mask spans this fraction "
                                                                  "of the image width (0 = off)")] = 0.6
    side_hysteresis_rad: Annotated[float, Meta(ge=0, description="side choice hysteresis, rad")] = 0.2
    side_hold_frames: Annotated[int, Meta(ge=0, description="side choice holds this many frames")] = 5
    side_min_yaw_rate: Annotated[float, Meta(ge=0, description="yaw rate toward the chosen side while the mask is "
                                                               "wide, rad/s")] = 0.25
    side_forget_s: Annotated[float, Meta(ge=0, description="free for longer than this, the next engagement is a "
                                                           "new encounter, s")] = 5.0
    k_yaw: Annotated[float, Meta(ge=0, description="goal mode: yaw rate per heading error, 1/s (saturated at the "
                                                   "yaw limit)")] = 1.0
    k_alt: Annotated[float, Meta(ge=0, description="goal mode: vertical speed per altitude error, 1/s")] = 0.5
    k_approach: Annotated[float, Meta(ge=0, description="goal mode: speed per horizontal distance, 1/s (slow down "
                                                        "at the goal)")] = 0.5

    def __post_init__(self):
        _shared_rules(self)


def _policy_rules(self) -> None:
    _shared_rules(self)
    _fsvs_rules(self)


if TYPE_CHECKING:
    class PolicySettings(PolicyShared, FsvsSettings, FlowBalanceSettings, RadialFlowBalanceSettings,
                         DepthReactiveSettings):
        """control.policy: the shared mode rules and every law's settings, one flat section."""
else:
    PolicySettings = msgspec.defstruct(
        "PolicySettings", [(f.name, f.type, f.default) for part in (PolicyShared, *LAW_SETTINGS.values())
                           for f in msgspec.structs.fields(part)],
        kw_only=True, forbid_unknown_fields=True, module=__name__,
        namespace={"__post_init__": _policy_rules,
                   "__doc__": "control.policy: the shared mode rules and every law's settings, one flat section."})


class Envelope(Section):
    """The safety envelope (services/control/envelope.py): the last layer between the policy and the vehicle."""

    enabled: Annotated[bool, Meta(description="bound every command by the walls seen (false: the policy's command "
                                              "goes out as it is, for ablations only)")] = True
    clearance_m: Annotated[float, Meta(gt=0, description="least distance kept from every wall point seen, vehicle "
                                                         "centre to surface, m")] = 1.5
    memory_s: Annotated[float, Meta(gt=0, description="a wall point not seen again for this long is forgotten, "
                                                      "unless it lies within near_wall_m + clearance_m of the "
                                                      "vehicle (a stalled vehicle measures no distance), s")] = 10.0
    range_sigmas: Annotated[float, Meta(ge=0, description="a distance estimated from flow is taken this many of its "
                                                          "sigmas nearer, ratio")] = 1.0
    seen_s: Annotated[float, Meta(gt=0, description="a direction counts as seen for this long after it left the "
                                                    "camera's view, s; no motion toward one older")] = 2.0
    latency_bound_s: Annotated[float, Meta(gt=0, description="end-to-end latency above which the loop is "
                                                             "overloaded and the vehicle holds position, s")] = 0.35
    latency_recover_s: Annotated[float, Meta(gt=0, description="the latency must stay below the bound this long "
                                                               "before an overloaded vehicle moves again, s")] = 1.0
    near_wall_m: Annotated[float, Meta(gt=0, description="a wall point nearer than this while the vehicle moves "
                                                         "too slowly for parallax starts a retreat, m")] = 3.0
    parallax_speed_mps: Annotated[float, Meta(ge=0, description="below this horizontal speed the flow measures no "
                                                                "depth, m/s")] = 0.3
    retreat_m: Annotated[float, Meta(gt=0, description="a retreat goes this far back along the path flown, m")] = 4.0
    retreat_speed_mps: Annotated[float, Meta(gt=0, description="speed of a retreat, m/s")] = 0.6
    breadcrumb_m: Annotated[float, Meta(gt=0, description="length of the path flown kept for retreats, m")] = 40.0


class Control(Section):
    envelope: Annotated[Envelope, Meta(description="the safety envelope around every command")] = \
        msgspec.field(default_factory=Envelope)
    policy: Annotated[PolicySettings, Meta(description="the controller's mode rules and avoidance laws (one flat "
                                                       "section)")] = msgspec.field(default_factory=PolicySettings)
    blind_distance_m: Annotated[float, Meta(gt=0, description="the forward speed is capped so that speed x "
                                                              "measured latency (camera frame -> command) stays "
                                                              "below this, m")] = 0.3

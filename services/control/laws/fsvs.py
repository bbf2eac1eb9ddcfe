"""fsvs (ours): the CEM search for the velocity whose predicted flow L(Z) v best matches the
desired flow F* = R * M (flow-synthesis visual servoing), with the mu damping, the view cone and
the altitude hold."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from services.control.cem import CEM, CEMConfig
from services.control.flow_depth import with_prior
from services.control.interaction import InteractionQuadratic
from services.control.laws.base import settings_of

if TYPE_CHECKING:
    from services.control.policy import Observation, Policy


@dataclass(frozen=True)
class FsvsSettings:
    mu: float
    mu_ref_speed: float
    cruise_speed: float
    cover_ttc_s: float
    centre_cov_threshold: float
    inv_depth_prior: float
    probe_speed: float
    distance_from_flow: bool
    view_cone_deg: float
    view_slack: float
    avoid_alt_hold: float
    avoid_min_vx: float
    avoid_max_vz: float
    loss_over: str
    background_weight: float
    samples: int = field(metadata={"key": "cem_samples"})
    top_k: int = field(metadata={"key": "cem_top_k"})
    iterations: int = field(metadata={"key": "cem_iterations"})
    horizon: int = field(metadata={"key": "cem_horizon"})
    seed: int | None = field(metadata={"key": "cem_seed"})


class Fsvs:
    name: ClassVar[str] = "fsvs"
    own_trigger: ClassVar[bool] = False

    def __init__(self, policy: Policy):
        self.p, self.s = policy, settings_of(FsvsSettings, policy.cfg)
        s, m, intr = self.s, policy.max_speed, policy.intr
        self.quad = InteractionQuadratic(intr, policy.dt, grid=policy.grid, R=policy.R)
        self._inv_z_buf = np.empty((intr.h, intr.w), np.float32)
        self._prior_buf = np.empty((intr.h, intr.w), np.float32)
        self.cem = CEM(CEMConfig(
            n_samples=s.samples, top_k=s.top_k, iterations=s.iterations, horizon=s.horizon, seed=s.seed,
            lower=(s.avoid_min_vx, -m[1], -min(m[2], s.avoid_max_vz), -m[3]),
            upper=(m[0], m[1], min(m[2], s.avoid_max_vz), m[3])))

    def reset(self) -> None:
        self.cem.reset()  # the last encounter's solution says nothing about this one

    def _loss_weights(self, mask: np.ndarray) -> np.ndarray | None:
        if self.s.loss_over == "all":
            return None
        if self.s.loss_over == "mask":
            return mask
        bg = 1.0 - mask
        return mask / max(float(mask.sum()), 1.0) + self.s.background_weight * bg / max(float(bg.sum()), 1.0)

    def command(self, obs: Observation, centre_cov: float, diag: dict) -> np.ndarray:
        c, p = self.s, self.p
        mask = obs.mask.astype(np.float32, copy=False)
        v_body = p.velocity_body(obs)
        speed = float(np.linalg.norm(v_body))
        yaw_seen = p.yaw_rate_seen(obs)
        prior = c.inv_depth_prior
        if obs.boc_distance_m is not None and obs.boc_distance_m > 0:
            # what we know about the building beats a generic prior on its own pixels
            prior = self._prior_buf
            prior.fill(c.inv_depth_prior)
            np.copyto(prior, np.float32(1.0 / obs.boc_distance_m), where=mask >= 0.5)
        if obs.flow is not None:
            # the velocity's own norm is the speed, so this is the inverse depth the distance used
            inv_z = with_prior(p.flow_inverse_depth(obs), prior, out=self._inv_z_buf)
        else:
            inv_z = np.broadcast_to(np.asarray(prior, dtype=np.float32), mask.shape)
        # == quadratic_terms(interaction_matrix(...), R * M, w) without materialising L or R * M
        A, b, c0 = self.quad.radial_terms(inv_z, mask, self._loss_weights(mask))
        t0 = time.perf_counter()
        v, loss = self.cem.solve(A, b, c0)
        diag["cem_ms"] = 1e3 * (time.perf_counter() - t0)
        diag["loss"] = loss
        diag["speed"] = speed
        diag["yaw_rate_derot"] = yaw_seen
        v = v.copy()
        if centre_cov >= c.centre_cov_threshold:
            # the radial flow always asks for full speed at the building: only this holds it back
            vmax = float(v[0])
            v[0] *= c.mu * min(1.0, c.mu_ref_speed / max(c.cruise_speed, 1e-6))  # the same damped speed above it
            if p.boc is not None and c.cover_ttc_s > 0:
                # a covered centre far away is still seconds off: approach its near end (distance - 2 sigma) no
                # slower than reaching it in cover_ttc_s (at 4 m/s, mu alone timed out at a median 0.1 m/s)
                v[0] = max(float(v[0]), min(vmax, (p.boc[0] - 2.0 * p.boc[1]) / c.cover_ttc_s))
            unmeasured = c.distance_from_flow and p.boc is None
            if obs.boc_distance_m is None and unmeasured and speed < c.probe_speed:
                v[0] = max(float(v[0]), min(c.probe_speed, float(p.max_speed[0])))  # move to see depth
        if c.view_cone_deg > 0:
            lim = math.tan(math.radians(c.view_cone_deg)) * max(float(v[0]), 0.0) + c.view_slack
            diag["sidestep_cut"] = float(abs(v[1]) - lim) if abs(v[1]) > lim else 0.0
            v[1] = float(np.clip(v[1], -lim, lim))
        if obs.goal_enu is not None and c.avoid_alt_hold > 0:
            # Added, not replaced: the CEM's vz is bounded to avoid_max_vz, so the P-term wins
            # once the altitude error exceeds ~avoid_max_vz / k_alt and the vehicle cannot
            # drift off the goal altitude on a spurious vertical mask asymmetry.
            v[2] = np.clip(v[2] + c.avoid_alt_hold * p.vz_hold(obs), -p.max_speed[2], p.max_speed[2])
        return v

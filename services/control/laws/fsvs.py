"""fsvs (ours): the CEM search for the velocity whose predicted flow L(Z) v best matches the
desired flow F* = R * M (flow-synthesis visual servoing), with the mu damping, the view cone and
the altitude hold."""
from __future__ import annotations

import math
import time

import numpy as np

from common.settings import FsvsSettings
from services.control.cem import CEM, CEMConfig
from services.control.flow_depth import with_prior
from services.control.interaction import InteractionQuadratic
from services.control.laws.base import Law
from services.control.observation import Frame, Setup


class Fsvs(Law):
    name = "fsvs"
    Settings = FsvsSettings

    def __init__(self, setup: Setup, settings: FsvsSettings):
        super().__init__(setup, settings)
        s, m, intr = settings, setup.max_speed, setup.intr
        self.quad = InteractionQuadratic(intr, setup.dt, grid=setup.grid, R=setup.R)
        self._inv_buf = np.empty((intr.h, intr.w), np.float32)
        self._inv_z_buf = np.empty((intr.h, intr.w), np.float32)
        self._prior_buf = np.empty((intr.h, intr.w), np.float32)
        self.cem = CEM(CEMConfig(
            n_samples=s.cem_samples, top_k=s.cem_top_k, iterations=s.cem_iterations, horizon=s.cem_horizon,
            seed=s.cem_seed, lower=(s.avoid_min_vx, -m[1], -min(m[2], s.avoid_max_vz), -m[3]),
            upper=(m[0], m[1], min(m[2], s.avoid_max_vz), m[3])))
        # settings-only factors, worked out once: mu's damping at this cruise speed, the view cone's slope
        self._damp = s.mu * min(1.0, s.mu_ref_speed / max(setup.cruise_speed, 1e-6))
        self._cone_slope = math.tan(math.radians(s.view_cone_deg))

    def reset(self) -> None:
        self.cem.reset()  # the last encounter's solution says nothing about this one

    def _loss_weights(self, mask: np.ndarray) -> np.ndarray | None:
        if self.s.loss_over == "all":
            return None
        if self.s.loss_over == "mask":
            return mask
        bg = 1.0 - mask
        # float64 sums: numpy sums float32 in chunks whose grouping follows the buffer (the loss feeds the CEM)
        m_sum, bg_sum = float(mask.sum(dtype=np.float64)), float(bg.sum(dtype=np.float64))
        return mask / max(m_sum, 1.0) + self.s.background_weight * bg / max(bg_sum, 1.0)

    def command(self, frame: Frame, diag: dict) -> np.ndarray:
        c, setup, obs = self.s, self.setup, frame.obs
        m = setup.max_speed
        assert obs.mask is not None  # a law is asked only with a mask
        mask = obs.mask.astype(np.float32, copy=False)
        speed = float(np.linalg.norm(frame.velocity))
        prior = c.inv_depth_prior
        if obs.boc_distance_m is not None and obs.boc_distance_m > 0:
            # what we know about the building beats a generic prior on its own pixels
            prior = self._prior_buf
            prior.fill(c.inv_depth_prior)
            np.copyto(prior, np.float32(1.0 / obs.boc_distance_m), where=mask >= 0.5)
        if obs.flow is not None:
            # the velocity's own norm is the speed, so this is the inverse depth the distance used
            # (h, w) float32 metric inverse depth, NaN where the flow cannot tell
            inv_z = with_prior(setup.depth.metric(obs.flow, frame.velocity, frame.yaw_rate, out=self._inv_buf), prior,
                               out=self._inv_z_buf)
        else:
            inv_z = np.broadcast_to(np.asarray(prior, dtype=np.float32), mask.shape)
        # == quadratic_terms(interaction_matrix(...), R * M, w) without materialising L or R * M
        A, b, c0 = self.quad.radial_terms(inv_z, mask, self._loss_weights(mask))
        t0 = time.perf_counter()
        v, loss = self.cem.solve(A, b, c0)
        diag["cem_ms"] = 1e3 * (time.perf_counter() - t0)
        diag["loss"] = loss
        diag["speed"] = speed
        diag["yaw_rate_derot"] = frame.yaw_rate
        if frame.centre_cov >= c.centre_cov_threshold:
            # the radial flow always asks for full speed at the building: only this holds it back
            vmax = float(v[0])
            v[0] *= self._damp  # the same damped speed above it
            boc = frame.boc
            if boc is not None and c.cover_ttc_s > 0:
                # a covered centre far away is still seconds off: approach its near end (distance - 2 sigma) no
                # slower than reaching it in cover_ttc_s (at 4 m/s, mu alone timed out at a median 0.1 m/s)
                v[0] = max(float(v[0]), min(vmax, (boc[0] - 2.0 * boc[1]) / c.cover_ttc_s))
            unmeasured = setup.distance_from_flow and boc is None
            if obs.boc_distance_m is None and unmeasured and speed < c.probe_speed:
                v[0] = max(float(v[0]), min(c.probe_speed, float(m[0])))  # move to see depth
        if c.view_cone_deg > 0:
            lim = self._cone_slope * max(float(v[0]), 0.0) + c.view_slack
            diag["sidestep_cut"] = float(abs(v[1]) - lim) if abs(v[1]) > lim else 0.0
            v[1] = float(np.clip(v[1], -lim, lim))
        if setup.avoid_alt_hold > 0:
            # Added, not replaced: the CEM's vz is bounded to avoid_max_vz, so the P-term wins
            # once the altitude error exceeds ~avoid_max_vz / k_alt and the vehicle cannot
            # drift off the goal altitude on a spurious vertical mask asymmetry.
            v[2] = np.clip(v[2] + setup.avoid_alt_hold * frame.vz_hold, -m[2], m[2])
        return v

"""The timing worker of `python -m deploy.studies.control_speed`, run as a script with one source tree
on PYTHONPATH: it imports only that tree's `common` and `services` (never `deploy`, which the other
revision's export lacks), so the policy it times is that tree's.

    python deploy/studies/policy_worker.py SEED POLICY_JSON

It prints the path of the policy module it imported, then answers each line `n` on stdin with n
frames' [[total_ms ...], [cem_ms ...]] of Policy.step in avoid mode.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np

W, H, HFOV, DT = 320, 240, 90.0, 0.1
V_BODY, YAW_RATE = np.array([1.5, 0.2, 0.0]), 0.1
N_VARIANTS = 8  # frames cycled through, so nothing is cached across identical inputs


def synthetic_frames(n: int = N_VARIANTS, seed: int = 0):
    """n (mask, flow) pairs: a soft blob drifting about the centre, a building ~15 m, the rest ~60 m."""
    from common.camera import Intrinsics
    intr = Intrinsics.from_hfov(W, H, HFOV)
    rng = np.random.default_rng(seed)
    x, y = intr.normalized_grid()
    fx, fy = intr.fx * DT, intr.fy * DT
    out = []
    for _ in range(n):
        cx, cy = rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1)
        r = np.hypot((x - cx) / 0.62, (y - cy) / 0.6)  # ~40 % of a 90 deg image
        mask = (1.0 / (1.0 + np.exp((r - 1.0) / 0.05))).astype(np.float32)
        inv_z = np.where(mask > 0.5, 1 / rng.uniform(12, 18), 1 / 60.0).astype(np.float32)
        vx, vy, vz = V_BODY
        u = fx * (inv_z * (x * vx - vy) - YAW_RATE * (1 + x * x))
        v = fy * (inv_z * (y * vx - vz) - YAW_RATE * x * y)
        flow = np.stack([u, v], axis=-1) + rng.normal(0, 0.15, (H, W, 2))
        out.append((mask, flow.astype(np.float32)))
    return intr, out


def observation(mask, flow):
    from common.geometry import body_frd_to_enu
    try:
        from services.control.observation import Observation
    except ImportError:  # --compare-with a revision from before services/control/observation.py
        from services.control.policy import Observation
    yaw = 0.3
    return Observation(mask=mask, flow=flow, boc_distance_m=None, track_id=None,
                       position_enu=np.array([0.0, 0.0, 30.0]), yaw_enu=yaw,
                       velocity_enu=body_frd_to_enu(*V_BODY, yaw), goal_enu=np.array([200.0, 60.0, 30.0]),
                       last_command=np.array([*V_BODY, YAW_RATE]), flow_yaw_rate=YAW_RATE)


def worker(seed: int, policy_cfg: dict) -> None:
    from services.control import policy as module
    intr, frames = synthetic_frames(seed=seed)
    obs = [observation(m, f) for m, f in frames]
    # no settings: the constructor every revision has
    if policy_cfg:  # a revision's own settings class: PolicyConfig before the schema, PolicySettings after
        settings = getattr(module, "PolicyConfig", None) or module.PolicySettings
        policy = module.Policy(intr, DT, settings(**policy_cfg))
    else:
        policy = module.Policy(intr, DT)
    print(json.dumps(module.__file__), flush=True)
    i = 0
    for line in sys.stdin:
        tot, cem = [], []
        for _ in range(int(line)):
            o = obs[i % len(obs)]
            i += 1
            t0 = time.perf_counter()
            d = policy.step(o)
            tot.append(1e3 * (time.perf_counter() - t0))
            if d.mode != "avoid":
                raise SystemExit(f"frame {i}: mode {d.mode}, not avoid")
            cem.append(d.diagnostics["cem_ms"])
        print(json.dumps([tot, cem]), flush=True)


if __name__ == "__main__":
    worker(int(sys.argv[1]), json.loads(sys.argv[2]))

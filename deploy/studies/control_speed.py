"""Time control's Policy.step in avoid mode on synthetic frames: total, CEM, and the rest.

    .venv/bin/python -m deploy.studies.control_speed [--frames 200] [--compare-with GITREV]

The frames look like a learned-mask flight (no BoC distance, so distance-from-flow runs): a
320x240 soft mask over ~40 % of the image including the centre, forward-motion flow with
yaw and noise. --compare-with times another revision's services in a second process; the
two alternate in rounds so that load from whatever else runs on the machine hits both.
Each side is a worker process started from this file with its tree on PYTHONPATH (checked by
the path of the policy module it imported). The other revision is unpacked with git archive
into a temporary folder, so the shared repository and its worktree list are left alone.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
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


def worker() -> None:
    """Name the policy module it timed, then answer each 'n' on stdin with n frames' [total_ms, cem_ms]."""
    from services.control import policy as module
    intr, frames = synthetic_frames()
    obs = [observation(m, f) for m, f in frames]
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


class Side:
    def __init__(self, label: str, tree: Path):
        env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        self.label, self.tot, self.cem = label, [], []
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker"], cwd=tree, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.module = json.loads(self.proc.stdout.readline() or "null")
        if not self.module or not self.module.startswith(str(tree)):
            raise SystemExit(f"{label}: worker imported {self.module}, not from {tree}")

    def run(self, n: int, keep: bool = True) -> None:
        self.proc.stdin.write(f"{n}\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"{self.label}: worker died")
        tot, cem = json.loads(line)
        if keep:
            self.tot += tot
            self.cem += cem

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def pct(a, q: float) -> float:
    return float(np.percentile(a, q))


def report(side: Side) -> None:
    rest = np.subtract(side.tot, side.cem)
    print(f"{side.label} ({side.module}): {len(side.tot)} frames, ms p50 / p95")
    for name, a in (("total", side.tot), ("cem", side.cem), ("rest", rest)):
        print(f"  {name:5s} {pct(a, 50):7.2f} / {pct(a, 95):7.2f}")


def export_tree(rev: str, dest: Path) -> None:
    """The services and common packages of rev, unpacked into dest (the repository is not touched)."""
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "common", "services"], check=True,
                          capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=10, help="alternations with --compare-with")
    ap.add_argument("--compare-with", metavar="GITREV")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        return worker()
    with tempfile.TemporaryDirectory(prefix="control_speed_") as tmp:
        sides = [Side("this tree", ROOT)]
        if a.compare_with:
            export_tree(a.compare_with, Path(tmp))
            sides.append(Side(a.compare_with, Path(tmp)))
        rounds = a.rounds if a.compare_with else 1
        per = [a.frames // rounds + (r < a.frames % rounds) for r in range(rounds)]
        for s in sides:
            s.run(20, keep=False)  # warm-up: first-call imports and allocations
        for n in per:
            for s in sides:
                s.run(n)
        for s in sides:
            s.close()
            report(s)
        if a.compare_with:
            new, old = sides
            for name, f in (("total", lambda s: s.tot), ("cem", lambda s: s.cem),
                            ("rest", lambda s: np.subtract(s.tot, s.cem))):
                r = statistics.median(f(old)) / statistics.median(f(new))
                print(f"p50 {name}: {a.compare_with} / this tree = {r:.2f}x")


if __name__ == "__main__":
    main()

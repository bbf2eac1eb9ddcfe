"""Time control's Policy.step in avoid mode on synthetic frames: total, CEM, and the rest.

    python -m deploy.studies.control_speed [--frames 200] [--compare-with GITREV]

The frames look like a learned-mask flight (no BoC distance, so distance-from-flow runs): a
320x240 soft mask over ~40 % of the image including the centre, forward-motion flow with
yaw and noise (deploy/studies/policy_worker.py). --compare-with times another revision's services
in a second process; the two alternate in rounds (A B B A ...) so that load from whatever else runs
on the machine hits both. Each side is a worker process with its tree on PYTHONPATH (checked by
the path of the policy module it imported). The other revision is unpacked with git archive into a
temporary folder, so the shared repository and its worktree list are left alone. The config's
control.policy settings (--set control.policy.KEY=VALUE) go to both sides. Writes
control_speed.json into --out.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from deploy.args import ROOT, Parser, positive_int
from deploy.bench import harness

WORKER = Path(__file__).resolve().with_name("policy_worker.py")


class Side:
    def __init__(self, label: str, tree: Path, seed: int, policy_cfg: dict):
        env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        self.label, self.tot, self.cem = label, [], []
        self.proc = subprocess.Popen([sys.executable, str(WORKER), str(seed), json.dumps(policy_cfg)], cwd=tree,
                                     env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.module = json.loads(self.proc.stdout.readline() or "null")
        if not self.module or not self.module.startswith(str(tree)):
            raise SystemExit(f"{label}: worker imported {self.module}, not from {tree}")

    def run(self, n: int, keep: bool = True) -> dict:
        self.proc.stdin.write(f"{n}\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"{self.label}: worker died")
        tot, cem = json.loads(line)
        if keep:
            self.tot += tot
            self.cem += cem
        return {"frames": n, "total_p50_ms": round(statistics.median(tot), 3),
                "cem_p50_ms": round(statistics.median(cem), 3)}

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def pct(a, q: float) -> float:
    return float(np.percentile(a, q))


def parts(side: Side) -> dict:
    return {"total": side.tot, "cem": side.cem, "rest": list(np.subtract(side.tot, side.cem))}


def report(side: Side) -> dict:
    print(f"{side.label} ({side.module}): {len(side.tot)} frames, ms p50 / p95")
    out = {"module": side.module, "frames": len(side.tot)}
    for name, a in parts(side).items():
        print(f"  {name:5s} {pct(a, 50):7.2f} / {pct(a, 95):7.2f}")
        out[name] = {"p50_ms": round(pct(a, 50), 3), "p95_ms": round(pct(a, 95), 3)}
    return out


def export_tree(rev: str, dest: Path) -> None:
    """The services and common packages of rev, unpacked into dest (the repository is not touched)."""
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "common", "services"], check=True,
                          capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)


def run(*, frames: int = 200, rounds: int = 10, compare_with: str | None = None, out: str = "out/control_speed",
        seed: int = 0, config: harness.ConfigOptions = harness.DEFAULT_CONFIG) -> dict:
    """Time this tree (and compare_with's); control_speed.json's content."""
    command = harness.command(parser(), locals())
    policy_cfg = config.load()["control"]["policy"]
    with tempfile.TemporaryDirectory(prefix="control_speed_") as tmp:
        sides = {"this tree": Side("this tree", ROOT, seed, policy_cfg)}
        if compare_with:
            export_tree(compare_with, Path(tmp))
            sides[compare_with] = Side(compare_with, Path(tmp), seed, policy_cfg)
        rounds = rounds if compare_with else 1
        per = [frames // rounds + (r < frames % rounds) for r in range(rounds)]
        for s in sides.values():
            s.run(20, keep=False)  # warm-up: first-call imports and allocations
        runs = harness.abba(list(sides), rounds, lambda label, r: sides[label].run(per[r]), "control speed")
        rep = {"command": command, "frames": frames, "runs": runs, "sides": {}}
        for label, s in sides.items():
            s.close()
            rep["sides"][label] = report(s)
    if compare_with:
        new, old = (parts(s) for s in sides.values())
        rep["ratio_p50"] = {}
        for name in new:
            r = statistics.median(old[name]) / statistics.median(new[name])
            rep["ratio_p50"][name] = round(r, 3)
            print(f"p50 {name}: {compare_with} / this tree = {r:.2f}x")
    harness.write(out, "control_speed", rep)
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.control_speed", __doc__)
    ap.add_argument("--frames", type=positive_int, help="frames timed on each side")
    ap.add_argument("--compare-with", metavar="GITREV", help="also time this revision's services")
    return harness.add_options(ap, run, rounds="alternations with --compare-with",
                               seed="seed of the synthetic frames")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())

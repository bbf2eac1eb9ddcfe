"""Where the airframe gives out: the ground speed it holds into a steady headwind, and the tilt.

    python -m deploy.studies.wind_limit [--speeds 4 6 8] [--winds 0 3 5 7 10 12 14 16]

The rigid airframe alone (no stack): a forward setpoint of each speed into a headwind of each
strength for 20 s; what it holds over the last 5 s. Below the tilt limit the velocity loop's
integrator takes the wind and the speed is held; at the limit drag wins and the vehicle falls short
of its setpoint: that is physics, not a failure of the loop (a bench reports those runs apart).
Also the hover in a 6 m/s crosswind (the issue's test) with gusts of 0, 1, 2 and 3 m/s: the spread
of the position after the first second. Writes wind_limit.json and .png into --out.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from deploy.args import Parser, positive
from deploy.bench import harness
from sim_bridge.airframe import AirframeParams, RigidVehicle
from sim_bridge.wind import Wind

DT = 0.02


def hold(speed: float, wind: float, seconds: float = 20.0) -> dict:
    v = RigidVehicle([0.0, 0.0, 20.0], 0.0, max_hspeed=30.0)
    w = Wind(wind, 0.0)  # from the east, the vehicle flies east: a headwind
    vx, tilt = [], []
    for k in range(round(seconds / DT)):
        v.wind = w.step(DT, v.position, v.velocity)
        v.step((speed, 0.0, 0.0, 0.0), DT)
        if k * DT >= seconds - 5.0:
            vx.append(v.velocity[0])
            tilt.append(math.degrees(math.acos(min(1.0, v.R[2, 2]))))
    held = float(np.mean(vx))
    return {"speed": speed, "wind": wind, "held_mps": round(held, 3), "tilt_deg": round(float(np.mean(tilt)), 2),
            "holds": bool(abs(held - speed) < 0.05 * speed)}


def hover_spread(sigma: float, seeds: int = 5) -> dict:
    drifts = []
    for seed in range(seeds):
        w, v = Wind(6.0, math.pi / 2, sigma, seed=seed), RigidVehicle([0.0, 0.0, 10.0], 0.0)
        pos = []
        for _ in range(round(11.0 / DT)):
            v.wind = w.step(DT, v.position, v.velocity)
            v.step((0.0, 0.0, 0.0, 0.0), DT)
            pos.append(v.position[:2].copy())
        p = np.array(pos)
        drifts.append(float(np.linalg.norm(p[round(1 / DT):] - p[round(1 / DT)], axis=1).max()))
    return {"gust_sigma": sigma, "max_drift_m": round(max(drifts), 3),
            "median_drift_m": round(float(np.median(drifts)), 3)}


def run(*, speeds: tuple[float, ...] = (4.0, 6.0, 8.0), winds: tuple[float, ...] = (0, 3, 5, 7, 10, 12, 14, 16),
        out: str = "out/wind_limit", config: harness.ConfigOptions = harness.LOCKSTEP) -> dict:
    """wind_limit.json's content."""
    command = harness.command(parser(), locals())
    p = AirframeParams()
    rows = [hold(float(s), float(w)) for s in speeds for w in winds]
    limit = {str(s): min((r["wind"] for r in rows if r["speed"] == s and not r["holds"]), default=None)
             for s in speeds}
    rep = {"command": command, "top_speed": p.top_speed, "tilt_max_deg": p.tilt_max_deg,
           "headwind": rows, "first_headwind_not_held": limit,
           "hover_6mps_crosswind": [hover_spread(s) for s in (0.0, 1.0, 2.0, 3.0)]}
    harness.write(out, "wind_limit", rep, plot)
    for s in speeds:
        print(f"{s:g} m/s into a headwind: held up to {max(r['wind'] for r in rows if r['speed'] == s and r['holds'])}"
              f" m/s of wind; first not held: {limit[str(s)]} m/s")
    for h in rep["hover_6mps_crosswind"]:
        print(f"hover in a 6 m/s crosswind, gusts sigma {h['gust_sigma']:g}: drift after 1 s at most "
              f"{h['max_drift_m']} m (median of 5 seeds {h['median_drift_m']} m)")
    return rep


def plot(rep: dict, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for s in sorted({r["speed"] for r in rep["headwind"]}):
        rows = [r for r in rep["headwind"] if r["speed"] == s]
        ax.plot([r["wind"] for r in rows], [r["held_mps"] for r in rows], "o-", label=f"setpoint {s:g} m/s")
    ax.set_xlabel("headwind, m/s")
    ax.set_ylabel("ground speed held, m/s")
    ax.set_title(f"rigid airframe, tilt limit {rep['tilt_max_deg']:g} deg, top airspeed {rep['top_speed']:g} m/s")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.wind_limit", __doc__)
    ap.add_argument("--speeds", type=positive, nargs="+", help="forward setpoints, m/s")
    ap.add_argument("--winds", type=float, nargs="+", help="headwinds, m/s")
    return harness.add_options(ap, run)


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())

"""Kill a service with SIGKILL mid-flight and measure what the supervisor makes of it.

    python -m deploy.studies.faults [--scene scenes/head_on.yaml] [--kill perception,control,vehicle_io,router]
                                    [--kill-at 10] [--timing realtime] [--out out/faults]

For each victim: one flight, the victim killed `--kill-at` seconds after the start. From the
setpoints reaching the sim (the launcher's own subscription): when the vehicle began to hover
(the first failsafe setpoint, or SETPOINT_LOSS_S after the last real one when none arrive at
all), when real setpoints came back, and whether the flight still reached its goal. For the
router, also when every service answered a stats query again. faults.json + faults.png.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import zenoh
from tqdm import tqdm

from common.messages import DecodeError, VelocityCommand, decode
from deploy.args import SCENES, Parser, UsageError, positive
from deploy.bench import harness
from deploy.stack.launcher import Stack
from sim_bridge.scene import load_scene

SETPOINT_LOSS_S = 0.5  # sim_bridge hovers when no setpoint arrived for this long (sim_bridge/node.py)
VICTIMS = ("perception", "control", "vehicle_io", "router")


class SetpointLog:
    """Every setpoint the sim is sent, as (arrival time.monotonic(), failsafe)."""

    def __init__(self, stack: Stack):
        self._sub = stack.session.declare_subscriber(stack.key("setpoint"), zenoh.handlers.FifoChannel(8192))
        self.items: list[tuple[float, bool]] = []

    def poll(self) -> None:
        while (s := self._sub.handler.try_recv()) is not None:
            try:
                self.items.append((time.monotonic(), decode(s.payload.to_bytes(), VelocityCommand).failsafe))
            except DecodeError:
                pass


def outage(items: list[tuple[float, bool]], t_kill: float) -> dict:
    """Hover start and resume, in seconds after the kill, from the setpoint log."""
    real = [t for t, fs in items if not fs]
    before = [t for t in real if t <= t_kill]
    after = [t for t in real if t > t_kill]
    last = before[-1] if before else t_kill
    # real setpoints may go on briefly after the kill (frames already in flight): the outage is the
    # first gap longer than the sim's setpoint-loss time
    resume = None
    for t in after:
        if t - last > SETPOINT_LOSS_S:
            resume = t
            break
        last = t
    fail = [t for t, fs in items if fs and t > t_kill]
    hover = min([last + SETPOINT_LOSS_S] + [t for t in fail if t < (resume or float("inf"))][:1])
    return {"hover_after_kill_s": round(hover - t_kill, 3),
            "resume_after_kill_s": None if resume is None else round(resume - t_kill, 3),
            "hover_s": None if resume is None else round(resume - hover, 3)}


def _all_answer(stack: Stack, timeout_s: float) -> float | None:
    """Seconds until every service answers a stats query again (after a router restart)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            if set(stack.services) <= set(stack.stats(0.5)):
                return time.monotonic() - t0
        except zenoh.ZError:
            pass
        time.sleep(0.1)
    return None


def fly_with_fault(cfg: dict, scene_path: Path, victim: str, kill_at_s: float, out: Path,
                   timeout_s: float = 300.0) -> dict:
    scene = load_scene(scene_path)
    with Stack(cfg, scene_path, out) as stack:
        log = SetpointLog(stack)
        stack.begin(scene)
        t0 = time.monotonic()
        while time.monotonic() - t0 < kill_at_s:
            log.poll()
            time.sleep(0.02)
        t_kill = time.monotonic()
        stack.kill(victim)
        reconnect = _all_answer(stack, 60.0) if victim == "router" else None
        result = stack.wait_done(timeout_s, observer=log.poll)
        log.poll()
        sup = stack.supervision()
    row = {"victim": victim, "kill_at_s": kill_at_s, **outage(log.items, t_kill),
           "restarts": sup["restarts"].get(victim, 0), "gave_up": sup["gave_up"],
           "success": result["success"], "collided": result["collided"], "min_dist_m": result["min_dist_m"],
           "sim_time_s": result["sim_time_s"]}
    if victim == "router":
        row["all_services_answer_after_restart_s"] = None if reconnect is None else round(reconnect, 3)
    (out / "fault.json").write_text(json.dumps({**row, "supervisor": sup}, indent=2))
    return row


def plot(runs: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 0.6 + 0.6 * len(runs)))
    span = max([r["resume_after_kill_s"] or r["hover_after_kill_s"] for r in runs] + [0.1])
    ax.set_xlim(0, span * 1.6)
    for i, r in enumerate(runs):
        ax.barh(i, r["hover_after_kill_s"], color="tab:green", alpha=0.4)
        if r["resume_after_kill_s"] is not None:
            ax.barh(i, r["hover_s"], left=r["hover_after_kill_s"], color="tab:red")
            ax.text(r["resume_after_kill_s"] + 0.02 * span, i, f"resumed {r['resume_after_kill_s']:.1f} s, "
                    f"{'goal' if r['success'] else 'FAILED'}", va="center", fontsize=8)
    ax.set_yticks(range(len(runs)), [r["victim"] for r in runs])
    ax.set_xlabel("seconds after SIGKILL (green: still flying, red: hovering)")
    ax.set_title("Killed mid-flight, restarted by the supervisor")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(*, scene: str = str(SCENES / "head_on.yaml"), kill: str = ",".join(VICTIMS), kill_at: float = 10.0,
        perception: str = "learned", out: str = "out/faults", seed: int = 0,
        config: harness.ConfigOptions = harness.REALTIME) -> dict:
    """One flight per victim; faults.json's content (every run's `success` is the verdict)."""
    command = harness.command(parser(), locals())
    victims = [v for v in kill.split(",") if v]
    unknown = [v for v in victims if v not in VICTIMS]
    if unknown or not victims:
        raise UsageError(f"--kill {kill}: unknown service {', '.join(unknown) or 'none given'} "
                         f"(known: {', '.join(VICTIMS)})")
    cfg = config.load(seed=seed)
    cfg["perception"]["mask_backend"] = perception
    out = Path(out)
    runs = []
    for victim in tqdm(victims, desc="faults", unit="flight"):
        r = fly_with_fault(cfg, Path(scene), victim, kill_at, out / victim)
        runs.append(r)
        print(json.dumps(r), flush=True)
    rep = {"command": command, "scene": scene, "timing": cfg["timing"]["mode"], "perception": perception,
           "runs": runs}
    harness.write(out, "faults", rep, lambda rep, path: plot(rep["runs"], path))
    print("\n| killed | hover after kill [s] | hover [s] | resumed after kill [s] | restarts | goal |")
    print("|---|---|---|---|---|---|")
    for r in runs:
        print(f"| {r['victim']} | {r['hover_after_kill_s']} | {r['hover_s']} | {r['resume_after_kill_s']} | "
              f"{r['restarts']} | {'yes' if r['success'] else 'NO'} |")
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.faults", __doc__)
    ap.add_argument("--scene", help="scene file")
    ap.add_argument("--kill", help="comma-separated victims, one flight each")
    ap.add_argument("--kill-at", type=positive, help="seconds after the start")
    ap.add_argument("--perception", choices=["learned", "oracle"], help="mask backend")
    return harness.add_options(ap, run)


def main(argv=None) -> int:
    return harness.main(parser(), run, argv, passed=lambda rep: all(r["success"] for r in rep["runs"]))


if __name__ == "__main__":
    sys.exit(main())

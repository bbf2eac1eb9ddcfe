"""`python -m deploy.studies.priority`: what a raised scheduling priority of the vehicle-side chain buys
under CPU load, as ratios in one run.

Rounds alternate (ABBA) the `skyservo latency` flight with the router, perception, control and
vehicle_io as started ("plain": nice 0, policy other) and raised ("priority": --policy, --rt-priority,
--nice, the scheduling settings), with --load busy processes at normal priority beside them, the same
scene, duration and --cpus. The sim keeps normal priority in both: it is the world. End to end
(camera stamp -> applied by the sim) p50 / p95 / p99 and the frames lost; writes priority.json and
priority.png into --out. Raising the priority needs root or CAP_SYS_NICE: without, the first priority
flight refuses in one line.
"""
from __future__ import annotations

import dataclasses
import sys
import tempfile
from pathlib import Path

from deploy.args import CPUS_HELP, SCENES, Parser, finite
from deploy.bench import harness, latency
from sim_bridge.scene import load_scene

METRICS = ("end_to_end_p50_ms", "end_to_end_p95_ms", "end_to_end_p99_ms", "frames_lost")
PLAIN = ("scheduling.nice=0", "scheduling.policy=other")


def flight(scene: str, out: Path, duration_s: float, load: int, cpus: float | None, sets: tuple[str, ...],
           seed: int, config: harness.ConfigOptions) -> dict:
    config = dataclasses.replace(config, set=(*config.set, *sets))
    rep = latency.run(scene=scene, duration=duration_s, perception="learned", load=load, cpus=cpus, out=str(out),
                      seed=seed, config=config)
    e2e, d = rep["end_to_end"], rep["dropped"]
    return {"end_to_end_p50_ms": e2e["p50_ms"], "end_to_end_p95_ms": e2e["p95_ms"],
            "end_to_end_p99_ms": e2e["p99_ms"], "frames": e2e["n"],
            "frames_lost": sum(v for k, v in d.items() if k != "counters") + d.get("counters", 0),
            "load_average": rep["load_average"][0]}


def run(*, scene: str = str(SCENES / "default.yaml"), rounds: int = 2, duration: float = 20.0, load: int = 2,
        cpus: float | None = None, policy: str = "rr", rt_priority: int = 1, nice: int = -5,
        out: str = "out/priority", seed: int = 0, config: harness.ConfigOptions = harness.REALTIME) -> dict:
    """The rounds; priority.json's content."""
    command = harness.command(parser(), locals())
    raised = (f"scheduling.policy={policy}", f"scheduling.rt_priority={rt_priority}", f"scheduling.nice={nice}")
    dataclasses.replace(config, set=(*config.set, *raised)).load(timing="realtime")  # a bad value: before flying
    name = load_scene(scene).name
    with tempfile.TemporaryDirectory(prefix="skyservo-priority-") as tmp:
        def measure(mode: str, r: int) -> dict:
            return flight(scene, Path(tmp) / f"{mode}{r}", duration, load, cpus,
                          raised if mode == "priority" else PLAIN, seed, config)
        runs = harness.abba(("plain", "priority"), rounds, measure, "priority")
    med = harness.medians(runs)
    ratio = harness.ratios(med["priority"], med["plain"], METRICS)
    what = f"{policy} {rt_priority}" if policy != "other" else f"nice {nice}"
    rep = {"command": command, "scene": name, "rounds": rounds, "duration_s": duration, "load": load, "cpus": cpus,
           "priority": {"policy": policy, "rt_priority": rt_priority, "nice": nice}, "runs": runs, "median": med,
           "ratio_priority_over_plain": ratio}
    harness.write(out, "priority", rep, lambda rep, path: harness.ratio_bars(
        rep["ratio_priority_over_plain"], f"chain at {what} over as started (median of the rounds)",
        f"priority under --load {load}, {rounds} alternating rounds, {name}", path))
    for n in METRICS:
        print(f"{n:20s} plain {med['plain'][n]:>8.1f} {what} {med['priority'][n]:>8.1f} ratio {ratio[n]}")
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.priority", __doc__)
    ap.add_argument("--scene", help="scene file")
    ap.add_argument("--load", type=int, help="busy processes at normal priority during every flight")
    ap.add_argument("--cpus", type=finite, help=CPUS_HELP)
    ap.add_argument("--policy", choices=["other", "rr", "fifo"], help="the raised condition's scheduling.policy")
    ap.add_argument("--rt-priority", type=int, help="its scheduling.rt_priority (rr, fifo)")
    ap.add_argument("--nice", type=int, help="its scheduling.nice")
    return harness.add_options(ap, run, rounds="alternating rounds (plain priority, priority plain, ...)",
                               duration="seconds of each real-time flight")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())

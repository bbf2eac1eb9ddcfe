"""`python -m deploy.studies.recording_cost`: what recording a flight costs the pipeline, as ratios in one run.

Rounds alternate (ABBA) a real-time flight without and with the recorder (deploy/recording/, views on),
the same scene and duration, learned mask, the `skyservo latency` measurement: camera -> applied
latency (median, p95), frames lost on the way, the stack's CPU, and the file's MB per minute of
flight. The recorder runs in the launcher's process, as in `skyservo demo`: its CPU shows as the
launcher's. Writes recording_cost.json and recording_cost.png into --out.
"""
from __future__ import annotations

import resource
import sys
import tempfile
from pathlib import Path

from deploy.args import SCENES, Parser
from deploy.bench import harness, latency
from sim_bridge.scene import load_scene

METRICS = ("end_to_end_median_ms", "end_to_end_p95_ms", "stack_cpu_cores", "launcher_cpu_cores", "frames_lost")


def flight(scene: str, out: Path, duration_s: float, record: Path | None, seed: int,
           config: harness.ConfigOptions) -> dict:
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    rep = latency.run(scene=scene, duration=duration_s, perception="learned", out=str(out),
                      record=str(record) if record else None, seed=seed, config=config)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    own = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    d = rep["dropped"]
    row = {"end_to_end_median_ms": rep["end_to_end"]["p50_ms"], "end_to_end_p95_ms": rep["end_to_end"]["p95_ms"],
           "stack_cpu_cores": rep["cpu_cores"]["total"], "launcher_cpu_cores": round(own / rep["flight_wall_s"], 3),
           "frames_lost": sum(v for k, v in d.items() if k != "counters") + d.get("counters", 0)}
    if record:
        rec = rep["recording"]
        row.update(mb_per_min=rec["mb_per_min"], recorder_dropped=sum(v for k, v in rec["counts"].items()
                                                                      if k.startswith("dropped")))
    return row


def run(*, scene: str = str(SCENES / "head_on.yaml"), rounds: int = 2, duration: float = 30.0,
        out: str = "out/recording_cost", seed: int = 0, config: harness.ConfigOptions = harness.REALTIME) -> dict:
    """The rounds; recording_cost.json's content."""
    command = harness.command(parser(), locals())
    config.load(timing="realtime")  # a bad config or --timing fails before the first flight
    name = load_scene(scene).name
    with tempfile.TemporaryDirectory(prefix="skyservo-reccost-") as tmp:
        def measure(mode: str, r: int) -> dict:
            where = Path(tmp) / f"{mode}{r}"
            return flight(scene, where, duration, where / "flight.mcap" if mode == "recorded" else None, seed, config)
        runs = harness.abba(("plain", "recorded"), rounds, measure, "recording cost")
    med = harness.medians(runs)
    ratio = harness.ratios(med["recorded"], med["plain"], METRICS)
    rep = {"command": command, "scene": name, "rounds": rounds, "duration_s": duration, "runs": runs,
           "median": med, "ratio_recorded_over_plain": ratio, "recorded_mb_per_min": med["recorded"]["mb_per_min"]}
    harness.write(out, "recording_cost", rep, lambda rep, path: harness.ratio_bars(
        rep["ratio_recorded_over_plain"], "recorded over not recorded (median of the rounds)",
        f"recording cost, {rounds} alternating rounds, {name}, {rep['recorded_mb_per_min']:.0f} MB/min", path))
    for n in METRICS:
        print(f"{n:22s} plain {med['plain'][n]:>9.3f} recorded {med['recorded'][n]:>9.3f} ratio {ratio[n]}")
    print(f"recorded: {rep['recorded_mb_per_min']} MB per minute of flight, "
          f"{med['recorded']['recorder_dropped']} samples dropped by the recorder")
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.recording_cost", __doc__)
    ap.add_argument("--scene", help="scene file")
    return harness.add_options(ap, run, rounds="alternating rounds (plain recorded, recorded plain, ...)",
                               duration="seconds of each real-time flight")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())

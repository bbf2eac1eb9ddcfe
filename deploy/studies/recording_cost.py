"""`python -m deploy.studies.recording_cost`: what recording a flight costs the pipeline, as ratios in one run.

Rounds alternate (ABBA) a real-time flight without and with the recorder (deploy/recording/, views on),
the same scene and duration, learned mask, the `skyservo latency` measurement: camera -> applied
latency (median, p95), frames lost on the way, the stack's CPU, and the file's MB per minute of
flight. The recorder runs in the launcher's process, as in `skyservo demo`: its CPU shows as the
launcher's. Writes recording_cost.json and recording_cost.png into --out.
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import tempfile
from pathlib import Path

from tqdm import tqdm

from common import config
from deploy.bench import latency
from deploy.report import ratio_bars

METRICS = ("end_to_end_median_ms", "end_to_end_p95_ms", "stack_cpu_cores", "launcher_cpu_cores", "frames_lost")


def flight(cfg: dict, scene: str, out: Path, duration_s: float, record: Path | None) -> dict:
    args = argparse.Namespace(scene=scene, rate=20.0, duration=duration_s, perception="learned", load=0,
                              out=str(out), compare=None, set=[], record=str(record) if record else None)
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    latency.run(args, cfg)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    rep = json.loads((out / "latency.json").read_text())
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.studies.recording_cost", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="scenes/head_on.yaml")
    ap.add_argument("--rounds", type=int, default=2, choices=range(1, 100), metavar="N", help="1..99")
    ap.add_argument("--duration", type=float, default=30.0, help="seconds of each real-time flight")
    ap.add_argument("--out", default="deploy/benchmark")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = config.load(env={})
    runs: dict[str, list[dict]] = {"plain": [], "recorded": []}
    with tempfile.TemporaryDirectory(prefix="skyservo-reccost-") as tmp:
        # ABBA: plain, recorded, recorded, plain, ... so a machine that drifts hurts neither side
        steps = [(r, m) for r in range(args.rounds) for m in (("plain", "recorded") if r % 2 == 0
                                                                else ("recorded", "plain"))]
        for k, mode in tqdm(steps, desc="recording cost", unit="flight"):
            where = Path(tmp) / f"{mode}{k}"
            runs[mode].append(flight(cfg, args.scene, where, args.duration,
                                     where / "flight.mcap" if mode == "recorded" else None))
    med = {m: {n: statistics.median(r[n] for r in rs) for n in rs[0]} for m, rs in runs.items()}
    ratio = {n: (round(med["recorded"][n] / med["plain"][n], 3) if med["plain"][n] else None) for n in METRICS}
    rep = {"command": "python -m deploy.studies.recording_cost " + " ".join(argv if argv is not None else sys.argv[1:]),
           "scene": Path(args.scene).stem, "rounds": args.rounds, "duration_s": args.duration, "runs": runs,
           "median": med, "ratio_recorded_over_plain": ratio,
           "recorded_mb_per_min": med["recorded"]["mb_per_min"]}
    (out / "recording_cost.json").write_text(json.dumps(rep, indent=1) + "\n")
    ratio_bars({m: ratio[m] for m in METRICS}, "recorded over not recorded (median of the rounds)",
               f"recording cost, {args.rounds} alternating rounds, {rep['scene']}, "
               f"{rep['recorded_mb_per_min']:.0f} MB/min", out / "recording_cost.png")
    for n in METRICS:
        print(f"{n:22s} plain {med['plain'][n]:>9.3f} recorded {med['recorded'][n]:>9.3f} ratio {ratio[n]}")
    print(f"recorded: {rep['recorded_mb_per_min']} MB per minute of flight, "
          f"{med['recorded']['recorder_dropped']} samples dropped by the recorder")
    return 0


if __name__ == "__main__":
    sys.exit(main())
